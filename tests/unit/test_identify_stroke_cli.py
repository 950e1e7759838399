"""pressctl identify --stroke: bad input exits 2 naming the argument, an unreachable pressd exits 3 naming the
socket; nothing is sent anywhere (the run through pressd: tests/sim/test_daemon_identify.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from presscontrol.cli import main

ROOT = Path(__file__).resolve().parents[2]
STROKE = str(ROOT / "config" / "recipes" / "identify.yaml")


@pytest.mark.parametrize("argv,needle", [
    (["--stroke", "/nonexistent/identify.yaml"], "--stroke /nonexistent/identify.yaml: no such file"),
    (["--stroke", STROKE, "--timeout", "0"], "--timeout"),
    (["--stroke", STROKE, "--speed", "nan"], "--speed"),
    (["--stroke", STROKE, "--out", "x.yaml"], "--out"),
])
def test_bad_input_exits_2_naming_it(argv, needle, capsys, tmp_path):
    assert main(["identify", *argv, "--socket", str(tmp_path / "none.sock")]) == 2
    assert needle in capsys.readouterr().err


def test_a_bad_stroke_recipe_exits_2_naming_the_key(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(STROKE).read_text().replace("settle_s: 0.5 ", "settle_s: -1 "))
    assert main(["identify", "--stroke", str(bad), "--socket", str(tmp_path / "none.sock")]) == 2
    assert "identify.settle_s" in capsys.readouterr().err


def test_csv_and_stroke_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--csv", "a.csv", "--stroke", STROKE])
    assert exc.value.code == 2


def test_unreachable_pressd_exits_3_naming_the_socket(capsys, tmp_path):
    sock = str(tmp_path / "none.sock")
    assert main(["identify", "--stroke", STROKE, "--socket", sock]) == 3
    assert sock in capsys.readouterr().err
