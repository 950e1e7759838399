"""The loop's rehearsal (LoopParams.rehearse): the pipeline's private copy run in the spin window changes
nothing the loop commands or records. RtLoop + InProcessIO (the simulated press) on a fake clock, the same
run with and without it, for every controller: every recorded column but the timings is bit-identical."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.rt.clock import FakeClock
from presscontrol.rt.loop import RtLoop
from presscontrol.sim.inprocess import InProcessIO
from presscontrol.sim.plant import Plant

SCEN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
TIMING = {"period_us", "lateness_us", "compute_us"}


def run(controller, rehearse):
    loaded = load_scenario(SCEN / "moves.yaml")
    cfg = loaded.config
    lp = dataclasses.replace(cfg.loop, rehearse=rehearse, settle_cycles=5)
    pipe = make_pipeline(cfg, controller, loaded.scenario.trajectory)
    io = InProcessIO(Plant.from_scenario(loaded, dt_s=1e-3), follow_clock=True)
    io.open()
    loop = RtLoop(io, pipe, lp, clock=FakeClock(), auto_enable=True, ring_capacity=2000)
    res = loop.run(duration_s=0.6)
    keep = [i for i, c in enumerate(loop.columns) if c not in TIMING and not c.startswith("t_") or c == "t_s"]
    return res, loop.ring.rows()[:, keep], loop


@pytest.mark.parametrize("controller", ["edo", "arc", "pid_ff"])
def test_the_rehearsal_changes_nothing_the_loop_commands_or_records(controller):
    r0, rows0, loop0 = run(controller, False)
    r1, rows1, loop1 = run(controller, True)
    assert r0["rehearsals"] == 0 and loop0._shadow is None
    assert r1["rehearsals"] >= 590  # every closed-loop cycle after the first
    assert loop1._shadow is not None and loop1._shadow is not loop1.pipeline
    assert r0["fault_bits"] == r1["fault_bits"] == 0
    assert rows0.shape == rows1.shape
    assert np.array_equal(rows0, rows1, equal_nan=True)


def test_a_rehearsal_that_raises_stops_rehearsing_and_the_loop_goes_on():
    loaded = load_scenario(SCEN / "moves.yaml")
    cfg = loaded.config
    pipe = make_pipeline(cfg, "edo", loaded.scenario.trajectory)
    io = InProcessIO(Plant.from_scenario(loaded, dt_s=1e-3), follow_clock=True)
    io.open()
    loop = RtLoop(io, pipe, dataclasses.replace(cfg.loop, settle_cycles=5), clock=FakeClock(), auto_enable=True,
                  ring_capacity=500)

    class Broken:  # the copy's controller raises (the real pipeline's is untouched)
        def update(self, *args):
            raise RuntimeError("the copy broke")

    loop._shadow.controller = Broken()
    res = loop.run(duration_s=0.1)
    assert res["error"] is None and res["fault_bits"] == 0 and res["rehearsals"] == 0
    assert loop._shadow is None and res["enable_cycle"] == 5
