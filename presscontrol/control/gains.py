"""The ``control:`` section of the press configuration: the estimator, the floors, and the named gain sets.

Each registered controller (:mod:`presscontrol.control.registry`: ``edo``, ``edo_paper``, ``arc``, ``arc_soft``,
``pid``, ``pid_e``, ``pid_ff``) with a gain record has its own section here, built from its registration, so the
paper's Table 2 runs beside the tuned defaults from the same file. The gain records themselves are declared
beside the code that uses them (:mod:`edo`, :mod:`arc`, :mod:`pid`).
"""

from __future__ import annotations

from dataclasses import field

import presscontrol.control.registry as registry
from presscontrol.control.edo import EDO_PAPER, EdoGains
from presscontrol.control.force import ForceParams
from presscontrol.params import param, section


def _gain_set(value, doc: str):
    """A nested record whose default is a particular instance (e.g. Table 2 instead of the tuned gains)."""
    return field(default_factory=lambda: value, metadata=dict(unit="", doc=doc, section=True))


#: the registered controller names (a live view of :mod:`presscontrol.control.registry`)
CONTROLLERS = registry.NAMES

_fields = [
    ("velocity_filter_hz", float, param(100.0, "Hz", "cutoff of the 2nd-order Butterworth low-pass on the backward-differenced position (the velocity x2 every controller uses)", 1.0, 5000.0)),
    ("dp_floor_pa", float, param(2e5, "Pa", "floor of the square-root arguments of g3/g4 in the EDO's inner loop (keeps f2 away from 0)", 1.0, 1e7)),
    ("dt_max_periods", float, param(2.0, "periods", "stall policy of the pipeline, for every controller: a measured period longer than this many nominal periods (1/loop.rate_hz) is integrated by the controller as this many (no observer, adaptation or integral runs over the gap); a stall that long is still seen by the velocity estimator, and latched by the loop after loop.overrun_fault_slots", 1.0, 100.0)),
    ("velocity_lag_correction", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: feed the law x2 + tau_v a1d, tau_v the velocity estimator's own group delay (dt/2 + sqrt(2)/w_c: 2.75 ms at 100 Hz and 1 kHz), instead of a velocity that old (not in the paper; the paper's literal sets never use it)")),
    ("valve_lead", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: lead the feed-forward part of the command by the valve data sheet's lag 2 zeta/w_n plus half a sample (press.valve_bandwidth_hz, valve_damping)")),
    ("overlap_compensation", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: add the data sheet's spool overlap press.valve_overlap_v in the direction of the reference velocity")),
    ("overlap_switch_mps", float, param(5e-4, "m/s", "the overlap compensation is overlap tanh(v1d / this): it changes sign within this reference velocity (0.5 mm/s: trajectory I passes it 30 ms from a reversal; a reference at rest gets none)", 1e-6, 1.0)),
    ("hold_decel_mps2", float, param(1.0, "m/s^2", "peak deceleration of the smooth stop when the cycle is told to hold in motion", 0.01, 100.0)),
    ("default_controller", str, param("edo", "-", "controller used when none is named (a registered name: presscontrol/control/registry.py)", choices=CONTROLLERS)),
    ("force", ForceParams, section(ForceParams, "force control: the limit loops of force mode, the PID baseline's PI force loop (control/force.py)")),
]
# one gain section per registered controller with a gain record, in registration order
_fields += [(s.name, type(s.gains), _gain_set(s.gains, s.gains_doc or s.description))
            for s in registry.specs() if s.gains is not None]


def _make_record():
    import dataclasses

    cls = dataclasses.make_dataclass("ControlParams", [(n, t, f) for n, t, f in _fields], frozen=True,
                                     namespace={"__doc__": "Controllers: the velocity estimator, floors, and one gain set per controller name.",
                                                "__module__": __name__})
    return cls


ControlParams = _make_record()


__all__ = ["ControlParams", "CONTROLLERS", "ForceParams", "EdoGains", "EDO_PAPER"]
