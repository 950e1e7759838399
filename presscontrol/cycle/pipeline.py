"""The control cycle's non-I/O stages with a press-cycle recipe: :class:`CyclePipeline`.

A :class:`~presscontrol.control.pipeline.Pipeline` whose controller is the force-capable variant of the named
controller (:func:`~presscontrol.control.force.make_force_controller`) and whose ``reference`` stage first
runs the recipe's :class:`~presscontrol.cycle.sequencer.Sequencer` on the measurement of this cycle (after
``estimate``), so that the offline runner (``step``) and the RT loop (the stages one by one) run the same
cycle. ``reset`` (the enable) starts the recipe from the measured state. ``hold()`` (a safety monitor's hold
reaction, or the operator) leaves force mode for a position hold and ends the cycle NOK; ``stop_cycle()`` is
the operator's stop: decompress, then hold.

pressd's RT child builds it without a recipe and with ``auto_start=False``: a position pipeline (the
force-capable controller in position mode, no limits: the position law untouched) until ``load(recipe)``
(outside the press cycle, the axis at rest) and ``start_cycle(t_s)`` (at a cycle boundary, from the
measurement); ``end_cycle(reason)`` ends a running cycle NOK where the sequencer can no longer act (a fault
that put the valve at null, a disable).

Extra columns: ``force_n`` (A1 p1 - A2 p2 from the transducers), ``force_cmd_n`` (the force reference of the
loop in command, or the force itself in position control), ``force_sel`` (which loop commands:
:data:`~presscontrol.control.force.SEL_NAMES`), ``cycle_step`` (the step index; -2 an implicit decompress,
len(steps) once done), ``cycle_phase`` (:data:`~presscontrol.cycle.sequencer.PHASE_NAMES`), ``ref_variable``
(the controlled variable of the reference, ``setpoint.variable``: :data:`~presscontrol.control.reference.VARIABLE_NAMES`).
"""

from __future__ import annotations

from presscontrol.control import registry
from presscontrol.control.force import MODE_POSITION, make_force_controller
from presscontrol.control.pipeline import Pipeline
from presscontrol.cycle.sequencer import DONE
from presscontrol.hydraulics import HydraulicModel
from presscontrol.trajectory import HoldTrajectory

CYCLE_COLUMNS = ("cycle_step", "cycle_phase", "ref_variable")


class CyclePipeline(Pipeline):
    __slots__ = ("seq", "recipe", "_ci", "auto_start")

    def __init__(self, model, control_params, controller_name, recipe, start_m: float, auto_start: bool = True,
                 curve_points: int | None = None):
        super().__init__(model, control_params, controller_name, HoldTrajectory(start_m))
        # the force-capable variants' diagnostics (force_n, force_cmd_n, force_sel, ...) from the registry
        self.columns = self.columns + registry.diagnostic_columns(exclude=self.columns + CYCLE_COLUMNS, force=True) + CYCLE_COLUMNS
        self.values = [0.0] * len(self.columns)
        self._ci = self.columns.index(CYCLE_COLUMNS[0])
        self.recipe = None
        self.seq = None
        self.auto_start = bool(auto_start)
        self._use(make_force_controller(controller_name, model, control_params))
        if recipe is not None:
            self.load(recipe, curve_points)

    def load(self, recipe, curve_points: int | None = None) -> None:
        """Compile ``recipe`` (a validated Recipe) into a fresh sequencer (allocates its curve buffers:
        ``curve_points`` of them, None: the recipe's ``curve_max_points``). Not while a cycle runs."""
        from presscontrol.cycle.sequencer import RUNNING, Sequencer

        if self.seq is not None and self.seq.state == RUNNING:
            raise RuntimeError("a press cycle is running: load the next recipe after it")
        self.recipe = recipe
        self.seq = Sequencer(recipe, self, curve_points)

    def reset(self, t_s, x1_m, p1_pa, p2_pa) -> None:
        """Enable: bumpless start from the measurement, and (``auto_start``) the recipe's first step."""
        self.controller.set_force(MODE_POSITION)
        self.controller.set_limits(False)
        super().reset(t_s, x1_m, p1_pa, p2_pa)
        if self.auto_start and self.seq is not None:
            self.seq.start(t_s, x1_m, 0.0, self.model.hydraulic_force_n(p1_pa, p2_pa))
            self.reference(t_s)

    def start_cycle(self, t_s: float) -> None:
        """Start the loaded recipe at its first step from the present measurement (the axis enabled, at rest;
        the caller runs it between the estimate and the reference stage: the sequencer acts in this cycle)."""
        if self.seq is None:
            raise RuntimeError("no recipe loaded")
        self.seq.start(t_s, self.x1, self.x2, self.model.hydraulic_force_n(self.p1, self.p2))

    @property
    def cycle_running(self) -> bool:
        return self.seq is not None and self.seq.state == 1  # sequencer.RUNNING

    def end_cycle(self, reason: str) -> None:
        """End the cycle (running or not yet started) NOK with ``reason``: the sequencer no longer acts;
        position mode."""
        seq = self.seq
        if seq is not None and not seq.done:
            seq._fail(reason)
            seq.state = DONE
            seq.t_cycle1 = self._t_last
            seq.final_x = self.x1
        self.controller.set_force(MODE_POSITION)
        self.controller.set_limits(False)

    def switch_controller(self, name: str) -> None:
        raise NotImplementedError("a press cycle keeps its controller: switch between cycles")

    def reference(self, t_s: float) -> float:
        seq = self.seq
        if seq is None:
            return Pipeline.reference(self, t_s)
        seq.update(t_s, self.x1, self.x2, self.model.hydraulic_force_n(self.p1, self.p2))
        x = Pipeline.reference(self, t_s)
        if seq.handback:
            # force -> position: the position law starts from the measurement and the new reference, with the
            # command in force (the controllers' bumpless reset: EDO presets d_hat, PID its integral)
            seq.handback = False
            self.controller.reset(self.x1, self.x2, self.p1, self.p2, self.x1d, self.v1d, self.a1d, self.j1d, self.u)
        return x

    def hold(self) -> None:
        """Hold the present position (a safety monitor's hold reaction): force mode ends, the part is NOK."""
        self.end_cycle("held (safety reaction or operator)")
        Pipeline.hold(self)

    def stop_cycle(self) -> None:
        """The operator's stop during a cycle: decompress, then hold the position."""
        if self.seq is None:
            return
        self.seq.stop(self._t_last, self.x1, self.x2, self.model.hydraulic_force_n(self.p1, self.p2))

    def publish(self, u_ctrl_v: float, u_v: float) -> None:
        Pipeline.publish(self, u_ctrl_v, u_v)
        v = self.values
        i = self._ci
        seq = self.seq
        if seq is None:
            v[i] = -1.0
            v[i + 1] = 0.0
        else:
            v[i] = float(seq.k)
            v[i + 1] = float(seq.phase)
        v[i + 2] = float(self.setpoint.variable)


def make_cycle_pipeline(press_config, controller_name, recipe, start_m: float) -> CyclePipeline:
    """The cycle pipeline for a PressConfig, a controller name (None: the default) and a Recipe, the ram at
    ``start_m``."""
    model = HydraulicModel(press_config.press)
    cp = press_config.control
    return CyclePipeline(model, cp, controller_name or cp.default_controller, recipe, start_m)


def scenario_cycle_pipeline(loaded, press_config, controller_name):
    """The cycle pipeline of a LoadedScenario that names a recipe (None: it names none), the recipe checked
    against ``press_config`` and the simulated plant's relief valve; the ram starts at the trajectory's start."""
    scn = loaded.scenario
    if scn.recipe is None:
        return None
    from presscontrol.cycle.recipe import load_recipe
    from presscontrol.sim.plant import reference_start

    rel = scn.plant.relief
    recipe = load_recipe(loaded.path.parent / scn.recipe, press_config,
                         rel.pressure_pa if rel.chamber in ("cap", "both") else None)
    return make_cycle_pipeline(press_config, controller_name, recipe, reference_start(scn.trajectory))


__all__ = ["CyclePipeline", "make_cycle_pipeline", "scenario_cycle_pipeline", "CYCLE_COLUMNS"]
