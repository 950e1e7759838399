"""Loading press configurations and scenarios: every problem named by file, key path and value."""

from pathlib import Path

import pytest

from presscontrol.config import load_any, load_press_config, load_scenario, read_yaml
from presscontrol.errors import ConfigError

ROOT = Path(__file__).parents[2]
PRESS = ROOT / "config" / "press.yaml"


def _scn(tmp_path, text, press=None):
    (tmp_path / "press.yaml").write_text(press if press is not None else PRESS.read_text())
    f = tmp_path / "s.yaml"
    f.write_text("press_config: press.yaml\n" + text)
    return f


def test_press_yaml_loads():
    cfg = load_press_config(PRESS)
    assert cfg.press.area_cap_m2 == 5.0265e-3 and cfg.press.supply_pressure_pa == 2e7


def test_missing_file_and_not_a_mapping(tmp_path):
    with pytest.raises(ConfigError, match="an existing file"):
        read_yaml(tmp_path / "nope.yaml")
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping at the top level"):
        read_yaml(f)


def test_bad_yaml_names_line(tmp_path):
    f = tmp_path / "b.yaml"
    f.write_text("a: 1\nb: [2\n")
    with pytest.raises(ConfigError) as ei:
        read_yaml(f)
    assert "line" in str(ei.value) and "b.yaml" in str(ei.value)


def test_all_problems_at_once_with_paths(tmp_path):
    f = _scn(tmp_path, "duration_s: -1\nseed: 1.5\nplant:\n  valve:\n    bandwidth_hz: 0\n  frobnicate: 1\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(f)
    msg = str(ei.value)
    for key in ("duration_s", "seed", "plant.valve.bandwidth_hz", "plant.frobnicate"):
        assert key in msg
    assert str(f) in msg


def test_nested_load_errors(tmp_path):
    f = _scn(tmp_path, "loads:\n  - type: step\n    force_n: 1000\n    on_s: 5\n    off_s: 2\n  - type: sine\n    amplitude_n: -3\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(f)
    msg = str(ei.value)
    assert "loads[0].off_s" in msg and "loads[1].amplitude_n" in msg and "-3" in msg


def test_initial_position_beyond_stroke(tmp_path):
    f = _scn(tmp_path, "plant:\n  initial_position_m: 0.5\n")
    with pytest.raises(ConfigError, match=r"plant.initial_position_m: got 0.5"):
        load_scenario(f)


def test_moves_beyond_stroke(tmp_path):
    f = _scn(tmp_path, "trajectory:\n  kind: moves\n  start_m: 0.05\n  moves:\n    - to_m: 0.3\n")
    with pytest.raises(ConfigError, match="trajectory.moves"):
        load_scenario(f)


def test_sensor_range_inconsistent(tmp_path):
    f = _scn(tmp_path, "sensors:\n  position:\n    range_min_m: 0.2\n    range_max_m: 0.1\n")
    with pytest.raises(ConfigError, match="sensors.position.range_max_m"):
        load_scenario(f)


def test_rod_area_not_below_cap_area(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text(PRESS.read_text().replace("area_rod_m2: 3.0361e-3", "area_rod_m2: 6.0e-3"))
    with pytest.raises(ConfigError, match="press.area_rod_m2"):
        load_press_config(f)


def test_load_any_kinds(tmp_path):
    assert load_any(PRESS)[0] == "press configuration"
    assert load_any(ROOT / "config" / "scenarios" / "paper-I.yaml")[0] == "scenario"


def test_resolve_relative_to_scenario():
    ls = load_scenario(ROOT / "config" / "scenarios" / "workpiece.yaml")
    assert ls.resolve("x.csv") == (ROOT / "config" / "scenarios" / "x.csv").resolve()
    assert ls.name == "workpiece"
