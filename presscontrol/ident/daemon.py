"""The identification stroke inside pressd: a pipeline that can hand its command stage to a StrokeGenerator.

:func:`stroke_capable` makes a subclass of the daemon's pipeline class (the RT child builds its
:class:`~presscontrol.cycle.pipeline.CyclePipeline` through it) that adds ``start_stroke`` / ``end_stroke``.
While a stroke runs:

* ``estimate`` is the pipeline's own (the velocity estimator keeps tracking the ram);
* ``reference`` follows the measurement (``x1d = x1``, ``v1d`` = the velocity estimate): an open-loop
  excitation has no reference to follow, so the following-error monitor sees no error, while every other
  monitor of the loop (pressure, force, velocity, transducers, position window of the safety table) acts as
  always; the stroke's own guard keeps the ram in its window (:mod:`presscontrol.ident.stroke`);
* ``control`` returns :meth:`StrokeGenerator.step` instead of the controller's law (the controller is not
  updated: its states would integrate a command it did not give);
* ``publish`` adds the generator's ``ident_active``, ``ident_segment`` and ``ident_guard`` columns.

``end_stroke`` (the stroke done, or a fault/disable/stop) gives the loop back to the controller bumpless: it is
reset from the measurement with the reference at rest at the measured position and the stroke's last
command. Per cycle: plain float work only, no allocation (the generator is built when the command arrives).
"""

from __future__ import annotations

IDENT_COLUMNS = ("ident_active", "ident_segment", "ident_guard")


def stroke_capable(cls):
    """A subclass of the pipeline class ``cls`` that can run an identification stroke (module docstring)."""

    class StrokePipeline(cls):
        __slots__ = ("stroke", "stroke_t0_s", "_ii")

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.stroke = None
            self.stroke_t0_s = 0.0
            self.columns = self.columns + tuple(c for c in IDENT_COLUMNS if c not in self.columns)
            self.values = self.values + [0.0] * (len(self.columns) - len(self.values))
            self._ii = self.columns.index(IDENT_COLUMNS[0])
            v = self.values
            v[self._ii + 1] = -1.0

        def start_stroke(self, gen, t_s: float) -> None:
            """Run ``gen`` (a fresh :class:`~presscontrol.ident.stroke.StrokeGenerator`) from this cycle on."""
            gen.reset(t_s, self.x1, self.p1, self.p2)
            self.stroke_t0_s = float(t_s)
            self.stroke = gen

        @property
        def stroke_running(self) -> bool:
            return self.stroke is not None

        @property
        def stroke_done(self) -> bool:
            g = self.stroke
            return g is not None and g.done

        def end_stroke(self, hold, t_s: float) -> None:
            """Back to the controller: hold at the measured position (``hold``: a MutableHold-like reference
            with an ``x``), the controller reset bumpless from the measurement and the last command."""
            if self.stroke is None:
                return
            self.stroke = None
            hold.x = self.x1
            self.set_trajectory(hold, t_s)
            cls.reference(self, t_s)
            self.controller.reset(self.x1, self.x2, self.p1, self.p2, self.x1d, self.v1d, self.a1d, self.j1d, self.u)

        def hold(self) -> None:
            """A safety monitor's hold reaction (or the operator's stop) during a stroke: the stroke ends, the
            controller takes over from the measurement and brings the ram to rest."""
            if self.stroke is not None:
                self.stroke = None
                self.controller.reset(self.x1, self.x2, self.p1, self.p2, self.x1, self.x2, 0.0, 0.0, self.u)
            cls.hold(self)

        def reference(self, t_s: float) -> float:
            if self.stroke is None:
                return cls.reference(self, t_s)
            self._t_last = t_s
            self.x1d = self.x1
            self.v1d = self.x2
            self.a1d = 0.0
            self.j1d = 0.0
            return self.x1d

        def control(self, dt_s: float) -> float:
            g = self.stroke
            if g is None:
                return cls.control(self, dt_s)
            u = g.step(self._t_last, dt_s, self.x1, self.p1, self.p2)
            self.u = u
            return u

        def publish(self, u_ctrl_v: float, u_v: float) -> None:
            cls.publish(self, u_ctrl_v, u_v)
            v = self.values
            i = self._ii
            g = self.stroke
            if g is None:
                v[i] = 0.0
                v[i + 1] = -1.0
                v[i + 2] = 0.0
            else:
                gv = g.values
                v[i] = gv[4]
                v[i + 1] = gv[5]
                v[i + 2] = gv[6]

    StrokePipeline.__name__ = StrokePipeline.__qualname__ = "Stroke" + cls.__name__
    return StrokePipeline


__all__ = ["stroke_capable", "IDENT_COLUMNS"]
