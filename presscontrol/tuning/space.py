"""What the tuner may move, per controller: gain keys and their search ranges (searched on a log scale).

Each range lies inside the range the gain record declares for that key (:func:`presscontrol.params.param`;
a test checks it), and the unit shown is the declared one. The ranges are wide (a factor 5-100 around the
shipped values) and were not narrowed after looking at results. Keys not listed keep the value of the press
configuration (e.g. the EDO's adaptation weights k11/k2/k31, which are not identifiable on these
trajectories, and the projection bounds, which follow from the press, not from tuning).

Tunable: ``edo``, ``arc`` and ``pid_ff`` (the fair baseline). Not tunable on purpose: ``edo_paper``, ``pid``
and ``pid_e`` are the paper's literal sets (Table 2, (39), (40)), and ``arc_soft`` is the hand-picked softer
ARC that the tuned ``arc`` (with the instability penalty) replaces.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Knob:
    key: str
    lo: float
    hi: float

    def to_unit(self, value: float) -> float:
        """Position of ``value`` on [0, 1] (log scale), clipped."""
        v = min(max(value, self.lo), self.hi)
        return math.log(v / self.lo) / math.log(self.hi / self.lo)

    def from_unit(self, z: float) -> float:
        z = min(max(z, 0.0), 1.0)
        return self.lo * math.exp(z * math.log(self.hi / self.lo))


SPACES: dict[str, tuple[Knob, ...]] = {
    "edo": (
        Knob("lam_ps", 30.0, 500.0),
        Knob("lam_i_ps2", 30.0, 1e4),
        Knob("c3_ps", 60.0, 800.0),
        Knob("phi_mps", 0.004, 0.15),
        Knob("observer_bandwidth_radps", 25.0, 500.0),
        Knob("flow_window_s", 0.1, 3.0),
    ),
    "arc": (
        Knob("k1_per_s", 30.0, 500.0),
        Knob("k2_per_s", 60.0, 1500.0),
        Knob("k3_per_s", 60.0, 800.0),
        Knob("w3_m_per_n", 1e-8, 1e-6),
        Knob("gamma_d", 7e5, 1e8),
    ),
    "pid_ff": (
        Knob("kp_v_per_m", 300.0, 3e4),
        Knob("ki_v_per_m_s", 10.0, 1e6),
        Knob("kd_v_s_per_m", 0.5, 200.0),
    ),
}

NOT_TUNABLE = {
    "edo_paper": "the paper's Table 2, literally",
    "pid": "the paper's (39), literally",
    "pid_e": "the paper's (40), literally",
    "arc_soft": "a hand-picked softer ARC; tune 'arc' (the tuner's instability penalty gives the margin)",
}


def tunable() -> tuple[str, ...]:
    return tuple(SPACES)


def knobs(controller: str) -> tuple[Knob, ...]:
    return SPACES[controller]


def declared(record_cls, key: str) -> dict:
    """The declaration (unit, lo, hi, doc) of ``key`` in a gain record class."""
    for f in dataclasses.fields(record_cls):
        if f.name == key:
            return dict(f.metadata)
    raise KeyError(key)


def encode(controller: str, gains) -> list[float]:
    """The unit-cube point of a gain record (or mapping)."""
    get = gains.get if isinstance(gains, dict) else (lambda k: getattr(gains, k))
    return [k.to_unit(float(get(k.key))) for k in knobs(controller)]


def decode(controller: str, z) -> dict:
    """Gain overrides {key: value} of a unit-cube point (values rounded to 4 significant digits, so that the
    written patch is what was evaluated)."""
    out = {}
    for k, zi in zip(knobs(controller), z):
        out[k.key] = float(f"{k.from_unit(float(zi)):.4g}")
    return out
