"""The controllers behind one small interface (:class:`~presscontrol.control.base.Controller`).

``make_controller(name, model, control_params)`` builds a controller by name with its gain set from the
``control:`` section of the press configuration: ``edo``, ``edo_paper``, ``arc``, ``arc_soft``, ``pid``
(39), ``pid_e`` (40), ``pid_ff`` (39 + velocity feed-forward). Pure numbers: no I/O in this package.
"""

from __future__ import annotations

from presscontrol.control.base import Controller


def controller_names() -> tuple[str, ...]:
    from presscontrol.control.gains import CONTROLLERS

    return tuple(CONTROLLERS)


def make_controller(name: str, model, control_params=None, period_s: float = 1e-3) -> Controller:
    """A fresh controller ``name`` for the HydraulicModel ``model`` with the gains of ``control_params``
    (a ControlParams record; None: the declared defaults), for a loop of nominal period ``period_s`` (the
    velocity estimate's lag and the hold's half sample follow from it). Unknown names raise ConfigError."""
    from presscontrol.control.gains import CONTROLLERS, ControlParams
    from presscontrol.errors import ConfigError

    if name not in CONTROLLERS:
        raise ConfigError([("controller", name, "one of " + ", ".join(CONTROLLERS))])
    cp = ControlParams() if control_params is None else control_params
    gains = getattr(cp, name, None)
    from presscontrol.control.base import NO_TERMS, model_terms

    # the paper's literal laws get none of the terms beyond the paper
    terms = NO_TERMS if name in PAPER_LITERAL else model_terms(model, cp, period_s)
    if name in ("edo", "edo_paper"):
        from presscontrol.control.edo import EdoController

        return EdoController(model, gains, dp_floor_pa=cp.dp_floor_pa, name=name, period_s=period_s, terms=terms)
    if name in ("arc", "arc_soft"):
        from presscontrol.control.arc import ArcController

        return ArcController(model, gains, name=name, terms=terms)
    from presscontrol.control.pid import PidController

    return PidController(model, gains, name=name, terms=terms)


#: the controllers that are the paper's laws as printed (no velocity-lag correction, valve lead or overlap)
PAPER_LITERAL = ("edo_paper", "pid", "pid_e")


__all__ = ["Controller", "make_controller", "controller_names"]
