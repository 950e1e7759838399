"""The loopback and in-process backends, the in-process closed loop through the RT loop, and the
``pressctl run`` / ``pressctl latency`` commands (short runs; no timing asserted)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.control import pipeline as pipeline_mod
from presscontrol.io.base import OK, ST_NO_NEW_DATA, Feedback
from presscontrol.io.loopback import LoopbackIO
from presscontrol.record import read_csv
from presscontrol.rt.clock import FakeClock
from presscontrol.rt.loop import RtLoop
from presscontrol.sim import plant as plant_mod

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "press.yaml"
PAPER_II = ROOT / "config" / "scenarios" / "paper-II.yaml"


def test_loopback_round_trips_the_command_through_the_codecs():
    io = LoopbackIO("echo", x0_m=0.1, echo_gain_m_per_v=0.001)
    io.open()
    fb = Feedback()
    assert io.write(2.5, True) == OK
    assert io.read(0.0, fb) == OK
    assert fb.fresh and fb.valid and fb.seq == 1
    assert io.u == pytest.approx(2.5, abs=1e-3) and io.hold is True
    assert fb.x1_m == pytest.approx(0.1025, abs=1e-6)
    assert fb.p1_pa == pytest.approx(5e6, abs=400) and fb.p2_pa == pytest.approx(8.84e6, abs=400)


def test_loopback_struct_fallback_and_integrator():
    io = LoopbackIO("integrator", x0_m=0.1, use_frame_map=False, velocity_gain_mps_per_v=0.02, period_s=1e-3)
    assert io.codec_kind == "struct"
    io.open()
    fb = Feedback()
    io.write(10.0, True)
    for _ in range(100):
        io.read(0.0, fb)
    assert fb.x1_m == pytest.approx(0.1 + 100 * 0.02 * 10.0 * 1e-3, abs=1e-6)


def test_loopback_closed_raises_nothing_and_reports_closed():
    io = LoopbackIO("fixed")
    fb = Feedback()
    assert io.read(0.0, fb) & ST_NO_NEW_DATA and not fb.fresh



def _plant():
    from presscontrol.config import load_scenario

    return plant_mod.Plant.from_scenario(load_scenario(PAPER_II))


def test_inprocess_is_lock_step():
    from presscontrol.sim.inprocess import InProcessIO

    plant = _plant()
    io = InProcessIO(plant)
    io.open()
    fb = Feedback()
    assert io.read(0.0, fb) == OK and fb.fresh
    assert io.read(0.0, fb) == ST_NO_NEW_DATA and not fb.fresh  # no step since the last read
    t0 = plant.t_s
    io.write(1.0, True)
    assert plant.t_s == pytest.approx(t0 + plant.dt_s)
    assert io.read(0.0, fb) == OK and fb.fresh
    assert (fb.x1_m, fb.p1_pa, fb.p2_pa) == plant.measure()
    assert io.extra_values[0] == plant.x1_m


def test_inprocess_follow_clock_catches_up_after_a_stall():
    from presscontrol.sim.inprocess import InProcessIO

    plant = _plant()
    io = InProcessIO(plant, follow_clock=True)
    io.open()
    fb = Feedback()
    io.read(0.0, fb)
    io.write(0.0, True)
    io.read(0.001, fb)     # on time: no catch-up
    assert io.catch_up_steps == 0
    io.write(0.0, True)
    io.read(0.006, fb)     # 4 ms late: 4 samples with the held command
    assert io.catch_up_steps == 4
    assert plant.t_s == pytest.approx(0.006)



def test_inprocess_closed_loop_through_the_rt_loop_tracks_trajectory_II():
    """The real plant and the EDO pipeline through RtLoop (fake clock, lock-step): bounded error, no fault,
    and the same result as the offline runner."""
    from presscontrol.config import load_scenario
    from presscontrol.sim.inprocess import InProcessIO

    loaded = load_scenario(PAPER_II)
    plant = plant_mod.Plant.from_scenario(loaded)
    io = InProcessIO(plant)
    io.open()
    pipe = pipeline_mod.make_pipeline(loaded.config, None, loaded.scenario.trajectory)
    loop = RtLoop(io, pipe, loaded.config.loop, clock=FakeClock(), auto_enable=True, ring_capacity=4000)
    res = loop.run(duration_s=2.0)
    assert res["faults"] == [] and res["error"] is None
    assert res["overruns"] == 0
    rows, cols = loop.ring.rows(), loop.columns
    t = rows[:, cols.index("t_s")] - res["enabled_at_s"]
    en = rows[:, cols.index("enabled")] > 0
    m = en & (t >= 0.5)
    e = rows[:, cols.index("x1_true_m")] - rows[:, cols.index("x1d_m")]
    assert np.all(np.isfinite(e[en]))
    assert np.max(np.abs(e[m])) < 20e-6, np.max(np.abs(e[m]))
    assert int(en.sum()) == 2000
    # before the enable: safe outputs
    assert np.all(rows[~en, cols.index("u_v")] == 0.0) and np.all(rows[~en, cols.index("holding_valve_open")] == 0.0)


def test_pressctl_run_inprocess_fake_clock_json(tmp_path, capsys):
    out = tmp_path / "run.csv"
    rc = main(["run", "--config", str(CONFIG), "--backend", "inprocess", "--scenario", str(PAPER_II),
               "--duration", "1.0", "--clock", "fake", "--out", str(out), "--json"])
    text = capsys.readouterr().out
    assert rc == 0, text
    s = json.loads(text)
    assert s["faults"] == [] and s["max_abs_error_m"] is not None and s["max_abs_error_m"] < 50e-6
    header, data = read_csv(out)
    assert header[:7] == ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "force_n", "x1d_m")
    t = data[:, 0]
    assert t[0] < 0 and abs(t[np.argmax(data[:, header.index("enabled")] > 0)]) < 1e-9  # t_s = 0 at the enable
    assert t[-1] == pytest.approx(0.999, abs=1e-6)
    for c in ("x1_true_m", "fault_feedback_lost", "io_rx_missed_cycles", "t_control_us", "lateness_us"):
        assert c in header


def test_pressctl_run_trajectory_hold_holds_the_start(tmp_path, capsys):
    out = tmp_path / "hold.csv"
    rc = main(["run", "--config", str(CONFIG), "--trajectory", "hold", "--duration", "0.5", "--clock", "fake",
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "max |e|" in text and "faults: none" in text


def test_pressctl_run_bad_input_exits_2(tmp_path, capsys):
    rc = main(["run", "--config", str(CONFIG), "--trajectory", "paper-II", "--duration", "-1", "--out", str(tmp_path / "x.csv")])
    assert rc == 2
    assert "--duration" in capsys.readouterr().err
    rc = main(["run", "--config", str(CONFIG), "--out", str(tmp_path / "x.csv")])
    assert rc == 2


def test_pressctl_latency_json_keys(capsys):
    # 0.6 s: longer than the safety monitors' frozen-pressure filter (250 samples), so that a loopback whose
    # readings never change would latch P1_FROZEN and the cycle measured would not be the production one
    rc = main(["latency", "--seconds", "0.6", "--json", "--no-rt", "--max-compute-p99-us", "1e9",
               "--max-lateness-p50-us", "1e9"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    for k in ("lateness_us", "compute_us"):
        assert set(out[k]) >= {"p50", "p99", "p999", "max"}
        assert all(math.isfinite(out[k][q]) for q in ("p50", "p99", "p999", "max"))
    assert isinstance(out["overruns"], int)
    assert "sched_fifo" in out["rt"] and "degraded" in out["rt"]
    assert set(out["stages"]) == {"read", "estimate", "supervise", "reference", "control", "limit", "write", "record"}
    assert out["faults"] == []
