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
