"""The identification stroke: recipe validation (errors name the key), the excitation and its position guard."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.config import load_press_config, load_scenario
from presscontrol.errors import ConfigError
from presscontrol.ident.stroke import (ChirpSegment, HoldSegment, IdentStroke, RampSegment, StepSegment,
                                       StrokeGenerator, load_stroke)

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "config" / "recipes" / "identify.yaml"


@pytest.fixture(scope="module")
def config():
    return load_press_config(ROOT / "config" / "press.yaml")


def test_shipped_recipe_loads_within_20_s(config):
    s = load_stroke(RECIPE, config)
    assert s.duration_s <= 20.0
    kinds = {type(x) for x in s.segments}
    assert {StepSegment, RampSegment, ChirpSegment, HoldSegment} <= kinds
    levels = [x.level_v for x in s.segments if isinstance(x, StepSegment)]
    assert min(levels) < 0.0 < max(levels)  # both directions


def test_config_check_accepts_recipe_and_scenario(capsys):
    assert main(["config", "check", str(RECIPE), str(ROOT / "config" / "scenarios" / "identify.yaml")]) == 0
    assert "identification stroke" in capsys.readouterr().out


def _write(tmp_path, text):
    p = tmp_path / "stroke.yaml"
    p.write_text(text)
    return p


def test_level_beyond_max_command_names_segment(tmp_path, config):
    p = _write(tmp_path, "identify:\n  max_command_v: 1.0\n  segments:\n    - {type: step, level_v: 1.5, duration_s: 0.2}\n")
    with pytest.raises(ConfigError) as ei:
        load_stroke(p, config)
    assert "identify.segments[0]" in str(ei.value) and "1.5" in str(ei.value)


def test_window_outside_soft_limits_names_window(tmp_path, config):
    p = _write(tmp_path, "identify:\n  centre_m: 0.19\n  window_m: 0.03\n  segments: [{type: hold}]\n")
    with pytest.raises(ConfigError) as ei:
        load_stroke(p, config)
    assert "identify.window_m" in str(ei.value) and "soft limits" in str(ei.value)


def test_too_fast_command_is_refused(tmp_path, config):
    p = _write(tmp_path, "identify:\n  max_command_v: 5.0\n  max_speed_mps: 0.05\n  segments: [{type: hold}]\n")
    with pytest.raises(ConfigError) as ei:
        load_stroke(p, config)
    assert "identify.max_command_v" in str(ei.value) and "mm/s per volt" in str(ei.value)


def test_unknown_key_and_bad_type(tmp_path, config):
    p = _write(tmp_path, "identify:\n  centre_mm: 0.1\n  segments:\n    - {type: wobble, duration_s: 1}\n")
    with pytest.raises(ConfigError) as ei:
        load_stroke(p, config)
    text = str(ei.value)
    assert "identify.centre_mm" in text and "identify.segments[0].type" in text and "wobble" in text


def test_cli_check_bad_recipe_exits_2(tmp_path, capsys):
    p = _write(tmp_path, "identify:\n  window_m: -1\n  segments: [{type: hold}]\n")
    assert main(["config", "check", str(p)]) == 2
    assert "identify.window_m" in capsys.readouterr().err


def test_scenario_naming_missing_recipe(tmp_path):
    scn = tmp_path / "s.yaml"
    scn.write_text(f"press_config: {ROOT / 'config' / 'press.yaml'}\nidentify: nothere.yaml\n"
                   "trajectory: {kind: hold, start_m: 0.1}\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(scn)
    assert "identify" in str(ei.value) and "nothere.yaml" in str(ei.value)


def _gen(**kw):
    segs = (StepSegment(0.5, 0.2), RampSegment(-0.2, 0.2, 0.4), ChirpSegment(0.3, 0.1, 1.0, 10.0, 0.5), HoldSegment(0.1))
    args = dict(centre_m=0.1, window_m=0.01, settle_s=0.1, guard_gain_v_per_m=0.0, max_command_v=1.0, segments=segs)
    args.update(kw)
    return StrokeGenerator(IdentStroke(**args))


def test_excitation_values():
    g = _gen()
    assert g.excitation(-0.05) == (0.0, -1)
    assert g.excitation(0.1) == (0.5, 0)
    u, i = g.excitation(0.2 + 0.2)
    assert i == 1 and u == pytest.approx(0.0, abs=1e-12)  # ramp midpoint
    u, i = g.excitation(0.6 + 1e-9)
    assert i == 2 and u == pytest.approx(0.1, abs=1e-6)  # the chirp starts at its offset (phase 0)
    assert g.excitation(1.2) == (0.0, 3)
    assert g.excitation(5.0) == (0.0, 4)


def test_guard_pauses_excitation_and_brings_ram_back():
    g = _gen(return_gain_v_per_m=50.0)
    dt = 1e-3
    t = 0.0
    for _ in range(150):  # settle 0.1 s, then into the step
        u = g.step(t, dt, 0.1, 0.0, 0.0)
        t += dt
    assert u == pytest.approx(0.5)
    # the ram leaves the window downwards: no excitation, the loop pulls it back up
    u = g.step(t, dt, 0.1 + 0.012, 0.0, 0.0)
    t += dt
    assert g.values[6] == 1.0 and g.values[1] == 0.0 and u == pytest.approx(-50.0 * 0.012)
    tau = g._tau
    for _ in range(100):
        g.step(t, dt, 0.1 + 0.007, 0.0, 0.0)  # still outside half the window: still guarding
        t += dt
    assert g._tau == tau
    u = g.step(t, dt, 0.1 + 0.004, 0.0, 0.0)  # inside half the window: resumes where it paused
    assert g.values[6] == 0.0 and g.values[1] == pytest.approx(0.5)


def test_command_limited_and_done():
    g = _gen(guard_gain_v_per_m=1e4, guard_limit_v=10.0)
    t, dt = 0.0, 1e-3
    peak = 0.0
    while not g.done and t < 5.0:
        u = g.step(t, dt, 0.095, 0.0, 0.0)  # 5 mm above the centre: the loop pushes down hard
        peak = max(peak, abs(u))
        t += dt
    assert g.done and peak <= 1.0 + 1e-12
    assert t == pytest.approx(g.stroke.duration_s, abs=2e-3)
    assert g.step(t, dt, math.nan, 0.0, 0.0) == 0.0


def test_sim_runs_the_stroke_inside_the_window(tmp_path, config):
    stroke = load_stroke(RECIPE, config)
    loaded = load_scenario(ROOT / "config" / "scenarios" / "identify.yaml")
    from presscontrol.sim import runner

    res = runner.simulate(loaded, StrokeGenerator(stroke), duration_s=6.0)
    x = res.column("x1_true_m")
    assert stroke.centre_m - stroke.window_m < x.min() and x.max() < stroke.centre_m + stroke.window_m
    assert abs(res.column("u_v")).max() <= stroke.max_command_v + 1e-12


def test_pressctl_sim_runs_the_stroke_of_the_scenario(tmp_path, capsys):
    scn = str(ROOT / "config" / "scenarios" / "identify.yaml")
    out = tmp_path / "stroke.csv"
    assert main(["sim", "--scenario", scn, "--duration", "1", "--out", str(out)]) == 0
    assert "controller identify" in capsys.readouterr().out
    header = out.read_text().splitlines()[0].split(",")
    assert {"x1_m", "x1_true_m", "u_v", "u_exc_v", "ident_active", "ident_guard"} <= set(header)
    assert main(["sim", "--scenario", scn, "--controller", "p", "--duration", "1", "--out", str(out)]) == 2
    assert "identification stroke" in capsys.readouterr().err
