"""The plant-I/O backends by name: a registry looked up by name and imported lazily (as python-can's
``can/interfaces/__init__.py`` does for its interfaces).

``BACKENDS`` maps a name to ``"module:factory"`` and a one-line description; nothing is imported until a
backend is made, so ``--backend can`` does not need the simulator and ``--backend inprocess`` does not need
python-can. A factory is ``factory(ctx: BackendContext) -> (backend, loop_params)``: the backend is a
:class:`~presscontrol.io.base.PlantIO`, not yet open; ``loop_params`` is ``ctx.loop`` or a copy with what the
backend needs (the paced in-process press runs the loop in bus pacing). Adding a backend is one line::

    register_backend("canopen", "presscontrol.devices.backend:create_backend", "several CANopen nodes ...")

The CLI's ``--backend`` choices are :func:`backend_names`.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from dataclasses import dataclass
from pathlib import Path

from presscontrol.errors import ConfigError

#: name -> ("module:factory", description)
BACKENDS: dict[str, tuple[str, str]] = {}

#: how the in-process press keeps time: ``wall`` (it moves on while the loop stalls, as a real press:
#: stepped up to the wall clock), ``lockstep`` (one plant step per command: results independent of the
#: machine), ``paced`` (lock-step, paced like an I/O node at one sample per period; the loop in bus pacing)
PLANT_CLOCKS = ("wall", "lockstep", "paced")


def register_backend(name: str, target: str, doc: str = "") -> None:
    """Register (or replace) a backend: ``target`` is ``"package.module:factory"``, imported when first used."""
    if ":" not in target:
        raise ValueError(f"backend {name!r}: target {target!r} is not 'module:factory'")
    BACKENDS[str(name)] = (str(target), str(doc))


def backend_names() -> tuple[str, ...]:
    return tuple(BACKENDS)


@dataclass
class BackendContext:
    """What a backend factory may use: the press configuration (``cfg``, loaded from ``cfg_path``), the loop's
    settings, and the entry point's options (``None``: the configuration's own)."""

    cfg: object
    cfg_path: Path
    loop: object
    scenario: object = None        # a LoadedScenario (inprocess: its plant; None: the nominal press)
    trajectory: object = None      # TrajectoryParams (inprocess without a scenario: where the ram starts)
    channel: str | None = None     # can: the CAN channel (default can.channel of the config)
    interface: str | None = None   # can: the python-can interface (default can.interface of the config)
    plant_clock: str = "wall"      # inprocess: one of PLANT_CLOCKS

    def frame_map(self):
        """The configuration's frame map (relative to the configuration file); errors name the file."""
        from presscontrol.frames import load_frame_map

        return load_frame_map((Path(self.cfg_path).parent / self.cfg.frame_map).resolve())


def make_backend(name: str, ctx: BackendContext):
    """``(backend, loop_params)`` for the backend ``name`` (not opened). An unknown name is a ConfigError
    naming ``--backend`` and the registered names."""
    entry = BACKENDS.get(name)
    if entry is None:
        raise ConfigError([("--backend", name, "one of " + ", ".join(BACKENDS))])
    mod, _, fn = entry[0].partition(":")
    try:
        factory = getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise ConfigError([("--backend", name, f"an importable backend ({entry[0]}: {exc})")]) from None
    return factory(ctx)


# ---------------------------------------------------------------------------------------------- the factories
def inprocess(ctx: BackendContext):
    """The simulated press stepped in the RT process (the scenario's plant, or the nominal press)."""
    from presscontrol.sim.inprocess import InProcessIO
    from presscontrol.sim.plant import Plant, reference_start

    if ctx.plant_clock not in PLANT_CLOCKS:
        raise ConfigError([("plant clock", ctx.plant_clock, "one of " + ", ".join(PLANT_CLOCKS))])
    T = 1.0 / ctx.loop.rate_hz
    if ctx.scenario is not None:
        plant = Plant.from_scenario(ctx.scenario, dt_s=T)
    else:
        plant = Plant(ctx.cfg.press, None, ctx.cfg.sensors, seed=1, dt_s=T)
        if ctx.trajectory is not None:
            plant.reset(reference_start(ctx.trajectory))
    if ctx.plant_clock == "paced":
        return _paced_lockstep(InProcessIO, plant), dataclasses.replace(ctx.loop, pacing="bus")
    return InProcessIO(plant, follow_clock=ctx.plant_clock == "wall"), ctx.loop


def _paced_lockstep(cls, plant):
    """The simulated press for pressd, as the HIL rig runs its plant: lock-step (one plant step per command,
    so the plant's time is the loop's and a stall of the loop is a stall of the press, never a dead time in
    the control loop) and paced like an I/O node, one sample per period of the wall clock; the loop runs in
    bus pacing on it (``t_s`` = sample count x period). After a stall the samples resume at the next slot,
    with no catching up (the press waited too). In the loop's timer pacing with the loop's wall-clock time the
    reference would run ahead of the ram on every missed slot, which a press cycle reads as a contact."""

    class PacedInProcessIO(cls):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self._next = None

        def wait_feedback(self, timeout_s):
            T = self.plant.dt_s
            now = time.monotonic()
            nxt = self._next
            if nxt is None or nxt < now - T:
                nxt = now
            if nxt > now:
                time.sleep(nxt - now)
            self._next = nxt + T
            return True

    return PacedInProcessIO(plant)


def loopback(ctx: BackendContext):
    """An echo of the command through the frame map's codecs, no bus (latency and timing tests)."""
    from presscontrol.io.loopback import LoopbackIO

    T = 1.0 / ctx.loop.rate_hz
    return LoopbackIO("integrator", x0_m=0.125, stroke_m=ctx.cfg.press.stroke_m, period_s=T,
                      frame_map=ctx.frame_map()), ctx.loop


def can(ctx: BackendContext):
    """The press (or ``pressctl plant``) over python-can: the frame map, the ``can:`` section."""
    from presscontrol.io import can as can_mod

    params = getattr(ctx.cfg, "can", None) or can_mod.CanParams()
    changes = {}
    if ctx.channel is not None:
        changes["channel"] = ctx.channel
    if ctx.interface is not None:
        changes["interface"] = ctx.interface
    params = dataclasses.replace(params, **changes)
    return can_mod.CanIO(ctx.frame_map(), params, pacing=ctx.loop.pacing), ctx.loop


register_backend("inprocess", "presscontrol.rt.backends:inprocess", "the simulated press stepped in-process")
register_backend("can", "presscontrol.rt.backends:can", "the press over CAN (python-can: socketcan, virtual)")
register_backend("loopback", "presscontrol.rt.backends:loopback", "the command echoed through the frame map's codecs (timing only)")
register_backend("canopen", "presscontrol.devices.backend:create_backend",
                 "the CANopen nodes of the configuration's devices.canopen (CiA 408 valve, 404/401 transducers, 401 I/O)")


__all__ = ["BACKENDS", "PLANT_CLOCKS", "BackendContext", "backend_names", "make_backend", "register_backend"]
