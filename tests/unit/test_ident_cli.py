"""pressctl identify: bad input exits 2 naming the field; --json values under key paths; --out is a patch that
pressctl config check accepts (a short stroke and one optimiser step: the plumbing, not the accuracy, which
tests/sim/test_identify.py checks)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.config import load_scenario
from presscontrol.ident import spread
from presscontrol.ident.stroke import ChirpSegment, StepSegment, load_stroke
from presscontrol.record import write_csv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def short_csv(tmp_path_factory):
    loaded = load_scenario(ROOT / "config" / "scenarios" / "identify.yaml")
    stroke = dataclasses.replace(load_stroke(ROOT / "config" / "recipes" / "identify.yaml", loaded.config),
                                 settle_s=0.2, segments=(StepSegment(0.5, 0.3), StepSegment(-0.5, 0.3),
                                                         ChirpSegment(0.6, 0.0, 1.0, 20.0, 1.5)))
    rec = spread.simulate_stroke(loaded, stroke=stroke)
    path = tmp_path_factory.mktemp("ident") / "short.csv"
    import numpy as np

    write_csv(path, ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v"), np.column_stack((rec.t, rec.x1, rec.p1, rec.p2, rec.u)))
    return path


def test_json_and_patch(short_csv, tmp_path, capsys):
    patch = tmp_path / "patch.yaml"
    assert main(["identify", "--csv", str(short_csv), "--config", str(ROOT / "config" / "press.yaml"),
                 "--max-steps", "1", "--json", "--out", str(patch)]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("press.mass_kg", "press.bulk_modulus_pa", "press.flow_gain", "press.viscous_damping_nspm",
                "press.coulomb_friction_n", "plant.valve.overlap_v", "plant.valve.gain_a_factor",
                "plant.valve.null_leakage", "plant.friction.stribeck_ratio"):
        assert isinstance(doc["values"][key], float)
    assert doc["parameters"]["mass"]["unit"] == "kg" and doc["parameters"]["mass"]["ci95"] >= 0.0
    assert doc["replay_after"]["rms_x1_m"] <= doc["replay_before"]["rms_x1_m"]
    assert main(["config", "check", str(patch)]) == 0
    assert "press configuration" in capsys.readouterr().out


def test_scenario_out_is_a_valid_scenario_of_the_identified_press(short_csv, tmp_path, capsys):
    scn = tmp_path / "identified.yaml"
    assert main(["identify", "--csv", str(short_csv), "--config", str(ROOT / "config" / "press.yaml"),
                 "--scenario", str(ROOT / "config" / "scenarios" / "moves.yaml"), "--max-steps", "1",
                 "--scenario-out", str(scn)]) == 0
    assert "identified" in capsys.readouterr().out
    assert main(["config", "check", str(scn)]) == 0
    loaded = load_scenario(scn)
    out = capsys.readouterr().out
    assert "scenario" in out
    assert loaded.scenario.trajectory.kind == "moves" and loaded.scenario.identify is None
    pl = loaded.scenario.plant
    assert 0.2 <= pl.deviations.mass_factor <= 5.0 and 0.2 <= pl.valve.gain_a_factor <= 5.0
    assert pl.valve.bandwidth_hz == 80.0 and pl.relief.chamber == "cap"  # the template's valve and relief
    assert main(["identify", "--csv", str(short_csv), "--config", str(ROOT / "config" / "press.yaml"),
                 "--scenario-out", str(scn)]) == 2
    assert "--scenario-out" in capsys.readouterr().err


def test_missing_columns_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,u_v\n0,0\n0.001,0\n")
    assert main(["identify", "--csv", str(bad), "--config", str(ROOT / "config" / "press.yaml")]) == 2
    err = capsys.readouterr().err
    assert "x1_m" in err and "line 1" in err


def test_non_finite_value_names_line_and_column(short_csv, tmp_path, capsys):
    lines = short_csv.read_text().splitlines()
    cells = lines[10].split(",")
    cells[2] = "nan"
    lines[10] = ",".join(cells)
    bad = tmp_path / "nan.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["identify", "--csv", str(bad), "--config", str(ROOT / "config" / "press.yaml")]) == 2
    err = capsys.readouterr().err
    assert "line 11, column p1_pa" in err


def test_short_recording_and_bad_arguments(tmp_path, capsys):
    short = tmp_path / "s.csv"
    short.write_text("t_s,x1_m,p1_pa,p2_pa,u_v\n" + "".join(f"{k * 1e-3},0.1,5e6,1e7,0\n" for k in range(100)))
    assert main(["identify", "--csv", str(short), "--config", str(ROOT / "config" / "press.yaml")]) == 2
    assert "rows" in capsys.readouterr().err
    assert main(["identify", "--csv", str(short), "--config", str(tmp_path / "none.yaml")]) == 2
    assert "--config" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ei:
        main(["identify", "--csv", str(short), "--max-steps", "0"])
    assert ei.value.code == 2
    assert main(["identify", "--csv", str(short), "--config", str(ROOT / "config" / "press.yaml"),
                 "--out", str(tmp_path / "no" / "p.yaml")]) == 2
    assert "--out" in capsys.readouterr().err
