"""The ``control:`` section of the press configuration: the estimator, the floors, and the named gain sets.

Each controller name (``edo``, ``edo_paper``, ``arc``, ``arc_soft``, ``pid``, ``pid_e``, ``pid_ff``) has
its own gain record here, so the paper's Table 2 runs beside the tuned defaults from the same file. The gain
records themselves are declared beside the code that uses them (:mod:`edo`, :mod:`arc`, :mod:`pid`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from presscontrol.control.edo import EDO_PAPER, EdoGains
from presscontrol.params import param, section


@dataclass(frozen=True)
class ForceParams:
    """Force control (``control.force``): the limit loops of force mode and the PI force loop of the PID
    baseline. The EDO's force loop is its own inner loop (gain c3 of its gain set)."""

    edo_integral_ratio: float = param(0.2, "-", "EDO force loop: an integral of the force error with gain ratio c3^2 (its corner at ratio x c3, as the PI's), against the steady force error of unmodelled valve null leakage and transducer bias; 0 = the paper's inner loop alone", 0.0, 10.0)
    pi_bandwidth_radps: float = param(300.0, "rad/s", "PI force loop (PID baseline): crossover w_c; Kp = w_c / (kqv f2) at the working point (the EDO's c3)", 1.0, 1e4)
    pi_integral_ratio: float = param(0.2, "-", "PI force loop: the integral's corner as a fraction of w_c (Ki = ratio w_c Kp)", 0.0, 10.0)
    pi_design_force_n: float = param(5e4, "N", "PI force loop: the force at which kqv f2 (the loop gain) is computed", 0.0, 1e8)
    pi_integral_limit_v: float = param(2.0, "V", "PI force loop: the integral term is limited to +- this", 0.0, 100.0)
    widen_d_bounds: bool = param(True, "-", "widen the EDO's d_hat projection to what the press can push against (ps A1 + G, ps A2): the part's reaction is a disturbance to the mechanical observer")


from presscontrol.control.arc import ARC_SOFT, ARC_TUNED, ArcGains  # noqa: E402 - after ForceParams, as declared
from presscontrol.control.pid import PID_39, PID_40, PID_FF, PidGains  # noqa: E402


def _gain_set(value, doc: str):
    """A nested record whose default is a particular instance (e.g. Table 2 instead of the tuned gains)."""
    return field(default_factory=lambda: value, metadata=dict(unit="", doc=doc, section=True))


#: controller names and what they are (``make_controller`` builds them)
CONTROLLERS = {
    "edo": "EDO, corrected, with the flow-gain/leakage estimate and the valve data sheet's terms (docs/control.md): observer 200 rad/s, tanh layer, integral term",
    "edo_paper": "EDO with the paper's Table 2 gains, literal sgn(s)",
    "arc": "adaptive robust control (Yao et al. 2000); config/press.yaml carries the gains of pressctl tune",
    "arc_soft": "ARC with softer loop gains (robust to a 25 Hz valve)",
    "pid": "PID (39), the paper's simulation gains",
    "pid_e": "PID (40), the paper's experiment gains",
    "pid_ff": "PID plus velocity feed-forward and the valve data sheet's terms (the fair baseline); config/press.yaml carries the gains of pressctl tune",
}

_fields = [
    ("velocity_filter_hz", float, param(100.0, "Hz", "cutoff of the 2nd-order Butterworth low-pass on the backward-differenced position (the velocity x2 every controller uses)", 1.0, 5000.0)),
    ("dp_floor_pa", float, param(2e5, "Pa", "floor of the square-root arguments of g3/g4 in the EDO's inner loop (keeps f2 away from 0)", 1.0, 1e7)),
    ("dt_max_periods", float, param(2.0, "periods", "stall policy of the pipeline, for every controller: a measured period longer than this many nominal periods (1/loop.rate_hz) is integrated by the controller as this many (no observer, adaptation or integral runs over the gap); a stall that long is still seen by the velocity estimator, and latched by the loop after loop.overrun_fault_slots", 1.0, 100.0)),
    ("velocity_lag_correction", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: feed the law x2 + tau_v a1d, tau_v the velocity estimator's own group delay (dt/2 + sqrt(2)/w_c: 2.75 ms at 100 Hz and 1 kHz), instead of a velocity that old (not in the paper; the paper's literal sets never use it)")),
    ("valve_lead", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: lead the feed-forward part of the command by the valve data sheet's lag 2 zeta/w_n plus half a sample (press.valve_bandwidth_hz, valve_damping)")),
    ("overlap_compensation", bool, param(True, "-", "edo, arc, arc_soft, pid_ff: add the data sheet's spool overlap press.valve_overlap_v in the direction of the reference velocity")),
    ("overlap_switch_mps", float, param(5e-4, "m/s", "the overlap compensation is overlap tanh(v1d / this): it changes sign within this reference velocity (0.5 mm/s: trajectory I passes it 30 ms from a reversal; a reference at rest gets none)", 1e-6, 1.0)),
    ("hold_decel_mps2", float, param(1.0, "m/s^2", "peak deceleration of the smooth stop when the cycle is told to hold in motion", 0.01, 100.0)),
    ("default_controller", str, param("edo", "-", "controller used when none is named", choices=tuple(CONTROLLERS))),
    ("force", ForceParams, section(ForceParams, "force control: the limit loops of force mode, the PID baseline's PI force loop (control/force.py)")),
    ("edo", EdoGains, section(EdoGains, "EDO: w1 = 2 m w_o, k12 = m^2 w_o^2 (w_o = 200 rad/s), lambda 150, lambda_i 3000, c3 300, tanh layer phi = 0.026 m/s, flow estimate (0.5 s window)")),
    ("edo_paper", EdoGains, _gain_set(EDO_PAPER, "EDO, the paper's Table 2 literally (w1 6000, k12 8, lambda 60, c3 150), sgn(s) (phi = 0), no integral term")),
]
_fields += [
    ("arc", ArcGains, _gain_set(ARC_TUNED, "ARC; the code's defaults are the EDO's loop gains (k1 150, k2 400, k3 300), config/press.yaml carries the gains of pressctl tune (docs/tuning.md)")),
    ("arc_soft", ArcGains, _gain_set(ARC_SOFT, "ARC, softer loop gains (k1 100, k2 300, k3 200)")),
    ("pid", PidGains, _gain_set(PID_39, "PID (39): 2300 V/m, 100 V/(m s), 10 V s/m")),
    ("pid_e", PidGains, _gain_set(PID_40, "PID (40): 1800 V/m, 300 V/(m s), 10 V s/m")),
    ("pid_ff", PidGains, _gain_set(PID_FF, "PID plus velocity feed-forward v1d/Kv; the code's defaults are (39)'s gains, config/press.yaml carries the gains of pressctl tune (docs/tuning.md)")),
]


def _make_record():
    import dataclasses

    cls = dataclasses.make_dataclass("ControlParams", [(n, t, f) for n, t, f in _fields], frozen=True,
                                     namespace={"__doc__": "Controllers: the velocity estimator, floors, and one gain set per controller name.",
                                                "__module__": __name__})
    return cls


ControlParams = _make_record()


def gains_for(control_params, name: str):
    """The gain record of controller ``name`` in a ControlParams record."""
    if name not in CONTROLLERS:
        raise KeyError(name)
    return getattr(control_params, name)


__all__ = ["ControlParams", "CONTROLLERS", "EdoGains", "EDO_PAPER", "gains_for"]
