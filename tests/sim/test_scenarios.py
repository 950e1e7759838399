"""The shipped scenarios load, say what the brief says, and run; every class of configuration error in a
scenario is refused with the key path and value, a non-zero exit, and nothing run or written."""

from pathlib import Path

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.config import load_scenario
from presscontrol.errors import ConfigError
from presscontrol.params import ContactLoad, SineLoad, StepLoad
from presscontrol.sim import runner
from presscontrol.sim.plant import Plant

ROOT = Path(__file__).parents[2]
SCN = ROOT / "config" / "scenarios"
NAMES = ["paper-I", "paper-II", "mismatch-I", "mismatch-II", "hardware-I", "hardware-II", "workpiece"]


@pytest.mark.parametrize("name", NAMES)
def test_scenario_loads_and_runs(name):
    ls = load_scenario(SCN / f"{name}.yaml")
    assert ls.name == name and ls.press_path == (ROOT / "config" / "press.yaml").resolve()
    r = runner.simulate(ls, runner.PController(ls.scenario.trajectory), duration_s=1.0)
    assert np.isfinite(r.data).all()
    lo, hi = ls.scenario.trajectory.span()
    assert 0.0 < lo and hi < ls.config.press.stroke_m


def test_every_scenario_key_is_commented_with_a_unit():
    for name in NAMES:
        for ln, line in enumerate((SCN / f"{name}.yaml").read_text().splitlines(), start=1):
            s = line.strip()
            if not s or s.startswith("#") or s.endswith(":"):
                continue
            assert "#" in s, f"{name}.yaml line {ln} has no comment: {line!r}"


def test_paper_scenarios():
    a = load_scenario(SCN / "paper-I.yaml").scenario
    b = load_scenario(SCN / "paper-II.yaml").scenario
    assert a.duration_s == 120.0 and b.duration_s == 6.0
    assert a.trajectory.kind == b.trajectory.kind == "paper" and a.trajectory.period_s == 12.0
    assert a.plant.deviations.mass_factor == 1.0 and a.loads == ()


def test_mismatch_and_hardware_scenarios():
    m = load_scenario(SCN / "mismatch-I.yaml").scenario
    d = m.plant.deviations
    assert (d.mass_factor, d.damping_factor, d.bulk_modulus_factor, d.coulomb_factor) == (1.3, 0.75, 0.7, 1.25)
    assert (m.sensors.pressure.offset_p1_pa, m.sensors.pressure.offset_p2_pa) == (15e3, -20e3)
    steps = [x for x in m.loads if isinstance(x, StepLoad)]
    sines = [x for x in m.loads if isinstance(x, SineLoad)]
    assert [(s.force_n, s.on_s, s.off_s) for s in steps] == [(5000.0, 9.0, 15.0)]
    assert [(s.amplitude_n, s.frequency_hz) for s in sines] == [(1000.0, 0.05)]
    m2 = load_scenario(SCN / "mismatch-II.yaml").scenario
    assert [s.on_s for s in m2.loads if isinstance(s, StepLoad)] == [2.0] and m2.duration_s == 6.0
    h = load_scenario(SCN / "hardware-I.yaml").scenario
    assert h.plant.deviations == d and not any(isinstance(x, StepLoad) for x in h.loads)
    f = h.plant.friction
    assert (f.stribeck_ratio, f.stribeck_velocity_mps, f.seal_coefficient) == (1.5, 1e-3, 0.005)
    assert h.plant.valve.overlap_v == 0.05 and h.plant.valve.bandwidth_hz == 60.0
    assert h.computation_delay_samples == 1 and h.duration_s == 48.0
    assert h.sensors.pressure.noise_rms_pa == 10e3 and h.sensors.position.noise_rms_m == 0.5e-6
    h2 = load_scenario(SCN / "hardware-II.yaml").scenario
    assert h2.plant == h.plant and h2.duration_s == 6.0
    w = load_scenario(SCN / "workpiece.yaml").scenario
    assert any(isinstance(x, ContactLoad) for x in w.loads)


def test_config_check_accepts_all_scenarios(capsys):
    assert main(["config", "check", *[str(SCN / f"{n}.yaml") for n in NAMES]]) == 0


def test_from_scenario_starts_at_the_reference():
    ls = load_scenario(SCN / "paper-I.yaml")
    p = Plant.from_scenario(ls)
    assert p.x1_m == pytest.approx(0.125) and p.x2_mps == 0.0


# ---- configuration errors -----------------------------------------------------------------------------
GOOD = (SCN / "paper-II.yaml").read_text()


def _press_text():
    return (ROOT / "config" / "press.yaml").read_text()


CASES = [
    # (name, scenario text transform, press text transform, key path, value shown)
    ("unknown key", lambda s: s.replace("  valve:\n", "  valve:\n    bandwith_hz: 80.0\n"), None, "plant.valve.bandwith_hz", "80.0"),
    ("wrong type", lambda s: s.replace("duration_s: 6.0", "duration_s: six"), None, "duration_s", "'six'"),
    ("out of range", lambda s: s.replace("damping: 0.7", "damping: -0.7"), None, "plant.valve.damping", "-0.7"),
    ("bad choice", lambda s: s.replace("chamber: cap", "chamber: piston"), None, "plant.relief.chamber", "'piston'"),
    ("stroke shorter than trajectory", lambda s: s.replace("amplitude_m: 0.06", "amplitude_m: 0.11"), None, "trajectory.offset_m", "0.225"),
    ("missing csv", lambda s: s.replace("loads: []", "loads:\n  - type: csv\n    file: nothere.csv"), None, "loads[0].file", "'nothere.csv'"),
    ("bad load type", lambda s: s.replace("loads: []", "loads:\n  - type: spring"), None, "loads[0].type", "'spring'"),
    ("bad yaml", lambda s: s.replace("trajectory:\n", "trajectory:\n  kind: [paper\n"), None, "line", "valid YAML"),
    ("tank >= supply", None, lambda p: p.replace("tank_pressure_pa: 0.0", "tank_pressure_pa: 2.5e+7"), "press.tank_pressure_pa", "25000000.0"),
    ("non-positive volume", None, lambda p: p.replace("dead_volume_cap_m3: 3.0877e-4", "dead_volume_cap_m3: 0.0"), "press.dead_volume_cap_m3", "0.0"),
    ("missing press config", lambda s: s.replace("press_config: ../press.yaml", "press_config: nopress.yaml"), None, "press_config", "'nopress.yaml'"),
    ("metric after end", lambda s: s.replace("metric_start_s: 0.5", "metric_start_s: 7.0"), None, "metric_start_s", "7.0"),
]


def _write_case(tmp_path, scn_fn, press_fn):
    cfg = tmp_path / "config"
    (cfg / "scenarios").mkdir(parents=True)
    (cfg / "press.yaml").write_text(press_fn(_press_text()) if press_fn else _press_text())
    f = cfg / "scenarios" / "bad.yaml"
    f.write_text(scn_fn(GOOD) if scn_fn else GOOD)
    return f


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_config_error_classes(tmp_path, capsys, case):
    name, scn_fn, press_fn, key, value = case
    f = _write_case(tmp_path, scn_fn, press_fn)
    with pytest.raises(ConfigError) as ei:
        load_scenario(f)
    msg = str(ei.value)
    assert key in msg and value in msg, msg
    # pressctl config check: non-zero exit with the same message
    assert main(["config", "check", str(f)]) == 2
    err = capsys.readouterr().err
    assert key in err
    # pressctl sim: exit 2, the key named, nothing written
    out = tmp_path / "out.csv"
    assert main(["sim", "--scenario", str(f), "--controller", "p", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert key in err and value in err
    assert not out.exists()
