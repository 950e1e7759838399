"""The controllers behind one small interface (:class:`~presscontrol.control.base.Controller`), and the
built-in controllers' registrations (:mod:`presscontrol.control.registry`, one line each, below).

``make_controller(name, model, control_params)`` builds a registered controller (``edo``, ``edo_paper``,
``arc``, ``arc_soft``, ``pid`` (39), ``pid_e`` (40), ``pid_ff`` (39 + velocity feed-forward), and whatever
else is registered) with its gain set from the ``control:`` section of the press configuration. Importing
any module of this package runs this file first, so the built-ins are registered before anything (the
configuration records of :mod:`presscontrol.control.gains` included) reads the registry. Pure numbers: no
I/O in this package.
"""

from __future__ import annotations

import presscontrol.control.registry as registry
from presscontrol.control.arc import ARC_SOFT, ARC_TUNED, ArcController
from presscontrol.control.base import Controller
from presscontrol.control.edo import EDO_PAPER, EdoController, EdoGains
from presscontrol.control.force import EdoForceController, PidForceController
from presscontrol.control.pid import PID_39, PID_40, PID_FF, PidController


def controller_names() -> tuple[str, ...]:
    """The registered controller names, in registration order."""
    return registry.names()


def make_controller(name: str, model, control_params=None, period_s: float = 1e-3) -> Controller:
    """A fresh controller ``name`` for the HydraulicModel ``model`` with the gains of ``control_params``
    (a ControlParams record; None: the declared defaults), for a loop of nominal period ``period_s`` (the
    velocity estimate's lag and the hold's half sample follow from it). Unknown names raise ConfigError
    naming ``controller`` and listing the registered names."""
    spec = registry.get(name)
    if control_params is None:
        from presscontrol.control.gains import ControlParams

        control_params = ControlParams()
    return spec.make(model, control_params, period_s)


# ---------------------------------------------------------------------------------- the built-in controllers
def _edo(spec, model, gains, cp, period_s, terms):
    return EdoController(model, gains, dp_floor_pa=cp.dp_floor_pa, name=spec.name, period_s=period_s, terms=terms)


def _floor(cp) -> dict:
    return {} if cp is None else {"dp_floor_pa": cp.dp_floor_pa}


def _edo_force(spec, model, gains, cp, fp):
    return EdoForceController(model, gains, name=spec.name, force_params=fp, **_floor(cp))


def _pid_force(spec, model, gains, cp, fp):
    return PidForceController(model, gains, name=spec.name, force_params=fp, **_floor(cp))


_EDO = dict(make_fn=_edo, force_cls=EdoForceController, make_force_fn=_edo_force)
_PID = dict(force_cls=PidForceController, make_force_fn=_pid_force)

registry.register("edo", EdoController, EdoGains(),
                  "EDO, corrected, with the flow-gain/leakage estimate and the valve data sheet's terms "
                  "(docs/control.md): observer 200 rad/s, tanh layer, integral term",
                  gains_doc="EDO: w1 = 2 m w_o, k12 = m^2 w_o^2 (w_o = 200 rad/s), lambda 150, lambda_i 3000, c3 300, "
                            "tanh layer phi = 0.026 m/s, flow estimate (0.5 s window)", **_EDO)
registry.register("edo_paper", EdoController, EDO_PAPER, "EDO with the paper's Table 2 gains, literal sgn(s)",
                  gains_doc="EDO, the paper's Table 2 literally (w1 6000, k12 8, lambda 60, c3 150), sgn(s) (phi = 0), "
                            "no integral term", model_terms=False, **_EDO)
registry.register("arc", ArcController, ARC_TUNED,
                  "adaptive robust control (Yao et al. 2000); config/press.yaml carries the gains of pressctl tune",
                  gains_doc="ARC; the code's defaults are the EDO's loop gains (k1 150, k2 400, k3 300), "
                            "config/press.yaml carries the gains of pressctl tune (docs/tuning.md)")
registry.register("arc_soft", ArcController, ARC_SOFT, "ARC with softer loop gains (robust to a 25 Hz valve)",
                  gains_doc="ARC, softer loop gains (k1 100, k2 300, k3 200)")
registry.register("pid", PidController, PID_39, "PID (39), the paper's simulation gains",
                  gains_doc="PID (39): 2300 V/m, 100 V/(m s), 10 V s/m", model_terms=False, **_PID)
registry.register("pid_e", PidController, PID_40, "PID (40), the paper's experiment gains",
                  gains_doc="PID (40): 1800 V/m, 300 V/(m s), 10 V s/m", model_terms=False, **_PID)
registry.register("pid_ff", PidController, PID_FF,
                  "PID plus velocity feed-forward and the valve data sheet's terms (the fair baseline); "
                  "config/press.yaml carries the gains of pressctl tune",
                  gains_doc="PID plus velocity feed-forward v1d/Kv; the code's defaults are (39)'s gains, "
                            "config/press.yaml carries the gains of pressctl tune (docs/tuning.md)", **_PID)


__all__ = ["Controller", "make_controller", "controller_names", "registry"]
