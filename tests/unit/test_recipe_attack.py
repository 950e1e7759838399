"""Hostile and clumsy recipes (the attack on this wave's recipes): every refusal names the key path and the
value, exits 2 from ``pressctl config check``, and nothing tracebacks or hangs. Each case here was accepted
before the checks it tests were added (or, for the file-kind cases, pins what already held)."""

import copy
import os

import pytest
import yaml

from presscontrol.cli import main
from presscontrol.config import load_press_config
from presscontrol.cycle.recipe import RETURN_FORCE_MAX_N, load_recipe
from presscontrol.errors import ConfigError

CFG = load_press_config("config/press.yaml")
GOOD = yaml.safe_load(open("config/recipes/press-50kN.yaml"))
GOOD["press_config"] = os.path.abspath("config/press.yaml")


def _recipe(tmp_path, edit):
    d = copy.deepcopy(GOOD)
    edit(d)
    p = tmp_path / "r.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _problems(tmp_path, edit):
    with pytest.raises(ConfigError) as e:
        load_recipe(_recipe(tmp_path, edit), CFG)
    return e.value.problems


def _step(i, **kw):
    return lambda d: d["steps"][i].update(kw)


@pytest.mark.parametrize("edit,key,value", [
    # forces that make a step meaningless or impossible to finish
    (_step(1, force_n=0.0), "steps[1].force_n", 0.0),
    (_step(1, force_n=1500.0), "steps[1].force_n", 1500.0),                      # below the contact level
    (_step(1, force_tolerance_n=60000.0), "steps[1].force_tolerance_n", 60000.0),
    (_step(1, ramp_nps=1.0, timeout_s=5.0), "steps[1].ramp_nps", 1.0),           # a ramp of 75000 s in a 5 s step
    (_step(0, force_limit_n=0.0), "steps[0].contact_force_n", 2000.0),           # contact can never be detected
    (_step(0, force_limit_n=1500.0), "steps[0].contact_force_n", 2000.0),
    # decompress that raises the force, pulls beyond the press, or leaves the part loaded before the return
    (_step(3, to_force_n=60000.0), "steps[3].to_force_n", 60000.0),
    (_step(3, to_force_n=-7e4), "steps[3].to_force_n", -7e4),                    # a pull beyond -A2 ps
    (_step(3, to_force_n=-20000.0), "steps[3].to_force_n", -20000.0),  # shot the ram up at 173 mm/s into x = 0
    (_step(3, to_force_n=20000.0), "steps[3].to_force_n", 20000.0),
    (_step(3, to_force_n=1000.0, tolerance_n=1500.0), "steps[3].to_force_n", 1000.0),
    (_step(3, rate_nps=1000.0, timeout_s=3.0), "steps[3].rate_nps", 1000.0),       # 78 s of ramp in a 3 s step
    # positions in a dangerous order (x grows downwards)
    (_step(1, to_m=0.05), "steps[1].to_m", 0.05),                                # press limit above the approach
    (_step(4, to_m=0.2), "steps[4].to_m", 0.2),                                  # "return" into the part
    # a key value band no part can pass
    (lambda d: d["evaluation"]["values"][0].update(min=5e4, max=4e4), "evaluation.values[0].max", 4e4),
    (lambda d: d["evaluation"]["values"][0].update(min=5e4, max=5e4), "evaluation.values[0].max", 5e4),
    # text that would garble a terminal, the results table or a CSV row
    (lambda d: d.update(name="a\x1b[2Jb"), "name", "a\x1b[2Jb"),
    (lambda d: d.update(description="two\nlines"), "description", "two\nlines"),
    (_step(0, name="app\rroach"), "steps[0].name", "app\rroach"),
    (lambda d: d["evaluation"]["windows"][0].update(name="c\x07"), "evaluation.windows[0].name", "c\x07"),
    # a curve buffer of 250 MB preallocated in the real-time process
    (lambda d: d.update(curve_max_points=10_000_000), "curve_max_points", 10_000_000),
])
def test_a_hostile_value_is_refused_naming_key_and_value(tmp_path, edit, key, value):
    problems = _problems(tmp_path, edit)
    assert (key, value) in [(k, v) for k, v, _ in problems], problems


@pytest.mark.parametrize("order,key", [
    ((0, 1, 2, 4, 3), "steps[3]"),       # return before decompress
    ((0, 1, 0), "steps[2]"),             # an approach right after pressing
    ((0, 1, 2), "steps"),                # ends pressed: no decompress at all
    ((0, 1), "steps"),                   # press as the last step
    ((0, 1, 2, 3, 2, 4), "steps[5]"),    # a force hold after the decompress presses again, then the return
])
def test_a_position_move_or_the_end_while_the_part_is_loaded_is_refused(tmp_path, order, key):
    def edit(d):
        steps = [copy.deepcopy(d["steps"][i]) for i in order]
        for n, s in enumerate(steps):
            s["name"] = f"{s['name']}{n}"
        d["steps"] = steps
    problems = _problems(tmp_path, edit)
    assert key in [k for k, _, _ in problems], problems
    assert any("decompress" in e for _, _, e in problems)


def test_the_return_force_bound_is_the_declared_one(tmp_path):
    # exactly at the bound is allowed (to_force_n + tolerance_n == RETURN_FORCE_MAX_N)
    load_recipe(_recipe(tmp_path, _step(3, to_force_n=RETURN_FORCE_MAX_N - 500.0, tolerance_n=500.0)), CFG)


@pytest.mark.parametrize("edit", [
    lambda d: None,
    lambda d: d["steps"].pop(0),                                                    # press without an approach
    lambda d: d["steps"].insert(2, dict(d["steps"][1], name="press2", force_n=60000.0)),  # two-stage pressing
])
def test_legitimate_variants_still_load(tmp_path, edit):
    load_recipe(_recipe(tmp_path, edit), CFG)


def _check(capsys, path):
    rc = main(["config", "check", str(path)])
    return rc, capsys.readouterr().err


def test_config_check_of_a_hostile_recipe_exits_2_naming_the_key(tmp_path, capsys):
    rc, err = _check(capsys, _recipe(tmp_path, _step(3, to_force_n=20000.0)))
    assert rc == 2 and "steps[3].to_force_n" in err and "20000" in err


@pytest.mark.parametrize("kind", ["dir", "fifo", "loop", "devzero", "many-steps"])
def test_a_recipe_path_that_is_not_a_recipe_file_exits_2(tmp_path, capsys, kind):
    p = tmp_path / "r.yaml"
    if kind == "dir":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "loop":
        os.symlink(tmp_path / "r2.yaml", p)
        os.symlink(p, tmp_path / "r2.yaml")
    elif kind == "devzero":
        p = "/dev/zero"
    else:
        d = copy.deepcopy(GOOD)
        d["steps"] = [{"type": "hold", "mode": "position", "name": f"h{i}", "dwell_s": 0.0} for i in range(1001)]
        p.write_text(yaml.safe_dump(d))
    rc, err = _check(capsys, p)
    assert rc == 2 and err.strip()


@pytest.mark.parametrize("key", ["recipe press_config", "scenario recipe"])
def test_a_named_file_that_is_a_symlink_loop_exits_2(tmp_path, capsys, key):
    os.symlink(tmp_path / "b.yaml", tmp_path / "a.yaml")
    os.symlink(tmp_path / "a.yaml", tmp_path / "b.yaml")
    if key == "recipe press_config":
        p = _recipe(tmp_path, lambda d: d.update(press_config=str(tmp_path / "a.yaml")))
    else:
        s = yaml.safe_load(open("config/scenarios/press-cycle.yaml"))
        s["press_config"] = os.path.abspath("config/press.yaml")
        s["recipe"] = str(tmp_path / "a.yaml")
        p = tmp_path / "s.yaml"
        p.write_text(yaml.safe_dump(s))
    rc, err = _check(capsys, p)
    assert rc == 2
