"""The pure safety monitors, the latch and the fault table (incl. the refusal of 'hold' for feedback faults)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from presscontrol.config import load_press_config
from presscontrol.errors import ConfigError
from presscontrol.rt import loop as rtloop
from presscontrol.safety import faults as F
from presscontrol.safety.monitors import FaultLatch, FollowingError, Frozen, HighLimit, Window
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


def test_latch_resets_only_when_cause_gone():
    la = FaultLatch()
    la.latch(F.P1_TRANSDUCER | F.OVER_FORCE)
    la.latch(F.P1_TRANSDUCER)
    assert la.reset() == F.P1_TRANSDUCER
    la.latch(0)
    assert la.reset() == 0


def test_table_defaults_all_safe_and_hold():
    t = FaultTable(SafetyParams())
    assert t.hold_mask == 0 and t.reaction(F.FOLLOWING_ERROR) == F.SAFE
    t = FaultTable(dataclasses.replace(SafetyParams(), following_error_reaction="hold", over_force_reaction="hold"))
    assert t.hold_mask == F.FOLLOWING_ERROR | F.OVER_FORCE
    assert t.reaction(F.FOLLOWING_ERROR) == F.HOLD
    assert t.reaction(F.FOLLOWING_ERROR | F.P1_TRANSDUCER) == F.SAFE     # safe wins
    assert t.forcing(F.FOLLOWING_ERROR | F.P1_TRANSDUCER) == F.P1_TRANSDUCER


@pytest.mark.parametrize("key", ["p1_transducer_reaction", "x1_frozen_reaction", "feedback_lost_reaction",
                                 "measurement_invalid_reaction"])
def test_table_refuses_hold_for_feedback_faults(key):
    with pytest.raises(ConfigError) as ei:
        FaultTable(dataclasses.replace(SafetyParams(), **{key: "hold"}))
    assert "safety." + key in str(ei.value)


def test_config_refuses_hold_for_feedback_fault(tmp_path):
    data = yaml.safe_load((ROOT / "config" / "press.yaml").read_text())
    data["safety"]["p1_transducer_reaction"] = "hold"
    p = tmp_path / "press.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as ei:
        load_press_config(p)
    assert "safety.p1_transducer_reaction" in str(ei.value)
    data["safety"]["p1_transducer_reaction"] = "safe"
    data["safety"]["following_error_reaction"] = "hold"
    p.write_text(yaml.safe_dump(data))
    assert load_press_config(p).safety.following_error_reaction == "hold"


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


def test_the_nodes_transducer_emcy_names_the_transducer():
    # over CAN a broken wire's 0 mA reading is clamped to the frame's range (0 Pa: plausible); the I/O node's
    # EMCY (CiA 301 sensor class, + 2 for p1) is what says which transducer failed (HIL finding)
    from types import SimpleNamespace

    from presscontrol.config import load_press_config
    from presscontrol.io.base import Feedback, Health
    from presscontrol.safety.monitor import SafetyMonitor

    cfg = load_press_config(ROOT / "config" / "press.yaml")
    mon = SafetyMonitor(cfg.safety, cfg.press, cfg.sensors, columns=("x1d_m", "v1d_mps", "x2_est_mps", "e_m"))
    fb = Feedback()
    fb.x1_m, fb.p1_pa, fb.p2_pa, fb.fresh, fb.valid = 0.1, 0.0, 8e6, True, True
    health = Health()
    loop = SimpleNamespace(fb=fb, enabled=True, u_v=0.0, fault_bits=0, backend=SimpleNamespace(health=health),
                           pipeline=SimpleNamespace(values=[0.1, 0.0, 0.0, 0.0], hold=lambda: None))
    assert mon(loop) == 0
    health.emcy_code = float(0x7302)
    assert mon(loop) & F.P1_TRANSDUCER and not mon(loop) & F.P2_TRANSDUCER
    health.emcy_code = float(0x7303)
    assert mon(loop) & F.P2_TRANSDUCER
    health.emcy_code = float(0x8250)          # not a transducer code: the loop's DEVICE_FAULT covers it
    assert mon(loop) & (F.P1_TRANSDUCER | F.P2_TRANSDUCER | F.X1_TRANSDUCER) == 0
    health.emcy_code = 0.0                    # the node's "no error" EMCY: the cause is gone
    assert mon(loop) == 0
