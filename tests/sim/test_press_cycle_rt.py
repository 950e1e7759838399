"""The press cycle through the real-time loop (RtLoop + InProcessIO + FakeClock, the safety monitors of the
shipped press configuration), as ``pressctl run --scenario config/scenarios/press-cycle.yaml`` runs it: the
stages one by one, the same CyclePipeline as offline. No false alarm over the whole cycle; a fault during the
hold goes safe as everywhere (valve null, holding valve closed) and the cycle is NOK."""

import numpy as np

from presscontrol.cli import main
from presscontrol.config import load_scenario
from presscontrol.cycle.pipeline import scenario_cycle_pipeline
from presscontrol.cycle.result import part_result
from presscontrol.rt.clock import FakeClock
from presscontrol.rt.loop import RtLoop, fault_names
from presscontrol.safety import faults as F
from presscontrol.safety.monitor import FunctionMonitor, safety_loop_kwargs
from presscontrol.sim.inprocess import InProcessIO
from presscontrol.sim.plant import Plant

SCN = "config/scenarios/press-cycle.yaml"


def _loop(duration, events=()):
    ld = load_scenario(SCN)
    pipe = scenario_cycle_pipeline(ld, ld.config, None)
    plant = Plant.from_scenario(ld, dt_s=1e-3)
    io = InProcessIO(plant)
    io.open()
    pending = [list(e) for e in events]

    def at():
        for ev in pending:
            if ev[1] is not None and ev[0](pipe):
                ev[1](plant)
                ev[1] = None
        return 0

    kw = safety_loop_kwargs(ld.config, monitors=(FunctionMonitor("events", (), at),))
    loop = RtLoop(io, pipe, ld.config.loop, clock=FakeClock(), auto_enable=True, ring_capacity=int(duration * 1000) + 5000, **kw)
    res = loop.run(duration_s=duration)
    rows = loop.ring.rows()
    return pipe, loop, res, rows


def test_the_cycle_runs_in_the_rt_loop_without_a_false_alarm():
    pipe, loop, res, rows = _loop(8.0)
    assert res["fault_bits"] == 0, fault_names(res["fault_bits"])
    part = part_result(pipe.seq)
    assert part["result"] == "ok", part["nok_reason"]
    assert abs(part["values"]["hold_force_mean_n"] - 5e4) < 300.0
    c = loop.columns
    assert np.max(rows[:, c.index("active_bits")]) == 0.0
    assert np.max(np.abs(np.diff(rows[:, c.index("u_v")]))) <= 0.1


def test_a_wire_break_during_the_hold_goes_safe():
    hold = lambda p: p.seq.step is not None and p.seq.step.name == "hold" and p._t_last - p.seq.t0_step > 0.3  # noqa: E731
    pipe, loop, res, rows = _loop(6.0, events=[(hold, lambda plant: plant.inject_fault("p1_wire_break"))])
    assert res["fault_bits"] & F.P1_TRANSDUCER, fault_names(res["fault_bits"])
    c = loop.columns
    first = int(np.argmax(rows[:, c.index("fault_bits")] != 0))
    assert np.all(rows[first:, c.index("u_v")] == 0.0) and np.all(rows[first:, c.index("holding_valve_open")] == 0.0)
    assert part_result(pipe.seq)["result"] == "nok"


def test_pressctl_run_with_the_cycle_scenario(tmp_path, capsys):
    out = tmp_path / "run.csv"
    assert main(["run", "--config", "config/press.yaml", "--backend", "inprocess", "--scenario", SCN,
                 "--clock", "fake", "--no-rt", "--out", str(out), "--json"]) == 0
    header = out.read_text().split("\n", 1)[0].split(",")
    assert {"force_n", "force_sel", "cycle_step"} <= set(header)
