"""The spread of real presses, declared once with units, and a seeded sampler of plants over it.

A real press differs from the controllers' nominal model (``press:`` of config/press.yaml) by at most
(issue 7, item 1):

============================  ============  ======  ==================================================
quantity                      range         unit    how it is applied to the simulated plant
============================  ============  ======  ==================================================
flow gain, chamber-1 edges    0.6 - 1.5     -       ``plant.valve.gain_a_factor`` x the base scenario's
flow gain, chamber-2 edges    0.6 - 1.5     -       ``plant.valve.gain_b_factor`` x the base scenario's
bulk modulus                  0.5 - 1.5     -       ``plant.deviations.bulk_modulus_factor`` x base
mass                          0.7 - 1.6     -       ``plant.deviations.mass_factor`` x base
viscous friction              0.5 - 2.0     -       ``plant.deviations.damping_factor`` x base
Coulomb friction              0.5 - 2.0     -       ``plant.deviations.coulomb_factor`` x base
valve bandwidth               40 - 150      Hz      ``plant.valve.bandwidth_hz`` (replaces the base's)
null leakage                  0 - 3         -       ``plant.valve.null_leakage`` x base (3e-13 m^3/(s Pa))
one-sample delay              off / on      -       ``computation_delay_samples`` 0 or 1 (replaces)
============================  ============  ======  ==================================================

The factors are drawn log-uniformly (a gain 1.5x too high is as likely as one 1/1.5 too low; the valve
bandwidth likewise), the leakage factor uniformly (it includes 0), each edge independently, the delay on with
probability 1/2. Each plant also gets its own sensor-noise seed. Everything is a function of the seed.

The perturbation is applied to the simulated PLANT only (:func:`perturb` returns a scenario whose ``plant``
section and delay differ; the press configuration, from which the controllers take their model and gains,
is the base scenario's, untouched). ``pressctl robustness`` draws its plants here and ``pressctl tune`` uses
the same sampler for its instability penalty (with its own seed, so the robustness plants stay unseen).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpreadRange:
    """One quantity of the spread: [lo, hi] in ``unit``, drawn log-uniformly unless ``log`` is False."""

    name: str
    lo: float
    hi: float
    unit: str
    doc: str
    log: bool = True


#: the spread, in one place (the table in the module docstring)
SPREAD = (
    SpreadRange("flow_gain_a", 0.6, 1.5, "-", "valve flow gain of the chamber-1 (cap) edges P->A, A->T / the model's kqv"),
    SpreadRange("flow_gain_b", 0.6, 1.5, "-", "valve flow gain of the chamber-2 (rod) edges P->B, B->T / the model's kqv"),
    SpreadRange("bulk_modulus", 0.5, 1.5, "-", "effective bulk modulus / the model's beta_e"),
    SpreadRange("mass", 0.7, 1.6, "-", "moving mass / the model's m"),
    SpreadRange("viscous_friction", 0.5, 2.0, "-", "viscous damping / the model's b"),
    SpreadRange("coulomb_friction", 0.5, 2.0, "-", "Coulomb friction / the model's Fco"),
    SpreadRange("valve_bandwidth_hz", 40.0, 150.0, "Hz", "natural frequency of the valve spool (2nd order)"),
    SpreadRange("null_leakage", 0.0, 3.0, "-", "null leakage / the base scenario's (3e-13 m^3/(s Pa) per edge)", log=False),
)
#: probability that a sampled plant has a one-sample computation delay
DELAY_PROBABILITY = 0.5
_NAMES = tuple(r.name for r in SPREAD)


@dataclass(frozen=True)
class PlantSample:
    """One press from the spread (factors relative to the base scenario, see the module docstring)."""

    flow_gain_a: float = 1.0
    flow_gain_b: float = 1.0
    bulk_modulus: float = 1.0
    mass: float = 1.0
    viscous_friction: float = 1.0
    coulomb_friction: float = 1.0
    valve_bandwidth_hz: float | None = None  # None: the base scenario's
    null_leakage: float = 1.0
    delay_samples: int | None = None  # None: the base scenario's
    seed: int | None = None  # sensor-noise seed; None: the base scenario's

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    def describe(self) -> str:
        bw = "base" if self.valve_bandwidth_hz is None else f"{self.valve_bandwidth_hz:.0f} Hz"
        dl = "base" if self.delay_samples is None else str(self.delay_samples)
        return (f"kq {self.flow_gain_a:.2f}/{self.flow_gain_b:.2f}, beta {self.bulk_modulus:.2f}, m {self.mass:.2f}, "
                f"b {self.viscous_friction:.2f}, Fc {self.coulomb_friction:.2f}, valve {bw}, "
                f"leak {self.null_leakage:.2f}, delay {dl}")


def sample(n: int, seed: int) -> list[PlantSample]:
    """``n`` plants drawn from :data:`SPREAD` with a ``numpy.random.Generator(seed)`` (reproducible)."""
    if n < 0:
        raise ValueError("n must be >= 0")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        vals = {}
        for r in SPREAD:
            u = float(rng.random())
            if r.log:
                vals[r.name] = math.exp(math.log(r.lo) + u * (math.log(r.hi) - math.log(r.lo)))
            else:
                vals[r.name] = r.lo + u * (r.hi - r.lo)
        delay = 1 if float(rng.random()) < DELAY_PROBABILITY else 0
        noise_seed = int(rng.integers(0, 2**31 - 1))
        out.append(PlantSample(delay_samples=delay, seed=noise_seed, **vals))
    return out


def perturb(loaded, ps: PlantSample | None):
    """The :class:`~presscontrol.config.LoadedScenario` ``loaded`` with its simulated plant perturbed by ``ps``
    (None: unchanged). Only ``scenario.plant``, ``scenario.computation_delay_samples`` and ``scenario.seed``
    change; ``loaded.config`` (the controllers' model and gains) is the same object."""
    if ps is None:
        return loaded
    scn = loaded.scenario
    pl = scn.plant
    dev = pl.deviations
    v = pl.valve
    dev2 = dataclasses.replace(
        dev,
        mass_factor=dev.mass_factor * ps.mass,
        damping_factor=dev.damping_factor * ps.viscous_friction,
        bulk_modulus_factor=dev.bulk_modulus_factor * ps.bulk_modulus,
        coulomb_factor=dev.coulomb_factor * ps.coulomb_friction,
    )
    v2 = dataclasses.replace(
        v,
        gain_a_factor=v.gain_a_factor * ps.flow_gain_a,
        gain_b_factor=v.gain_b_factor * ps.flow_gain_b,
        bandwidth_hz=v.bandwidth_hz if ps.valve_bandwidth_hz is None else float(ps.valve_bandwidth_hz),
        null_leakage=v.null_leakage * ps.null_leakage,
    )
    scn2 = dataclasses.replace(
        scn,
        plant=dataclasses.replace(pl, deviations=dev2, valve=v2),
        computation_delay_samples=scn.computation_delay_samples if ps.delay_samples is None else int(ps.delay_samples),
        seed=scn.seed if ps.seed is None else int(ps.seed),
    )
    return dataclasses.replace(loaded, scenario=scn2)


def spread_table() -> list[dict]:
    """The spread as rows (for JSON and docs)."""
    rows = [dataclasses.asdict(r) for r in SPREAD]
    rows.append({"name": "delay_samples", "lo": 0, "hi": 1, "unit": "samples",
                 "doc": f"one-sample computation delay, on with probability {DELAY_PROBABILITY:g}", "log": False})
    return rows
