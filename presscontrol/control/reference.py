"""What a reference controls: the controlled variable (position or force) and its limits, explicitly.

The position reference (x1d, v1d, a1d, j1d) comes from the pipeline's trajectory; a :class:`Setpoint` says
which variable the controller closes its loop on and which limits override it, so that nobody (the pipeline,
the recorded columns, the sequencer) infers the mode from the controller's internals:

* ``Variable.POSITION``: follow the trajectory; ``force_max_n`` >= F >= ``force_min_n`` are limits that
  override the position law (+-inf: none; press to position without exceeding a force);
* ``Variable.FORCE``: follow ``force_n`` [N] with its rate ``force_rate_nps`` [N/s]; with
  ``position_limited`` the position law, following the trajectory (the speed/position limit reference of
  :class:`~presscontrol.cycle.sequencer.LeashReference`), limits the pressing command.

F = A1 p1 - A2 p2 (:meth:`~presscontrol.hydraulics.HydraulicModel.hydraulic_force_n`), +F presses (+x). A force-capable
controller (:mod:`presscontrol.control.force`) owns one Setpoint and reads it every sample; the writers are
:meth:`Setpoint.position` and :meth:`Setpoint.force` (plain floats: per cycle is fine, nothing allocates).
"""

from __future__ import annotations

import math
from enum import IntEnum

_INF = math.inf


class Variable(IntEnum):
    """The controlled variable of a reference (an int: recorded as a column, compared in the cycle)."""

    POSITION = 0
    FORCE = 1


#: the names of :class:`Variable`'s values, by value (recorded columns hold the value)
VARIABLE_NAMES = tuple(v.name.lower() for v in Variable)


class Setpoint:
    """The controlled variable and its limits (see the module docstring). Starts in position control without
    force limits."""

    __slots__ = ("variable", "force_n", "force_rate_nps", "force_max_n", "force_min_n", "position_limited")

    def __init__(self):
        self.variable: Variable = Variable.POSITION
        self.force_n: float = 0.0
        self.force_rate_nps: float = 0.0
        self.force_max_n: float = _INF
        self.force_min_n: float = -_INF
        self.position_limited: bool = False

    def position(self, force_max_n: float = _INF, force_min_n: float = -_INF) -> None:
        """Position control, with the force limits ``force_max_n`` >= F >= ``force_min_n`` (+-inf: none); the
        position limit of force control is off."""
        self.variable = Variable.POSITION
        self.force_n = 0.0
        self.force_rate_nps = 0.0
        self.force_max_n = force_max_n
        self.force_min_n = force_min_n
        self.position_limited = False

    def force(self, force_n: float, force_rate_nps: float = 0.0) -> None:
        """Force control at ``force_n`` [N], rate ``force_rate_nps`` [N/s] (the position limit as set)."""
        self.variable = Variable.FORCE
        self.force_n = force_n
        self.force_rate_nps = force_rate_nps

    @property
    def is_force(self) -> bool:
        return self.variable == Variable.FORCE

    def __repr__(self) -> str:
        if self.variable == Variable.FORCE:
            return (f"Setpoint(force {self.force_n:g} N, {self.force_rate_nps:g} N/s"
                    + (", position limited)" if self.position_limited else ")"))
        return f"Setpoint(position, force limits [{self.force_min_n:g}, {self.force_max_n:g}] N)"


__all__ = ["Variable", "VARIABLE_NAMES", "Setpoint"]
