"""The pure safety monitors, the latch and the fault table (incl. the refusal of 'hold' for feedback faults)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from presscontrol.config import load_press_config
from presscontrol.errors import ConfigError
from presscontrol.rt import loop as rtloop
from presscontrol.safety import faults as F
from presscontrol.safety.monitors import FollowingError, Frozen, HighLimit, Window
from presscontrol.safety.params import SafetyParams
from presscontrol.safety.table import FaultTable

ROOT = Path(__file__).resolve().parents[2]


def test_high_limit_delay_and_clear():
    m = HighLimit(10.0, delay=3)
    assert [m.update(v) for v in (11, 11, 11, 11, 9, 11)] == [False, False, True, True, False, False]
    assert not m.update(math.nan)


def test_window_plausibility_and_nan():
    w = Window(-0.5e6, 25.5e6, delay=2, nan_is_out=True)
    assert not w.update(-6.25e6) and w.update(-6.25e6)        # broken wire: -6.25 MPa
    assert not w.update(10e6)
    assert not w.update(math.nan) and w.update(math.nan)
    f = Window(-7e4, 1.05e5, delay=1)
    assert not f.update(math.nan) and f.update(1.1e5) and f.update(-8e4) and not f.update(0.0)


def test_following_error_speed_dependent_and_only_enabled():
    m = FollowingError(2e-3, 0.05, delay=2)
    assert not m.update(3e-3, 0.031, True) and not m.update(3e-3, 0.031, True)   # limit 3.55 mm at 31 mm/s
    assert not m.update(3e-3, 0.0, True) and m.update(-3e-3, 0.0, True)          # 2 mm at rest
    assert not m.update(1.0, 0.0, False) and not m.update(1.0, 0.0, False)        # disabled: never


def test_frozen_rule():
    m = Frozen(1e-6, cycles=5)
    assert not any(m.update(0.1, moving=False) for _ in range(50))     # standstill: a constant reading is fine
    assert not any(m.update(0.1, moving=True) for _ in range(4))
    assert not m.update(0.1, moving=True, fresh=False)                  # stale samples do not count
    assert m.update(0.1, moving=True)
    assert not m.update(0.1 + 1e-6, moving=True)                        # one LSB of change resets
    assert not any(m.update(0.1 + k * 2e-6, moving=True) for k in range(1, 50))   # moving reading
    assert not Frozen(1e-6, 0).update(0.1, True)                        # 0 = off


def test_table_defaults_all_safe_and_hold():
    t = FaultTable(SafetyParams())
    assert t.hold_mask == 0 and t.reaction(F.FOLLOWING_ERROR) == F.SAFE
    t = FaultTable(dataclasses.replace(SafetyParams(), following_error_reaction="controlled_stop", over_force_reaction="controlled_stop"))
    assert t.hold_mask == F.FOLLOWING_ERROR | F.OVER_FORCE
    assert t.reaction(F.FOLLOWING_ERROR) == F.CONTROLLED_STOP
    assert t.reaction(F.FOLLOWING_ERROR | F.P1_TRANSDUCER) == F.SAFE     # safe wins
    assert t.forcing(F.FOLLOWING_ERROR | F.P1_TRANSDUCER) == F.P1_TRANSDUCER


@pytest.mark.parametrize("key", ["p1_transducer_reaction", "x1_frozen_reaction", "feedback_lost_reaction",
                                 "measurement_invalid_reaction"])
def test_table_refuses_hold_for_feedback_faults(key):
    with pytest.raises(ConfigError) as ei:
        FaultTable(dataclasses.replace(SafetyParams(), **{key: "controlled_stop"}))
    assert "safety." + key in str(ei.value)


def test_config_refuses_hold_for_feedback_fault(tmp_path):
    data = yaml.safe_load((ROOT / "config" / "press.yaml").read_text())
    data["safety"]["p1_transducer_reaction"] = "controlled_stop"
    p = tmp_path / "press.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as ei:
        load_press_config(p)
    assert "safety.p1_transducer_reaction" in str(ei.value)
    data["safety"]["p1_transducer_reaction"] = "safe"
    data["safety"]["following_error_reaction"] = "controlled_stop"
    p.write_text(yaml.safe_dump(data))
    assert load_press_config(p).safety.following_error_reaction == "controlled_stop"


def test_shipped_config_has_the_declared_defaults():
    assert load_press_config(ROOT / "config" / "press.yaml").safety == SafetyParams()


def test_bits_agree_with_the_loop():
    assert F.LOOP_FEEDBACK_LOST == rtloop.FEEDBACK_LOST
    assert F.LOOP_MEASUREMENT_INVALID == rtloop.MEASUREMENT_INVALID
    assert min(F.SAFETY_FAULT_NAMES) > rtloop.MONITOR_BASE     # bit 16 is pressd's SUPERVISOR_LOST
    assert max(rtloop.FAULT_NAMES) < (F.LOOP_BITS + 1)
    assert rtloop.fault_names(F.OVER_SPEED) == ["OVER_SPEED"]
    with pytest.raises(ValueError):
        rtloop.register_fault_names({rtloop.BUS_OFF: "X"})


def test_safety_package_is_pure():
    import ast

    for f in (ROOT / "presscontrol" / "safety").glob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                mods = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for m in mods:
                    assert m.split(".")[0] in ("presscontrol", "__future__", "math", "dataclasses"), (f.name, m)
                    assert not m.startswith(("presscontrol.io", "presscontrol.rt", "presscontrol.sim", "presscontrol.service")), (f.name, m)


class _Signals:
    """A stand-in for the loop's signal vector with a fixed sample: ``mon(loop)`` -> ``mon.check(vector)``,
    the health fields copied in each call as the loop copies them."""

    NAMES = ("x1_m", "p1_pa", "p2_pa", "fresh", "enabled", "u_v", "e_m", "v1d_mps", "x2_est_mps",
             "io_emcy_code", "io_heartbeat_lost", "io_status_lost")

    def __init__(self, mon, x1, enabled, health):
        self.mon, self.health = mon, health
        self.sig = [x1, 0.0, 8e6, 1.0, 1.0 if enabled else 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    def check(self):
        h = self.health
        self.sig[9:12] = [h.emcy_code, h.heartbeat_lost, h.status_lost]
        return self.mon.check(self.sig)


def _monitor_on(x1, enabled):
    """A SafetyMonitor on the shipped config bound to a stand-in signal vector with a fixed sample:
    (monitor, signals, health); ``mon(signals)`` is one cycle's check."""
    from presscontrol.io.base import Health
    from presscontrol.safety.monitor import SafetyMonitor

    cfg = load_press_config(ROOT / "config" / "press.yaml")
    mon = SafetyMonitor(cfg.safety, cfg.press, cfg.sensors, columns=_Signals.NAMES)
    health = Health()
    sigs = _Signals(mon, x1, enabled, health)
    return (lambda s: s.check()), sigs, health


def test_a_misspelt_monitor_input_fails_at_load_naming_it():
    # a renamed pipeline column used to turn the following-error, over-speed and frozen checks off silently
    # (a -1 fallback); now the loop binds every declared input when it is built and names what is missing
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.params import TrajectoryParams
    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.loop import RtLoop
    from presscontrol.safety.monitor import FunctionMonitor, SafetyMonitor

    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rt_doubles import ScriptedIO

    cfg = load_press_config(ROOT / "config" / "press.yaml")
    pipe = make_pipeline(cfg, None, TrajectoryParams(kind="hold"))
    ok = RtLoop(ScriptedIO(), pipe, cfg.loop, clock=FakeClock(), ring_capacity=10,
                monitors=(SafetyMonitor(cfg.safety, cfg.press, cfg.sensors),))
    assert "e_m" in ok.signal_names and "io_emcy_code" in ok.signal_names
    # the pipeline's column renamed: the safety monitor's input is gone
    pipe.columns = tuple("err_m" if c == "e_m" else c for c in pipe.columns)
    with pytest.raises(ConfigError) as ei:
        RtLoop(ScriptedIO(), pipe, cfg.loop, clock=FakeClock(), ring_capacity=10,
               monitors=(SafetyMonitor(cfg.safety, cfg.press, cfg.sensors),))
    assert ei.value.problems[0][:2] == ("monitor safety input", "e_m"), ei.value.problems
    assert "monitor safety input" in str(ei.value) and "'e_m'" in str(ei.value)
    # a misspelt input of any monitor, and a stand-alone binding, fail the same way
    with pytest.raises(ConfigError, match="x1_mm"):
        RtLoop(ScriptedIO(), make_pipeline(cfg, None, TrajectoryParams(kind="hold")), cfg.loop, clock=FakeClock(),
               ring_capacity=10, monitors=(FunctionMonitor("mine", ("x1_mm",), lambda x: 0, bits=1 << 31),))
    with pytest.raises(ConfigError, match="v1d_mps"):
        SafetyMonitor(cfg.safety, cfg.press, cfg.sensors, columns=("x1_m", "p1_pa", "p2_pa"))
    # a monitor may set only the bits it declares, monitor bits only, none another monitor claims
    with pytest.raises(ValueError, match="loop bits"):
        RtLoop(ScriptedIO(), make_pipeline(cfg, None, TrajectoryParams(kind="hold")), cfg.loop, clock=FakeClock(),
               ring_capacity=10, monitors=(FunctionMonitor("mine", ("x1_m",), lambda x: 0, bits=1),))
    with pytest.raises(ValueError, match="FOLLOWING_ERROR"):
        RtLoop(ScriptedIO(), make_pipeline(cfg, None, TrajectoryParams(kind="hold")), cfg.loop, clock=FakeClock(),
               ring_capacity=10, monitors=(SafetyMonitor(cfg.safety, cfg.press, cfg.sensors),
                                           FunctionMonitor("mine", ("x1_m",), lambda x: 0, bits=F.FOLLOWING_ERROR)))


def test_a_monitors_undeclared_bits_are_dropped():
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rt_doubles import RecordingPipeline, ScriptedIO

    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.loop import RtLoop
    from presscontrol.rt.params import LoopParams
    from presscontrol.safety.monitor import FunctionMonitor

    mine = 1 << 31
    loop = RtLoop(ScriptedIO(), RecordingPipeline(), LoopParams(settle_cycles=0), clock=FakeClock(), auto_enable=True,
                  monitors=(FunctionMonitor("mine", ("cycle",), lambda c: (F.OVER_FORCE | 1) if c >= 5 else 0, bits=mine),))
    loop.run(max_cycles=10)
    assert loop.fault_bits == 0 and loop.enabled
    loop.monitors = (FunctionMonitor("mine", ("cycle",), lambda c: mine | F.OVER_FORCE, bits=mine),)
    loop.step_cycle(0.02, 0.02, 1e-3, 0.0)
    assert loop.fault_bits == mine and not loop.enabled


def test_the_nodes_transducer_emcy_names_the_transducer():
    # over CAN a broken wire's 0 mA reading is clamped to the frame's range (0 Pa: plausible); the I/O node's
    # EMCY (CiA 301 sensor class, + 2 for p1) is what says which transducer failed (HIL finding)
    mon, loop, health = _monitor_on(0.1, enabled=True)
    assert mon(loop) == 0
    health.emcy_code = float(0x7302)
    assert mon(loop) & F.P1_TRANSDUCER and not mon(loop) & F.P2_TRANSDUCER
    health.emcy_code = float(0x7303)
    assert mon(loop) & F.P2_TRANSDUCER
    health.emcy_code = float(0x8250)          # not a transducer code: the loop's DEVICE_FAULT covers it
    assert mon(loop) & (F.P1_TRANSDUCER | F.P2_TRANSDUCER | F.X1_TRANSDUCER) == 0
    health.emcy_code = 0.0                    # the node's "no error" EMCY: the cause is gone
    assert mon(loop) == 0


# ------------------------------------------------------------------ a broken controller in the real pipeline
def _real_loop(x1=0.1):
    """The RT loop with the shipped configuration's real pipeline (EDO) against a fixed sample."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rt_doubles import ScriptedIO

    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.params import TrajectoryParams
    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.loop import RtLoop
    from presscontrol.safety.monitor import safety_loop_kwargs

    cfg = load_press_config(ROOT / "config" / "press.yaml")
    pipe = make_pipeline(cfg, None, TrajectoryParams(kind="hold"))
    io = ScriptedIO(x1=x1, p1=1.0e6, p2=1.0e6 * cfg.press.area_cap_m2 / cfg.press.area_rod_m2
                    + cfg.press.mass_kg * cfg.press.gravity_mps2 / cfg.press.area_rod_m2)
    loop = RtLoop(io, pipe, dataclasses.replace(cfg.loop, settle_cycles=0), clock=FakeClock(), auto_enable=True,
                  ring_capacity=2000, **safety_loop_kwargs(cfg))
    return loop, io, pipe


@pytest.mark.parametrize("how", ["nan_law", "nan_reference", "inf_estimate"])
def test_a_broken_controller_latches_control_invalid_and_outputs_are_safe_in_that_cycle(how, monkeypatch):
    # the controller and the limit stage both turn NaN into 0 V: without reading the controller's input_fault
    # the loop stayed closed with the holding valve open (issue 9)
    loop, io, pipe = _real_loop()
    ctrl = pipe.controller
    n_ok = 20
    state = {"k": 0}
    if how == "nan_law":
        law = type(ctrl)._law

        def bad_law(self, *a):
            state["k"] += 1
            return math.nan if state["k"] > n_ok else law(self, *a)

        monkeypatch.setattr(type(ctrl), "_law", bad_law)
    elif how == "nan_reference":
        ev = type(pipe.trajectory).eval

        def bad_eval(self, t):
            state["k"] += 1
            x = ev(self, t)
            return (math.nan,) + tuple(x[1:]) if state["k"] > n_ok + 1 else x   # reset() evaluates it once

        monkeypatch.setattr(type(pipe.trajectory), "eval", bad_eval)
    else:
        est = type(pipe.estimator).update

        def bad_est(self, x, dt):
            state["k"] += 1
            return math.inf if state["k"] > n_ok else est(self, x, dt)

        monkeypatch.setattr(type(pipe.estimator), "update", bad_est)
    loop.run(max_cycles=200)
    assert loop.fault_bits & rtloop.CONTROL_INVALID, rtloop.fault_names(loop.fault_bits)
    enabled = loop.ring.column("enabled")
    hold = loop.ring.column("holding_valve_open")
    fault = loop.ring.column("fault_control_invalid")
    i = int(np.argmax(fault > 0))
    assert fault[i] > 0 and enabled[i - 1] > 0 and hold[i - 1] > 0, "the loop was not closed before the fault"
    # the cycle in which it latched already wrote valve null + holding valve closed, and every one after it
    assert io.writes[i] == (0.0, False)
    assert all(w == (0.0, False) for w in io.writes[i:])
    assert not loop.enabled


def test_an_exception_in_the_controller_latches_and_the_outputs_are_safe_in_that_cycle(monkeypatch):
    loop, io, pipe = _real_loop()
    ctrl = pipe.controller
    law = type(ctrl)._law
    state = {"k": 0}

    def raising(self, *a):
        state["k"] += 1
        if state["k"] > 20:
            raise ZeroDivisionError("controller blew up")
        return law(self, *a)

    monkeypatch.setattr(type(ctrl), "_law", raising)
    res = loop.run(max_cycles=200)
    assert loop.fault_bits & rtloop.EXCEPTION and "ZeroDivisionError" in res["error"]
    assert io.writes[-1] == (0.0, False) and io.safe_calls >= 1
    assert any(h for _, h in io.writes), "the loop never closed before the fault"


# ------------------------------------------------------------------ the force-balance plausibility (pure)
def _fb_monitor(**kw):
    from presscontrol.safety.monitors import ForceBalance

    sp = dataclasses.replace(SafetyParams(), **kw)
    return ForceBalance(5.0265e-3, 3.0361e-3, 175.0 * 9.81, sp), sp


def test_force_balance_is_judged_only_at_rest_in_the_zone_and_catches_an_offset():
    fbm, sp = _fb_monitor()
    p2 = 175.0 * 9.81 / 3.0361e-3            # the rod side carries the weight, cap side at tank
    n = sp.plausibility_rest_cycles
    for _ in range(n + 10):                  # healthy at rest: judged, within tolerance
        assert not fbm.update(0.05, 0.0, p2, 0.0, True, False)
    assert abs(fbm.residual) < 1.0
    k = 0
    while not fbm.update(0.05, 1e6, p2, 0.0, True, False):   # p1 reads 1 MPa high: 5 kN
        k += 1
        assert k < 100
    assert k + 1 == sp.plausibility_delay_cycles and fbm.residual == pytest.approx(5026.5, rel=1e-3)
    # moving: not judged (the condition is gone, a reset would be accepted, and the window restarts)
    x = 0.05
    for _i in range(50):
        x += 1e-4                            # 0.1 m/s
        assert not fbm.update(x, 1e6, p2, 0.0, True, False)
    assert math.isnan(fbm.residual)
    # at rest outside the zone (on a part / at the end stop): never judged
    for x in (0.001, 0.15):
        fbm.reset()
        for _ in range(n + 50):
            assert not fbm.update(x, 1e6, p2, 0.0, True, False)
    # enabled with a moving reference: not at rest even if the ram stands (a jam is FOLLOWING_ERROR's case)
    fbm.reset()
    for _ in range(n + 50):
        assert not fbm.update(0.05, 1e6, p2, 0.01, True, True)
    # stale/implausible readings are not judged; tolerance 0 switches it off
    fbm.reset()
    for _ in range(n + 50):
        assert not fbm.update(0.05, 1e6, p2, 0.0, False, False)
    off, _ = _fb_monitor(plausibility_force_tol_n=0.0)
    assert not any(off.update(0.05, 1e7, p2, 0.0, True, False) for _ in range(n + 50))


def test_the_monitor_names_heartbeat_and_status_pdo_lost_from_the_backend_health():
    mon, loop, health = _monitor_on(0.15, enabled=False)
    assert mon(loop) == 0
    health.heartbeat_lost = 16.0
    assert mon(loop) == F.HEARTBEAT_LOST
    health.heartbeat_lost, health.status_lost = 0.0, 16.0
    assert mon(loop) == F.STATUS_PDO_LOST
    health.status_lost = 0.0
    assert mon(loop) == 0
    assert rtloop.fault_names(F.HEARTBEAT_LOST | F.PRESSURE_IMPLAUSIBLE) == ["HEARTBEAT_LOST", "PRESSURE_IMPLAUSIBLE"]
    for key in ("heartbeat_lost_reaction", "status_pdo_lost_reaction", "pressure_implausible_reaction"):
        with pytest.raises(ConfigError):
            FaultTable(dataclasses.replace(SafetyParams(), **{key: "hold"}))


def _reference_check(self, sig):
    """SafetyMonitor.check as it was before its range checks got fast paths: every monitor's update()
    called every cycle. The model the fast paths must match exactly (bits and every monitor's state)."""
    x1, p1, p2, fresh, enabled, u, e, v1d, x2, _code, _hb, _st = sig
    fresh = fresh != 0.0
    enabled = enabled != 0.0
    bits = 0
    if self.tp1.update(p1):
        bits |= F.P1_TRANSDUCER
    if self.tp2.update(p2):
        bits |= F.P2_TRANSDUCER
    if self.tx1.update(x1):
        bits |= F.X1_TRANSDUCER
    ok1, ok2, okx = self.tp1.count == 0, self.tp2.count == 0, self.tx1.count == 0
    v1d = v1d if enabled else 0.0
    if v1d - v1d != 0.0:
        v1d = 0.0
    if self.plaus.update(x1, p1, p2, v1d, fresh and ok1 and ok2 and okx, enabled):
        bits |= F.PRESSURE_IMPLAUSIBLE
    moving = enabled and (v1d >= self.v_min or -v1d >= self.v_min or u >= self.u_min or -u >= self.u_min)
    if self.fz1.update(p1, moving and ok1, fresh):
        bits |= F.P1_FROZEN
    if self.fz2.update(p2, moving and ok2, fresh):
        bits |= F.P2_FROZEN
    if self.fzx.update(x1, moving and okx, fresh):
        bits |= F.X1_FROZEN
    if self.op1.update(p1 if ok1 else 0.0):
        bits |= F.P1_OVER_PRESSURE
    if self.op2.update(p2 if ok2 else 0.0):
        bits |= F.P2_OVER_PRESSURE
    if self.force.update(self.a1 * p1 - self.a2 * p2 if (ok1 and ok2) else 0.0):
        bits |= F.OVER_FORCE
    if self.fe.update(e, v1d, enabled and okx):
        bits |= F.FOLLOWING_ERROR
    x2 = x2 if enabled else 0.0
    if self.speed.update(x2 if x2 >= 0.0 else -x2):
        bits |= F.OVER_SPEED
    return bits


def test_the_range_checks_fast_paths_leave_every_monitor_as_calling_update_would():
    from presscontrol.safety.monitor import SafetyMonitor

    cfg = load_press_config(ROOT / "config" / "press.yaml")
    fast = SafetyMonitor(cfg.safety, cfg.press, cfg.sensors, columns=_Signals.NAMES)
    ref = SafetyMonitor(cfg.safety, cfg.press, cfg.sensors, columns=_Signals.NAMES)
    rng = np.random.default_rng(8)
    names = ("tp1", "tp2", "tx1", "op1", "op2", "force", "speed", "fe", "fz1", "fz2", "fzx", "plaus")
    seen = 0
    for k in range(6000):
        # mostly in range, with spikes and episodes (30 cycles in every 300) past every limit, NaNs, and the
        # enable toggling
        ep = (k // 300) % 8 if k % 300 < 30 else -1
        x1 = 0.1 + 0.02 * math.sin(k / 300.0) + (rng.choice([0.0, 0.5, -0.05]) if rng.random() < 0.02 else 0.0)
        x1 += 0.5 if ep == 0 else 0.0
        p1 = 5e6 + 2e6 * math.sin(k / 50.0) + (rng.choice([3e7, -2e6, 2e7]) if rng.random() < 0.02 else 0.0)
        p1 = {1: 4e7, 2: 2.45e7, 3: math.nan}.get(ep, p1)
        p2 = 8e6 + (rng.choice([3e7, math.nan, 2.6e7]) if rng.random() < 0.02 else 0.0)
        p2 = {2: 0.0, 4: -3e6, 5: 2.45e7}.get(ep, p2)
        v1d = 0.05 * math.sin(k / 100.0) * (3.0 if rng.random() < 0.05 else 1.0)
        x2 = 0.2 * math.cos(k / 100.0) * (10.0 if rng.random() < 0.02 else 1.0) * (20.0 if ep == 6 else 1.0)
        e = rng.normal(0.0, 2e-3) * (1e3 if ep == 7 else 1.0)
        enabled = 1.0 if (k // 700) % 3 != 2 else 0.0
        fresh = 1.0 if rng.random() > 0.01 else 0.0
        u = 0.3 * math.sin(k / 70.0)
        sig = [x1, p1, p2, fresh, enabled, u, e, v1d, x2, 0.0, 0.0, 0.0]
        b_f = fast.check(list(sig))
        b_r = _reference_check(ref, sig)
        assert b_f == b_r, k
        seen |= b_f
        for n in names:
            a, b = getattr(fast, n), getattr(ref, n)
            for slot in type(a).__slots__:
                va, vb = getattr(a, slot), getattr(b, slot)
                assert va == vb or (va != va and vb != vb), (k, n, slot)
    # the sequence did exercise the range checks (not only the fast paths)
    missing = [n for b, n in F.SAFETY_FAULT_NAMES.items() if not seen & b]
    for bit in (F.P1_TRANSDUCER, F.P2_TRANSDUCER, F.X1_TRANSDUCER, F.P1_OVER_PRESSURE, F.OVER_FORCE, F.OVER_SPEED):
        assert seen & bit, (F.SAFETY_FAULT_NAMES[bit], missing)
