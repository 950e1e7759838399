"""The commissioning chain identify -> tune (docs/commissioning.md, step 6): the scenario that `pressctl identify
--scenario-out` writes is one `pressctl tune` accepts and tunes on, and the gains patch it writes is a valid
press-configuration patch. The plumbing with a tiny budget; the 1.5x figure is benchmarks/bench_identify_tune.py."""

from __future__ import annotations

from pathlib import Path

import yaml

from presscontrol.cli import main
from test_ident_cli import short_csv  # noqa: F401  (the fixture: a short identification stroke)

ROOT = Path(__file__).resolve().parents[2]
SCN = ROOT / "config" / "scenarios"


def test_identified_scenario_tunes(short_csv, tmp_path, capsys):  # noqa: F811
    ident = tmp_path / "identified-hw1.yaml"
    assert main(["identify", "--csv", str(short_csv), "--config", str(ROOT / "config" / "press.yaml"),
                 "--scenario", str(SCN / "hardware-I.yaml"), "--max-steps", "1", "--scenario-out", str(ident)]) == 0
    capsys.readouterr()
    gains = tmp_path / "pid_ff.yaml"
    assert main(["tune", "--controller", "pid_ff", "--scenario", str(ident), "--held-out",
                 "--spread-scenario", str(SCN / "paper-I.yaml"), "--budget", "2", "--window", "1",
                 "--plants", "0", "--jobs", "1", "--out", str(gains)]) == 0
    out = capsys.readouterr().out
    assert "identified-hw1" in out and "gains patch" in out
    rec = yaml.safe_load(gains.read_text())["control"]["pid_ff"]
    assert all(rec[k] > 0.0 for k in ("kp_v_per_m", "ki_v_per_m_s", "kd_v_s_per_m"))
    assert main(["config", "check", str(gains)]) == 0


def _bench():
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_identify_tune", ROOT / "benchmarks" / "bench_identify_tune.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_bench_true_presses_are_issue_13_presses_and_their_data_sheet_follows(tmp_path):
    """benchmarks/bench_identify_tune.py --press-seed: seed 0 is hardware-I's plant with unequal edges, a seed
    S >= 1 a press of issue 13's spread on hardware-I's test cycle; the controllers' valve data sheet of each
    true-press scenario is that press's own overlap and leakage, and the scenarios load (RK4 step included)."""
    import numpy as np

    from presscontrol.config import load_scenario
    from presscontrol.ident import spread

    b = _bench()
    for seed in (0, 1, 2, 3):
        w = tmp_path / str(seed)
        w.mkdir()
        true_hw, stroke, what = b.write_scenarios(w, seed)
        ls, st = load_scenario(true_hw), load_scenario(stroke)
        v = ls.scenario.plant.valve
        assert ls.config.press.valve_overlap_v == v.overlap_v
        assert ls.config.press.valve_null_leakage == v.null_leakage
        assert st.scenario.plant.valve == v and st.scenario.plant.deviations == ls.scenario.plant.deviations
        assert ls.scenario.trajectory == load_scenario(SCN / "hardware-I.yaml").scenario.trajectory
        if seed == 0:
            assert (v.gain_a_factor, v.gain_b_factor) == (b.EDGE_A, b.EDGE_B)
        else:
            press = spread.draw(np.random.default_rng(seed))
            assert v.gain_a_factor == press["gain_a"] and v.overlap_v == press["overlap_v"]
            assert ls.scenario.plant.deviations.mass_factor == press["mass"]
            assert ls.scenario.plant.friction.seal_coefficient > 0.0  # hardware-I's seal friction stays
            assert f"seed {seed}" in what


def test_bench_judges_the_identified_gains_with_the_identified_data_sheet(tmp_path):
    """The gains tuned on the identified press run on the true press with the identified valve data sheet (what
    the commissioning patch gives the controllers); the identified scenario gets the true press's RK4 step."""
    from presscontrol.config import load_scenario

    b = _bench()
    true_hw, _, _ = b.write_scenarios(tmp_path, 1)
    ident = tmp_path / "identified-hw1.yaml"
    doc = yaml.safe_load(true_hw.read_text())
    doc["plant"]["valve"]["overlap_v"] = 0.0777
    doc["plant"]["valve"]["null_leakage"] = 4.4e-13
    doc["plant"]["substep_s"] = 2e-4
    ident.write_text("# identified\n" + yaml.safe_dump(doc, sort_keys=False))
    judged = b.with_identified_sheet(ident, true_hw, tmp_path)
    li, lj, lt = load_scenario(ident), load_scenario(judged), load_scenario(true_hw)
    assert li.config.press.valve_overlap_v == 0.0777 and li.config.press.valve_null_leakage == 4.4e-13
    assert li.scenario.plant.substep_s == lt.scenario.plant.substep_s
    assert ident.read_text().startswith("# identified\n")
    assert lj.config.press.valve_overlap_v == 0.0777 and lj.scenario.plant == lt.scenario.plant
