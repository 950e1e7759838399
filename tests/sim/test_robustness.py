"""pressctl robustness and pressctl tune end to end (tiny budgets, short runs), and the runs they share."""

import json
import math
from pathlib import Path

import pytest
import yaml

from presscontrol.cli import main
from presscontrol.config import load_press_config
from presscontrol.tuning import spread
from presscontrol.tuning.evaluate import Case, Runner, run_case

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"


def test_a_perturbed_plant_changes_the_run_not_the_controller():
    nominal = run_case(Case(str(SCN / "paper-I.yaml"), "pid_ff", duration_s=1.0))
    # the valve 1.5x stronger: the same PID+FF (nominal Kv in its feed-forward) now overshoots its reference
    ps = spread.PlantSample(flow_gain_a=1.5, flow_gain_b=1.5)
    strong = run_case(Case(str(SCN / "paper-I.yaml"), "pid_ff", plant=ps, duration_s=1.0))
    assert strong["max_abs_error_true_m"] > 1.2 * nominal["max_abs_error_true_m"]
    assert nominal["finite"] and not nominal["diverged"]
    # gains reach the controller: a 10x weaker P gain is worse on the same plant
    soft = run_case(Case(str(SCN / "paper-I.yaml"), "pid_ff", gains=(("kp_v_per_m", 230.0),), duration_s=1.0))
    assert soft["max_abs_error_true_m"] > nominal["max_abs_error_true_m"]


def test_runner_two_processes_gives_the_same_figures_in_order():
    cases = [Case(str(SCN / "paper-II.yaml"), c, duration_s=0.6, tag=c) for c in ("pid", "pid_ff", "edo")]
    with Runner(2) as r:
        par = r.map(cases)
    ser = [run_case(c) for c in cases]
    assert [p["tag"] for p in par] == ["pid", "pid_ff", "edo"]
    for a, b in zip(par, ser):
        assert a["max_abs_error_true_m"] == b["max_abs_error_true_m"] and a["rms_du_v"] == b["rms_du_v"]


def test_robustness_table_and_json(tmp_path, capsys):
    out = tmp_path / "rob.json"
    rc = main(["robustness", "--controller", "edo", "pid_ff", "--plants", "2", "--seed", "3", "--duration", "1",
               "--jobs", "1", "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "median max|e| um" in text and "edo" in text and "pid_ff" in text
    d = json.loads(out.read_text())
    assert d["seed"] == 3 and len(d["plants"]) == 2
    assert d["plants"] == [p.as_dict() for p in spread.sample(2, 3)]
    assert {r["name"] for r in d["spread"]} >= {"flow_gain_a", "valve_bandwidth_hz", "delay_samples"}
    for name in ("edo", "pid_ff"):
        r = d["results"][name]
        assert len(r["max_abs_error_true_m"]) == 2 and r["divergences"] in (0, 1, 2)
        assert r["worst_max_abs_error_true_m"] == max(r["max_abs_error_true_m"])
        assert min(r["max_abs_error_true_m"]) <= r["median_max_abs_error_true_m"] <= r["worst_max_abs_error_true_m"]


def test_robustness_counts_a_divergence():
    from presscontrol.commands.robustness import summarise

    runs = [{"max_abs_error_true_m": 2e-5, "finite": True, "diverged": False, "rms_du_v": 1e-3},
            {"max_abs_error_true_m": 3e-3, "finite": True, "diverged": True, "rms_du_v": 1e-3},
            {"max_abs_error_true_m": math.nan, "finite": False, "diverged": True, "rms_du_v": math.nan}]
    s = summarise(runs)
    assert s["divergences"] == 2 and s["worst_plant"] == 2 and s["worst_max_abs_error_true_m"] == math.inf
    assert s["median_max_abs_error_true_m"] == 3e-3


@pytest.mark.parametrize("argv, word", [
    (["--controller", "lqr"], "lqr"),
    (["--plants", "0"], "--plants"),
    (["--jobs", "3"], "--jobs"),
    (["--scenario", "/nonexistent.yaml"], "nonexistent"),
])
def test_robustness_bad_input_exits_2(argv, word, capsys):
    assert main(["robustness", *argv]) == 2
    assert word in capsys.readouterr().err


def test_tune_writes_a_patch_config_check_accepts(tmp_path, capsys):
    out = tmp_path / "pid_ff.yaml"
    log = tmp_path / "log.json"
    rc = main(["tune", "--controller", "pid_ff", "--scenario", str(SCN / "paper-II.yaml"),
               "--held-out", str(SCN / "mismatch-II.yaml"), "--budget", "4", "--window", "0.8", "--plants", "1",
               "--jobs", "1", "--out", str(out), "--json", str(log)])
    assert rc == 0
    text = capsys.readouterr().out
    assert text.count("eval ") == 4 and "held-out" in text
    cfg = load_press_config(out)  # what `pressctl config check` loads
    patch = yaml.safe_load(out.read_text())
    assert list(patch) == ["patch_of", "control"] and list(patch["control"]) == ["pid_ff"]
    assert patch["control"]["pid_ff"]["feedforward"] is True  # the complete record, not just the tuned keys
    d = json.loads(log.read_text())
    assert len(d["evaluations"]) == 4
    best = min(d["evaluations"], key=lambda e: e["J"])
    assert d["best"] == best["index"] and best["J"] <= d["evaluations"][0]["J"]
    assert cfg.control.pid_ff.kp_v_per_m == best["gains"]["kp_v_per_m"]
    assert main(["config", "check", str(out)]) == 0


@pytest.mark.parametrize("argv, word", [
    (["--controller", "pid"], "literally"),
    (["--controller", "nope"], "nope"),
    (["--controller", "edo", "--budget", "0"], "--budget"),
    (["--controller", "edo", "--held-out", "/nonexistent.yaml"], "nonexistent"),
])
def test_tune_bad_input_exits_2(argv, word, tmp_path, capsys):
    assert main(["tune", "--scenario", str(SCN / "paper-II.yaml"), "--out", str(tmp_path / "x.yaml"), *argv]) == 2
    assert word in capsys.readouterr().err
    assert not (tmp_path / "x.yaml").exists()
