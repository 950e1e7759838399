"""Recipes: validation naming the key path, refusal of what the press cannot do, the evaluation windows and
envelope, the force ramp."""

import math

import pytest
import yaml

from presscontrol.cli import main
from presscontrol.config import load_press_config
from presscontrol.cycle.evaluate import check_envelope, check_window, evaluate
from presscontrol.cycle.recipe import Envelope, Evaluation, ValueLimit, Window, force_capacity_n, load_recipe
from presscontrol.cycle.sequencer import ForceRamp
from presscontrol.errors import ConfigError

CFG = load_press_config("config/press.yaml")
GOOD = yaml.safe_load(open("config/recipes/press-50kN.yaml"))


def _write(tmp_path, data):
    p = tmp_path / "r.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _problems(tmp_path, data, relief=None):
    with pytest.raises(ConfigError) as e:
        load_recipe(_write(tmp_path, data), CFG, relief)
    return e.value.problems


def test_the_shipped_recipe_loads():
    r = load_recipe("config/recipes/press-50kN.yaml", CFG)
    assert [s.TYPE for s in r.steps] == ["approach", "press", "hold", "decompress", "return"]
    assert r.steps[1].force_n == 5e4 and r.evaluation.hold_tolerance_n == 500.0
    from presscontrol.config import load_recipe as load_with_press

    assert load_with_press("config/recipes/press-50kN.yaml").name == "press-50kN"  # with its own press_config


def test_capacity_is_area_times_the_lower_of_supply_and_relief():
    assert force_capacity_n(CFG.press, None) == pytest.approx(5.0265e-3 * 1.4e7)  # press.relief_pressure_pa
    assert force_capacity_n(CFG.press, 1.0e7) == pytest.approx(5.0265e-3 * 1.0e7)


def test_a_force_above_what_the_press_can_make_is_refused_naming_the_key(tmp_path):
    d = yaml.safe_load(yaml.safe_dump(GOOD))
    d["steps"][1]["force_n"] = 80000.0
    (key, value, expected), = _problems(tmp_path, d)
    assert key == "steps[1].force_n" and value == 80000.0 and "70" in expected
    d["steps"][1]["force_n"] = 45000.0
    (key, value, expected), = _problems(tmp_path, d, relief=8e6)  # a lower simulated relief
    assert key == "steps[1].force_n" and "40212" in expected


def test_positions_outside_the_soft_limits_are_refused(tmp_path):
    d = yaml.safe_load(yaml.safe_dump(GOOD))
    d["steps"][0]["to_m"] = 0.208
    d["steps"][4]["to_m"] = 0.001
    keys = [p[0] for p in _problems(tmp_path, d)]
    assert keys == ["steps[0].to_m", "steps[4].to_m"]


def test_a_return_right_after_pressing_is_refused(tmp_path):
    d = yaml.safe_load(yaml.safe_dump(GOOD))
    del d["steps"][3]
    (key, value, expected), = _problems(tmp_path, d)
    assert key == "steps[3]" and "decompress" in expected


@pytest.mark.parametrize("edit,key", [
    (lambda d: d["steps"][1].update(forse_n=1.0), "steps[1].forse_n"),
    (lambda d: d["steps"][1].update(mode="torque"), "steps[1].mode"),
    (lambda d: d["steps"][2].update(type="dwell"), "steps[2].type"),
    (lambda d: d["steps"][3].update(rate_nps=-5.0), "steps[3].rate_nps"),
    (lambda d: d["evaluation"]["windows"][1].update(x_max_m=0.1), "evaluation.windows[1].x_max_m"),
    (lambda d: d["steps"][4].update(name="press"), "steps[4].name"),
    (lambda d: d.update(steps=[]), "steps"),
])
def test_bad_keys_are_named(tmp_path, edit, key):
    d = yaml.safe_load(yaml.safe_dump(GOOD))
    edit(d)
    assert key in [p[0] for p in _problems(tmp_path, d)]


def test_pressctl_config_check_names_the_key_and_exits_2(tmp_path, capsys):
    d = yaml.safe_load(yaml.safe_dump(GOOD))
    d["steps"][1]["force_n"] = 90000.0
    d["press_config"] = str((__import__("pathlib").Path("config/press.yaml")).resolve())
    assert main(["config", "check", str(_write(tmp_path, d))]) == 2
    assert "steps[1].force_n: got 90000.0" in capsys.readouterr().err


def test_sim_refuses_a_scenario_whose_recipe_is_missing(tmp_path, capsys):
    s = yaml.safe_load(open("config/scenarios/press-cycle.yaml"))
    s["press_config"] = str(__import__("pathlib").Path("config/press.yaml").resolve())
    s["recipe"] = "nope.yaml"
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(s))
    assert main(["sim", "--scenario", str(p), "--out", str(tmp_path / "o.csv")]) == 2
    assert "recipe: got 'nope.yaml'" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


# ---- evaluation
X = [0.110 + 1e-4 * i for i in range(200)]            # 110 .. 129.9 mm


def _curve():
    """Free travel to 120 mm, then a 2e7 N/m part up to 50 kN at 122.5 mm, then unloading back along it."""
    xs, fs = [], []
    for x in X:
        if x > 0.1225:
            break
        xs.append(x)
        fs.append(max(0.0, 2e7 * (x - 0.12)))
    back = list(reversed(xs))
    return xs + back, fs + [max(0.0, 2e7 * (x - 0.12)) for x in back]


def test_pass_window_entry_and_exit_sides():
    xs, fs = _curve()
    w = Window(name="final", kind="pass", x_min_m=0.1215, x_max_m=0.1235, f_min_n=3.9e4, f_max_n=5.1e4, entry="bottom", exit="bottom")
    ok, msg, info = check_window(w, xs, fs)
    assert ok and info == {"entry": "bottom", "exit": "bottom"}
    w2 = Window(name="w2", kind="pass", x_min_m=0.1215, x_max_m=0.1235, f_min_n=3.9e4, f_max_n=5.1e4, entry="left", exit="bottom")
    ok, msg, _ = check_window(w2, xs, fs)
    assert not ok and msg == "entered through bottom, expected left"
    w3 = Window(name="w3", kind="pass", x_min_m=0.125, x_max_m=0.126, f_min_n=0.0, f_max_n=1e5)
    assert check_window(w3, xs, fs)[1] == "never entered"


def test_block_and_threshold_windows():
    xs, fs = _curve()
    assert check_window(Window(name="b", kind="block", x_min_m=0.111, x_max_m=0.118, f_min_n=1000.0, f_max_n=1e5), xs, fs)[0]
    ok, msg, _ = check_window(Window(name="b", kind="block", x_min_m=0.121, x_max_m=0.122, f_min_n=1000.0, f_max_n=1e5), xs, fs)
    assert not ok and msg.startswith("touched")
    ok, _, info = check_window(Window(name="c", kind="threshold", x_min_m=0.118, x_max_m=0.123, f_min_n=3000.0), xs, fs)
    assert ok and info["position_m"] == pytest.approx(0.12015, abs=2e-6)
    assert not check_window(Window(name="c", kind="threshold", x_min_m=0.110, x_max_m=0.119, f_min_n=3000.0), xs, fs)[0]


def test_envelope_and_the_first_failing_element_is_named():
    xs, fs = _curve()
    loading = [True] * (len(xs) // 2) + [False] * (len(xs) - len(xs) // 2)
    env = Envelope(x_m=(0.120, 0.1225), f_min_n=(-1000.0, 4.8e4), f_max_n=(1000.0, 5.2e4))
    assert check_envelope(env, xs, fs, loading)[0]
    tight = Envelope(x_m=(0.120, 0.1225), f_min_n=(-1000.0, 5.1e4), f_max_n=(1000.0, 5.2e4))
    assert not check_envelope(tight, xs, fs, loading)[0]
    ev = Evaluation(values=(ValueLimit(value="peak_force_n", min=4.9e4, max=5.1e4), ValueLimit(value="cycle_time_s", max=5.0)),
                    envelope=env, hold_tolerance_n=500.0)
    ok, why, details = evaluate(ev, xs, fs, loading, {"peak_force_n": 5e4, "cycle_time_s": 6.0}, 100.0)
    assert not ok and why == "value cycle_time_s: 6 above 5" and [d["ok"] for d in details] == [True, False, True, True]
    ok, why, _ = evaluate(ev, xs, fs, loading, {"peak_force_n": 5e4, "cycle_time_s": 4.0}, 600.0)
    assert not ok and why.startswith("hold band")


@pytest.mark.parametrize("sin2", [True, False])
def test_force_ramp_reaches_its_end_with_the_declared_peak_rate(sin2):
    r = ForceRamp()
    r.start(1.0, 2000.0, 50000.0, 1e5, sin2)
    ts = [1.0 + 1e-4 * k for k in range(10000)]
    vals = [r.value(t) for t in ts]
    assert vals[0][0] == 2000.0 and r.value(10.0) == (50000.0, 0.0)
    assert max(v[1] for v in vals) == pytest.approx(1e5, rel=1e-3)
    fd = [(b[0] - a[0]) / 1e-4 for a, b in zip(vals, vals[1:])]
    assert max(abs(d - v[1]) for d, v in zip(fd, vals) if v[1] != 0.0) < 0.02 * 1e5 + (0 if sin2 else 1e5)
    assert math.isclose(r.T, (0.5 * math.pi if sin2 else 1.0) * 0.48, rel_tol=1e-9)


def test_every_key_of_the_shipped_cycle_files_is_commented():
    for name in ("config/recipes/press-50kN.yaml", "config/scenarios/press-cycle.yaml", "config/scenarios/press-cycle-mismatch.yaml"):
        for ln, line in enumerate(open(name).read().splitlines(), start=1):
            s = line.strip()
            if not s or s.startswith("#") or s.endswith(":"):
                continue
            assert "#" in s, f"{name} line {ln} has no comment: {line!r}"
