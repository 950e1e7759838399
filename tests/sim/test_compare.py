"""pressctl compare: table, JSON, plots, bad input."""

import json
from pathlib import Path

from presscontrol.cli import main

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"


def test_compare_writes_json_and_plots(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = main(["compare", "--scenario", str(SCN / "paper-II.yaml"), "--controller", "edo", "pid",
               "--duration", "2", "--json", str(out), "--plots", str(tmp_path / "plots")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "paper-II" in text and "edo" in text and "pid" in text and "rms du mV" in text
    res = json.loads(out.read_text())["results"]
    assert [(r["scenario"], r["controller"]) for r in res] == [("paper-II", "edo"), ("paper-II", "pid")]
    for r in res:
        for k in ("max_abs_error_true_m", "max_abs_error_outside_steps_true_m", "rms_error_true_m", "peak_abs_u_v", "rms_du_v"):
            assert isinstance(r[k], float)
        assert 0.0 < r["rms_du_v"] < r["peak_abs_u_v"]  # V per cycle: the valve activity
    edo, pid = res
    assert edo["max_abs_error_true_m"] < 5e-6 < pid["max_abs_error_true_m"]
    names = sorted(p.name for p in (tmp_path / "plots").iterdir())
    assert names == ["paper-II-command.png", "paper-II-error.png", "paper-II-estimates.png", "paper-II-pressures.png"]


def test_compare_bad_input_exits_2(tmp_path, capsys):
    assert main(["compare", "--scenario", str(SCN / "paper-II.yaml"), "--controller", "lqr"]) == 2
    assert "lqr" in capsys.readouterr().err
    assert main(["compare", "--scenario", str(tmp_path / "nope.yaml")]) == 2
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    # a missing output directory is created; one that cannot be (a file in the way) is refused up front
    assert main(["compare", "--scenario", str(SCN / "paper-II.yaml"), "--json", str(blocker / "r.json")]) == 2
    assert "a-file" in capsys.readouterr().err
