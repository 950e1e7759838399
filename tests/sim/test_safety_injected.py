"""The safety monitors in the closed loop: RtLoop + InProcessIO + FakeClock, faults injected through the plant,
and the shipped scenarios with the shipped defaults (no false alarm)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.params import StepLoad
from presscontrol.rt.clock import FakeClock
from presscontrol.rt.loop import RtLoop, fault_names
from presscontrol.safety import faults as F
from presscontrol.safety.monitor import FunctionMonitor, safety_loop_kwargs
from presscontrol.safety.params import SafetyParams
from presscontrol.sim.inprocess import InProcessIO
from presscontrol.sim.plant import Plant

SCEN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
SHIPPED = ("paper-I", "paper-II", "mismatch-I", "mismatch-II", "hardware-I", "hardware-II", "workpiece")


class Harness:
    """Build the loop like ``pressctl run`` (safety monitor included); ``at(t, fn)`` calls fn(plant) once the
    closed-loop time passes t (from a monitor placed before the safety monitor)."""

    def __init__(self, name, duration_s=None, safety=None, loaded=None):
        self.loaded = loaded or load_scenario(SCEN / f"{name}.yaml")
        cfg = self.loaded.config
        if safety is not None:
            cfg = dataclasses.replace(cfg, safety=safety)
        self.cfg = cfg
        self.pipe = make_pipeline(cfg, None, self.loaded.scenario.trajectory)
        self.plant = Plant.from_scenario(self.loaded, dt_s=1e-3)
        self.io = InProcessIO(self.plant)
        self.io.open()
        self.events = []
        kw = safety_loop_kwargs(cfg, monitors=(FunctionMonitor("events", ("t_s",), self._events),))
        self.monitor = kw["monitors"][-1]
        self.duration = duration_s if duration_s is not None else self.loaded.scenario.duration_s
        self.loop = RtLoop(self.io, self.pipe, cfg.loop, clock=FakeClock(), auto_enable=True,
                           ring_capacity=int(self.duration * 1000) + 5000, **kw)

    def at(self, t_s, fn):
        self.events.append([t_s, fn])
        return self

    def _events(self, t_s) -> int:
        loop = self.loop  # the harness reads the loop's enable time (scaffolding, not a monitor under test)
        if loop.enable_cycle >= 0:
            t = t_s - loop.enable_t_s
            for ev in self.events:
                if ev[1] is not None and t >= ev[0]:
                    ev[1](self.plant)
                    ev[1] = None
        return 0

    def run(self):
        self.res = self.loop.run(duration_s=self.duration)
        self.rows = self.loop.ring.rows()
        return self.res

    def col(self, name):
        c = self.loop.columns
        return self.rows[:, c.index(name)]

    def t(self):
        return self.col("t_s") - self.res["enabled_at_s"]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_do_not_trip(name):
    h = Harness(name)
    res = h.run()
    assert res["enabled_at_s"] is not None
    assert res["fault_bits"] == 0, fault_names(res["fault_bits"])
    assert float(np.max(h.col("active_bits"))) == 0.0


def test_named_columns_and_names():
    h = Harness("paper-II", duration_s=0.1)
    h.run()
    for n in F.SAFETY_FAULT_NAMES.values():
        assert "fault_" + n.lower() in h.loop.columns
    assert fault_names(F.P1_TRANSDUCER | F.FOLLOWING_ERROR) == ["FOLLOWING_ERROR", "P1_TRANSDUCER"]


def test_p1_wire_break_latches_safe_and_drift_is_bounded():
    t_f = 2.0
    h = Harness("paper-I", duration_s=5.0).at(t_f, lambda p: p.inject_fault("p1_wire_break"))
    res = h.run()
    assert res["fault_bits"] & F.P1_TRANSDUCER, res["faults"]
    t = h.t()
    first = t[np.argmax(h.col("fault_p1_transducer") > 0)]
    delay = h.cfg.safety.transducer_delay_cycles
    assert first <= t_f + (delay + 1) * 1e-3
    after = t >= first
    assert np.all(h.col("u_v")[after] == 0.0)
    assert np.all(h.col("holding_valve_open")[after] == 0.0)
    x = h.col("x1_true_m")
    assert np.max(np.abs(x[after] - x[after][0])) < 1e-3   # valve null + holding valve closed: the ram stays


def test_x1_frozen_while_moving_detected():
    h = Harness("paper-I", duration_s=4.0).at(1.5, lambda p: p.inject_fault("x1_frozen"))
    res = h.run()
    assert res["fault_bits"] & F.X1_FROZEN, res["faults"]
    t = h.t()
    first = t[np.argmax(h.col("fault_x1_frozen") > 0)]
    assert 1.5 < first <= 1.5 + (h.cfg.safety.frozen_x1_cycles + 5) * 1e-3
    assert np.all(h.col("u_v")[t >= first] == 0.0)


def test_load_step_beyond_the_controller_trips_following_error():
    # a 20 kN step at 3 s pulling the ram down while it rises (paper-I's upstroke), with the valve command
    # limited to +-1.6 V (the scenario alone needs 1.52 V and is followed within 2 um): the controller saturates
    # and cannot follow (with the full +-10 V it can: the press has the force)
    loaded = load_scenario(SCEN / "paper-I.yaml")
    sc = dataclasses.replace(loaded.scenario, loads=tuple(loaded.scenario.loads) + (StepLoad(force_n=-2.0e4, on_s=3.0),))
    loaded = dataclasses.replace(loaded, scenario=sc)
    h = Harness("paper-I", duration_s=6.0, loaded=loaded)
    h.pipe.u_limit_v = 1.6
    res = h.run()
    assert res["fault_bits"] & F.FOLLOWING_ERROR, (res["faults"], float(np.max(np.abs(h.col("e_m")))))
    # no feedback fault caused it; once safe, the ram holds the undeclared 20 kN at rest in the judged zone, which
    # the force balance rightly calls implausible (PRESSURE_IMPLAUSIBLE may follow the trip)
    assert not (res["fault_bits"] & F.FEEDBACK_FAULTS & ~F.PRESSURE_IMPLAUSIBLE)
    t = h.t()
    first = t[np.argmax(h.col("fault_following_error") > 0)]
    assert 3.0 < first < 4.0
    assert np.all(h.col("u_v")[t >= first] == 0.0)
    # it was the first fault (the load then hangs on the closed rod side: P2_OVER_PRESSURE may follow)
    assert h.res["first_fault_t_s"] - h.res["enabled_at_s"] == pytest.approx(first, abs=1e-6)


def test_workpiece_over_force_with_a_lower_tonnage_limit():
    sp = dataclasses.replace(SafetyParams(), force_max_n=4.0e4)
    h = Harness("workpiece", safety=sp)
    res = h.run()
    assert res["fault_bits"] & F.OVER_FORCE, res["faults"]
    h.t()
    first = np.argmax(h.col("fault_over_force") > 0)
    f = 5.0265e-3 * h.col("p1_pa") - 3.0361e-3 * h.col("p2_pa")
    assert np.all(f[first - sp.force_delay_cycles + 1 : first + 1] > 4.0e4)   # the time filter: 20 cycles above
    assert np.all(h.col("u_v")[first:] == 0.0) and np.all(h.col("holding_valve_open")[first:] == 0.0)


def test_workpiece_over_pressure_with_a_lower_cap_limit():
    sp = dataclasses.replace(SafetyParams(), p1_max_pa=1.2e7)
    res = Harness("workpiece", safety=sp).run()
    assert res["fault_bits"] & F.P1_OVER_PRESSURE, res["faults"]


def test_hold_reaction_keeps_closed_loop_and_reset_after_cause_gone():
    sp = dataclasses.replace(SafetyParams(), force_max_n=4.0e4, over_force_reaction="controlled_stop")
    h = Harness("workpiece", safety=sp)
    res = h.run()
    assert res["fault_bits"] == F.OVER_FORCE, res["faults"]
    first = int(np.argmax(h.col("fault_over_force") > 0))
    # closed loop goes on (the holding valve stays open), the reference came to rest (pipeline.hold())
    assert np.all(h.col("holding_valve_open")[first:] == 1.0)
    assert np.all(h.col("enabled")[first:] == 1.0)
    assert h.col("hold")[-1] == 1.0
    assert abs(h.col("v1d_mps")[-1]) < 1e-9
