"""Simulated presses that differ from their model: the spread identification must cope with.

Used by the identification tests, ``benchmarks/bench_identify.py`` and the condition-monitoring tests:
:func:`draw` picks a seeded press from :data:`SPREAD`, :func:`plant_of` turns it into the simulator's
``plant:`` record, :func:`simulate_stroke` runs the identification stroke on it and returns what a press
records (:class:`~presscontrol.ident.fit.Recording`: the measured signals only).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: (low, high) of each deviation: flow gain per edge +-30 %, overlap 0-0.1 V, bulk modulus x0.6-1.3,
#: viscous and Coulomb friction x0.5-2, mass x0.8-1.5 (issue 13), the Stribeck ratio 1-1.5, leakage x0.5-3
SPREAD = {
    "gain_a": (0.7, 1.3), "gain_b": (0.7, 1.3), "overlap_v": (0.0, 0.1), "bulk_modulus": (0.6, 1.3),
    "viscous": (0.5, 2.0), "coulomb": (0.5, 2.0), "mass": (0.8, 1.5), "stribeck_ratio": (1.0, 1.5),
    "leakage": (0.5, 3.0),
}


def draw(rng: np.random.Generator) -> dict:
    """One press from the spread, uniformly (friction and leakage factors log-uniformly)."""
    out = {}
    for k, (lo, hi) in SPREAD.items():
        if k in ("viscous", "coulomb", "leakage"):
            out[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        else:
            out[k] = float(rng.uniform(lo, hi))
    return out


def plant_of(press: dict, base):
    """The ``plant:`` record of ``base`` (a PlantParams) with the deviations of ``press`` (from :func:`draw`)."""
    from presscontrol.params import Deviations

    return dataclasses.replace(
        base,
        deviations=Deviations(mass_factor=press["mass"], damping_factor=press["viscous"],
                              bulk_modulus_factor=press["bulk_modulus"], coulomb_factor=press["coulomb"]),
        valve=dataclasses.replace(base.valve, overlap_v=press["overlap_v"], gain_a_factor=press["gain_a"],
                                  gain_b_factor=press["gain_b"], null_leakage=3e-13 * press["leakage"]),
        friction=dataclasses.replace(base.friction, stribeck_ratio=press["stribeck_ratio"]))


def truth_theta(press: dict):
    """The fit's internal vector (presscontrol.ident.fit.PARAMETERS) of a press from :func:`draw`, against
    the shipped nominal model (null leakage 3e-13)."""
    return np.array([press["gain_a"], press["gain_b"], press["overlap_v"], 3.0 * press["leakage"],
                     press["bulk_modulus"], press["viscous"], press["coulomb"], press["stribeck_ratio"],
                     press["mass"], 0.0])


def simulate_stroke(loaded, press: dict | None = None, seed: int | None = None, stroke=None):
    """Run the identification stroke of ``loaded`` (a scenario naming one, e.g. config/scenarios/identify.yaml)
    on the press ``press`` (None: the scenario's own plant); returns the measured Recording."""
    from presscontrol.ident.fit import Recording
    from presscontrol.ident.stroke import StrokeGenerator, load_stroke
    from presscontrol.sim import runner

    scn = loaded.scenario
    if press is not None:
        scn = dataclasses.replace(scn, plant=plant_of(press, scn.plant))
    if seed is not None:
        scn = dataclasses.replace(scn, seed=int(seed))
    loaded = dataclasses.replace(loaded, scenario=scn)
    if stroke is None:
        stroke = load_stroke(loaded.resolve(scn.identify), loaded.config)
    res = runner.simulate(loaded, StrokeGenerator(stroke), controller="identify")
    return Recording.from_columns(res.columns, res.data, source=loaded.name)
