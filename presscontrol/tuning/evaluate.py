"""One closed-loop run as a picklable case, its figures, and running many cases on at most two processes.

A :class:`Case` names a scenario file, a controller, gain overrides of that controller's record in the
scenario's press configuration, an optional perturbed plant (:class:`~presscontrol.tuning.spread.PlantSample`)
and a duration. :func:`run_case` builds the pipeline from the UNPERTURBED configuration (the controller keeps
the nominal model and gets only the gain overrides) and the plant from the perturbed scenario, runs it with
:func:`presscontrol.sim.runner.simulate` and returns the figures every tool here uses:

* ``max_abs_error_true_m``, ``max_abs_error_outside_steps_true_m``, ``rms_error_true_m`` (true position minus reference
  after the scenario's ``metric_start_s``), ``peak_abs_u_v``, ``rms_du_v`` (rms of the per-cycle command
  change), as in ``pressctl compare``;
* ``finite`` (position and command stayed finite, the plant never got a non-finite command) and
  ``diverged``: not finite, or max|e| above :data:`DIVERGED_M` (1 mm).

A case of ``kind="enable"`` is the bumpless-enable check instead (:func:`enable_kick`): the scenario's press
(unperturbed) at rest at :data:`ENABLE_HOLD_M`, the controller enabled holding there, and the largest |u| in
the first :data:`ENABLE_WINDOW_S` as ``enable_kick_v`` (tests/sim/test_closed_loop.py requires < 50 mV).
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from presscontrol.tuning.spread import PlantSample, perturb

#: a run whose max|e| exceeds this [m] (or that produced a non-finite signal) counts as diverged
DIVERGED_M = 1e-3
#: the most processes any tool here uses (the machine is shared)
MAX_JOBS = 2
#: the bumpless-enable check: the ram at rest here [m], the command watched this long [s] after the enable
ENABLE_HOLD_M = 0.1
ENABLE_WINDOW_S = 0.05


@dataclass(frozen=True)
class Case:
    scenario: str
    controller: str
    gains: tuple = ()  # ((key, value), ...) overrides of control.<controller>
    plant: PlantSample | None = None
    duration_s: float | None = None  # None: the scenario's duration_s
    tag: str = ""
    kind: str = "track"  # "track": the scenario's run; "enable": the bumpless-enable check (enable_kick)


_loaded: dict = {}


def _load(path):
    from presscontrol.config import load_scenario

    if path not in _loaded:
        _loaded[path] = load_scenario(path)
    return _loaded[path]


def with_gains(config, controller: str, gains) -> object:
    """``config`` (a PressConfig) with the gain record of ``controller`` changed by ``gains`` (a mapping or
    (key, value) pairs). The record's own ``check()`` must pass (ConfigError otherwise)."""
    from presscontrol.errors import ConfigError

    gains = dict(gains)
    if not gains:
        return config
    rec = getattr(config.control, controller)
    rec2 = dataclasses.replace(rec, **gains)
    problems = list(getattr(rec2, "check", lambda: [])())
    if problems:
        raise ConfigError([(f"control.{controller}.{k}", v, e) for k, v, e in problems])
    return dataclasses.replace(config, control=dataclasses.replace(config.control, **{controller: rec2}))


def enable_kick(case: Case) -> dict:
    """The bumpless-enable check of a ``kind="enable"`` case (module docstring): ``enable_kick_v``, the
    largest |u| [V] in the :data:`ENABLE_WINDOW_S` after the controller is enabled on the press at rest."""
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.params import TrajectoryParams
    from presscontrol.sim.plant import Plant

    base = _load(case.scenario)
    cfg = with_gains(base.config, case.controller, case.gains)
    hold = TrajectoryParams(kind="hold", start_m=ENABLE_HOLD_M)
    scn = dataclasses.replace(base.scenario, trajectory=hold,
                              plant=dataclasses.replace(base.scenario.plant, initial_position_m=ENABLE_HOLD_M))
    loaded = dataclasses.replace(base, scenario=scn)
    pipe = make_pipeline(cfg, case.controller, hold)
    dt = 1.0 / cfg.loop.rate_hz
    plant = Plant.from_scenario(loaded, dt_s=dt)
    x, p1, p2 = plant.measure()
    pipe.reset(0.0, x, p1, p2)
    kick = 0.0
    for k in range(int(round(ENABLE_WINDOW_S / dt))):
        x, p1, p2 = plant.measure()
        u = pipe.step(k * dt, dt, x, p1, p2)
        kick = max(kick, abs(u)) if math.isfinite(u) else math.inf
        plant.step(u)
    return {"enable_kick_v": kick, "finite": math.isfinite(kick), "diverged": False, "scenario": base.name,
            "controller": case.controller, "tag": case.tag}


def run_case(case: Case) -> dict:
    """Run one case in this process; the figures of the module docstring plus the case's identity."""
    import numpy as np

    if case.kind == "enable":
        return enable_kick(case)

    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.sim.plant import Plant
    from presscontrol.sim.runner import simulate

    base = _load(case.scenario)
    cfg = with_gains(base.config, case.controller, case.gains)
    pipe = make_pipeline(cfg, case.controller, base.scenario.trajectory)
    plant_scn = perturb(base, case.plant)
    plant = Plant.from_scenario(plant_scn)
    T = case.duration_s if case.duration_s is None else min(case.duration_s, base.scenario.duration_s)
    res = simulate(base, pipe, duration_s=T, plant=plant, controller=case.controller)
    s = res.summary()
    cols = [res.columns.index(c) for c in ("x1_true_m", "u_v")]
    finite = bool(np.isfinite(res.data[:, cols]).all()) and not plant.bad_commands
    out = {k: s.get(k) for k in ("max_abs_error_true_m", "max_abs_error_outside_steps_true_m", "rms_error_true_m", "peak_abs_u_v",
                                 "rms_du_v", "duration_s", "wall_s")}
    for k, v in list(out.items()):
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = math.inf
            finite = False
    emax = out["max_abs_error_true_m"]
    out["finite"] = finite
    out["diverged"] = (not finite) or emax is None or emax > DIVERGED_M
    out["scenario"] = base.name
    out["controller"] = case.controller
    out["tag"] = case.tag
    return out


class Runner:
    """Runs lists of cases, in order, on ``jobs`` processes (at most :data:`MAX_JOBS`; 1: in this process).
    Use as a context manager so that the worker pool is closed."""

    def __init__(self, jobs: int | None = None):
        n = jobs if jobs is not None else min(MAX_JOBS, os.cpu_count() or 1)
        self.jobs = max(1, min(int(n), MAX_JOBS))
        self._pool = None

    def __enter__(self):
        if self.jobs > 1:
            import multiprocessing as mp

            ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
            self._pool = ctx.Pool(self.jobs)
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        return False

    def map(self, cases) -> list[dict]:
        cases = list(cases)
        if self._pool is None or len(cases) <= 1:
            return [run_case(c) for c in cases]
        # the longest first so that the two workers finish together
        order = sorted(range(len(cases)), key=lambda i: -(cases[i].duration_s or 1e9))
        out = self._pool.map(run_case, [cases[i] for i in order], chunksize=1)
        res = [None] * len(cases)
        for i, r in zip(order, out):
            res[i] = r
        return res
