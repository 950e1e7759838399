"""The control cycle's non-I/O stages with a press-cycle recipe: :class:`CyclePipeline`.

A :class:`~presscontrol.control.pipeline.Pipeline` whose controller is the force-capable variant of the named
controller (:func:`~presscontrol.control.force.make_force_controller`) and whose ``reference`` stage first
runs the recipe's :class:`~presscontrol.cycle.sequencer.Sequencer` on the measurement of this cycle (after
``estimate``), so that the offline runner (``step``) and the RT loop (the stages one by one) run the same
cycle. ``reset`` (the enable) starts the recipe from the measured state. ``hold()`` (a safety monitor's hold
reaction, or the operator) leaves force mode for a position hold and ends the cycle NOK; ``stop_cycle()`` is
the operator's stop: decompress, then hold.

Extra columns: ``force_n`` (A1 p1 - A2 p2 from the transducers), ``force_cmd_n`` (the force reference of the
loop in command, or the force itself in position control), ``force_sel`` (which loop commands:
:data:`~presscontrol.control.force.SEL_NAMES`), ``cycle_step`` (the step index; -2 an implicit decompress,
len(steps) once done), ``cycle_phase`` (:data:`~presscontrol.cycle.sequencer.PHASE_NAMES`).
"""

from __future__ import annotations

from presscontrol.control.force import FORCE_DIAG, MODE_POSITION, make_force_controller
from presscontrol.control.pipeline import Pipeline
from presscontrol.cycle.sequencer import DONE
from presscontrol.hydraulics import HydraulicModel
from presscontrol.trajectory import HoldTrajectory

CYCLE_COLUMNS = ("cycle_step", "cycle_phase")


class CyclePipeline(Pipeline):
    __slots__ = ("seq", "recipe", "_ci")

    def __init__(self, model, control_params, controller_name, recipe, start_m: float):
        from presscontrol.cycle.sequencer import Sequencer

        super().__init__(model, control_params, controller_name, HoldTrajectory(start_m))
        self.columns = self.columns + tuple(c for c in FORCE_DIAG + CYCLE_COLUMNS if c not in self.columns)
        self.values = [0.0] * len(self.columns)
        self._ci = self.columns.index(CYCLE_COLUMNS[0])
        self.recipe = recipe
        self._use(make_force_controller(controller_name, model, control_params))
        self.seq = Sequencer(recipe, self)

    def reset(self, t_s, x1_m, p1_pa, p2_pa) -> None:
        """Enable: bumpless start from the measurement, and the recipe's first step."""
        self.controller.set_force(MODE_POSITION)
        super().reset(t_s, x1_m, p1_pa, p2_pa)
        self.seq.start(t_s, x1_m, 0.0, self.model.load_force(p1_pa, p2_pa))
        self.reference(t_s)

    def switch_controller(self, name: str) -> None:
        raise NotImplementedError("a press cycle keeps its controller: switch between cycles")

    def reference(self, t_s: float) -> float:
        seq = self.seq
        seq.update(t_s, self.x1, self.x2, self.model.load_force(self.p1, self.p2))
        x = Pipeline.reference(self, t_s)
        if seq.handback:
            # force -> position: the position law starts from the measurement and the new reference, with the
            # command in force (the controllers' bumpless reset: EDO presets d_hat, PID its integral)
            seq.handback = False
            self.controller.reset(self.x1, self.x2, self.p1, self.p2, self.x1d, self.v1d, self.a1d, self.j1d, self.u)
        return x

    def hold(self) -> None:
        """Hold the present position (a safety monitor's hold reaction): force mode ends, the part is NOK."""
        seq = self.seq
        if not seq.done:
            seq._fail("held (safety reaction or operator)")
            seq.state = DONE  # the sequencer no longer acts
            seq.t_cycle1 = self._t_last
            seq.final_x = self.x1
        self.controller.set_force(MODE_POSITION)
        Pipeline.hold(self)

    def stop_cycle(self) -> None:
        """The operator's stop during a cycle: decompress, then hold the position."""
        self.seq.stop(self._t_last, self.x1, self.x2, self.model.load_force(self.p1, self.p2))

    def publish(self, u_ctrl_v: float, u_v: float) -> None:
        Pipeline.publish(self, u_ctrl_v, u_v)
        v = self.values
        i = self._ci
        v[i] = float(self.seq.k)
        v[i + 1] = float(self.seq.phase)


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
