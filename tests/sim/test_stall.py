"""The stall policy in the closed loop, for every controller: RtLoop + InProcessIO following the (fake) wall
clock, as pressd runs the simulated press, with one late wake-up injected in the middle of a fast move. The
press moves on under the held command during the stall; the pipeline then integrates one clamped period
(``control.dt_max_periods``), so the command does not kick and the error comes back; a stall of at least
``loop.overrun_fault_slots`` slots latches LOOP_OVERRUN (valve null, holding valve closed)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.rt.clock import FakeClock
from presscontrol.rt.loop import LOOP_OVERRUN, RtLoop, fault_names
from presscontrol.sim.inprocess import InProcessIO
from presscontrol.sim.plant import Plant

SCEN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
T_STALL = 1.2       # s after the enable: the 160 mm downstroke of moves.yaml, at 0.2 m/s
DURATION = 1.8


def run(controller, stall_s, loop_changes=None):
    loaded = load_scenario(SCEN / "moves.yaml")
    cfg = loaded.config
    if loop_changes:
        cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, **loop_changes))
    pipe = make_pipeline(cfg, controller, loaded.scenario.trajectory)
    plant = Plant.from_scenario(loaded, dt_s=1e-3)
    io = InProcessIO(plant, follow_clock=True)
    io.open()
    clock = FakeClock()
    loop = RtLoop(io, pipe, cfg.loop, clock=clock, auto_enable=True, ring_capacity=5000)
    # the enable happens after settle_cycles; the stall is placed relative to it
    t_enable = (cfg.loop.settle_cycles + 1) * 1e-3
    if stall_s:
        clock.stall_at(t_enable + T_STALL, stall_s)
    res = loop.run(duration_s=DURATION)
    rows = loop.ring.rows()
    c = loop.columns
    col = {n: rows[:, c.index(n)] for n in ("t_s", "u_v", "x1_true_m", "x1d_m", "enabled")}
    col["t"] = col["t_s"] - res["enabled_at_s"]
    col["e"] = col["x1_true_m"] - col["x1d_m"]
    return res, col, pipe


@pytest.mark.parametrize("controller", ["edo", "arc", "pid_ff"])
def test_a_50_ms_stall_in_a_move_neither_kicks_nor_loses_the_track(controller):
    res, c, pipe = run(controller, 0.05)
    assert res["fault_bits"] == 0, fault_names(res["fault_bits"])
    assert res["max_missed_in_one"] >= 45
    assert pipe.stalls == 1
    t, u, e = c["t"], c["u_v"], c["e"]
    k = int(np.argmax(np.diff(t) > 0.02)) + 1          # the first cycle after the stall
    assert t[k] - t[k - 1] == pytest.approx(0.051, abs=2e-3)
    # no command step above 0.5 V at the stall (the rest of the move's steps are far smaller)
    du = np.abs(np.diff(u[k - 5:k + 50]))
    assert du.max() < 0.5, du.max()
    # back on track within 0.2 s: compared with the same run without the stall
    _, c0, _ = run(controller, 0.0)
    after = (t >= t[k] + 0.2) & (t <= DURATION)
    e0 = np.interp(t[after], c0["t"], c0["e"])
    assert np.max(np.abs(e[after] - e0)) < 50e-6
    if controller == "edo":  # and within 50 um of the reference itself, 0.2 s after the stall
        back = (t >= t[k] + 0.2) & (t <= t[k] + 0.3)
        assert np.max(np.abs(e[back])) < 50e-6


def test_a_stall_of_the_configured_slots_latches_loop_overrun():
    res, c, _ = run("edo", 0.03, loop_changes=dict(overrun_fault_slots=25))
    assert res["fault_bits"] & LOOP_OVERRUN, fault_names(res["fault_bits"])
    k = int(np.argmax(np.diff(c["t"]) > 0.02)) + 1
    # from the cycle after the stall on: valve null, loop disabled
    assert np.all(c["u_v"][k + 1:] == 0.0) and np.all(c["enabled"][k + 1:] == 0.0)


def test_the_default_policy_latches_a_long_stall_and_rides_through_a_short_one():
    from presscontrol.rt.params import LoopParams

    assert LoopParams().overrun_fault_slots > 50
    res, _, _ = run("edo", 0.15)
    assert res["fault_bits"] & LOOP_OVERRUN, fault_names(res["fault_bits"])
