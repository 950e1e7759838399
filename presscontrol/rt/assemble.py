"""The loop assembly: the one place where a backend, a pipeline, the safety monitors, the validity ranges and
the ring are put together into an :class:`~presscontrol.rt.loop.RtLoop`.

Used by ``pressctl run``, ``pressctl latency``, pressd's RT child and the tests, so that each of them runs
the same cycle: the backend from the registry (:mod:`presscontrol.rt.backends`), the safety monitor of the
configuration (:func:`presscontrol.safety.monitor.safety_monitor`) after any extra monitors, its hold mask,
and the measurement's validity ranges from the sensor records (:func:`validity_ranges`).
"""

from __future__ import annotations

from pathlib import Path

from presscontrol.rt.backends import BackendContext, backend_names, make_backend, register_backend  # noqa: F401


def validity_ranges(sensors) -> tuple[tuple[float, float], tuple[float, float]]:
    """``(x1_range_m, p_range_pa)``: what a valid reading may be, from the sensor records. Position: the
    transducer's ``range_min_m .. range_max_m``. Pressure: the 4-20 mA transmitter's NAMUR NE 43 limits,
    ``(current_min_ma - 4) / 16 x range_pa .. (current_max_ma - 4) / 16 x range_pa`` (-0.625 .. 26.56 MPa for
    the shipped 25 MPa transducers at 3.6 / 21 mA): below is a broken wire, above a short. (The safety
    monitor's P1/P2_TRANSDUCER windows, ``safety.pressure_margin_pa``, are narrower and name the transducer.)"""
    pos = sensors.position
    pr = sensors.pressure
    p_lo = (float(pr.current_min_ma) - 4.0) / 16.0 * float(pr.range_pa)
    p_hi = (float(pr.current_max_ma) - 4.0) / 16.0 * float(pr.range_pa)
    return (float(pos.range_min_m), float(pos.range_max_m)), (p_lo, p_hi)


def make_pipeline(cfg, controller=None, trajectory=None, *, scenario=None, press_cycles=False, x0_m=None):
    """The controller pipeline: a scenario with a recipe runs its press cycle; ``press_cycles`` (pressd) gives
    a force-capable controller's :class:`~presscontrol.cycle.pipeline.CyclePipeline` (able to run the
    identification stroke, :func:`~presscontrol.ident.daemon.stroke_capable`) in position mode holding
    ``x0_m`` until a recipe or a stroke comes; otherwise the position pipeline on ``trajectory`` (TrajectoryParams)."""
    from presscontrol.control.pipeline import make_pipeline as position_pipeline
    from presscontrol.params import TrajectoryParams

    if scenario is not None:
        from presscontrol.cycle.pipeline import scenario_cycle_pipeline

        pipe = scenario_cycle_pipeline(scenario, cfg, controller)
        if pipe is not None:
            return pipe
        if trajectory is None:
            trajectory = scenario.scenario.trajectory
    if press_cycles:
        from presscontrol.control.force import FORCE_CONTROLLERS

        name = controller or cfg.control.default_controller
        x0 = 0.1 if x0_m is None else float(x0_m)
        if name in FORCE_CONTROLLERS:
            from presscontrol.cycle.pipeline import CyclePipeline
            from presscontrol.hydraulics import HydraulicModel
            from presscontrol.ident.daemon import stroke_capable  # and the identification stroke

            return stroke_capable(CyclePipeline)(HydraulicModel(cfg.press), cfg.control, name, None, x0, auto_start=False)
        return position_pipeline(cfg, controller, TrajectoryParams(kind="hold", start_m=x0))
    return position_pipeline(cfg, controller, trajectory if trajectory is not None else TrajectoryParams(kind="hold"))


def assemble_loop(cfg, backend, pipeline, loop_params=None, *, clock=None, auto_enable=False, ring_capacity=None,
                  make_ring=None, on_enable=None, monitors=(), boundary=(), close_backend=True, safety=True):
    """The RtLoop of a press configuration. ``monitors`` run before the safety monitor (``safety=False``:
    only the loop's own checks and ``monitors``); ``boundary``: the mode manager's hooks. The ring: a private
    one of ``ring_capacity`` rows (default ``loop.ring_capacity_cycles``), or ``make_ring(columns)`` (e.g. in
    shared memory; its ``ring`` attribute or itself is the RingBuffer, and it is kept as ``loop.ring_owner``)."""
    from presscontrol.rt.loop import RtLoop
    from presscontrol.rt.params import LoopParams

    lp = loop_params or getattr(cfg, "loop", None) or LoopParams()
    x1_range, p_range = validity_ranges(cfg.sensors)
    if safety:
        from presscontrol.safety.monitor import safety_loop_kwargs

        mon_kw = safety_loop_kwargs(cfg, monitors)
    else:
        mon_kw = {"monitors": tuple(monitors), "hold_mask": 0}
    kw = dict(clock=clock, auto_enable=auto_enable, x1_range_m=x1_range, p_range_pa=p_range, on_enable=on_enable,
              boundary=tuple(boundary), close_backend=close_backend, **mon_kw)
    if make_ring is None:
        loop = RtLoop(backend, pipeline, lp, ring_capacity=ring_capacity, **kw)
        loop.ring_owner = None
        return loop
    # the ring's columns are the loop's: a probe loop (one row, never run) names them first
    probe = dict(kw, close_backend=False)
    columns = RtLoop(backend, pipeline, lp, ring_capacity=1, **probe).columns
    owner = make_ring(columns)
    ring = getattr(owner, "ring", owner) if owner is not None else None
    try:
        loop = RtLoop(backend, pipeline, lp, recorder=ring, ring_capacity=ring_capacity, **kw)
    except BaseException:
        if owner is not None and hasattr(owner, "destroy"):
            owner.destroy()
        raise
    loop.ring_owner = owner
    return loop


def context(cfg, cfg_path, loop_params=None, **options) -> BackendContext:
    from presscontrol.rt.params import LoopParams

    return BackendContext(cfg=cfg, cfg_path=Path(cfg_path), loop=loop_params or getattr(cfg, "loop", None) or LoopParams(),
                          **options)


__all__ = ["validity_ranges", "make_pipeline", "assemble_loop", "context", "backend_names", "make_backend",
           "register_backend", "BackendContext"]
