"""pressctl: every listed subcommand exists; bad input exits 2 with a message naming the field."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.commands import COMMANDS

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_module_exists(name):
    module = importlib.import_module(f"presscontrol.commands.{name}")
    assert callable(module.add_parser)


def test_config_check_good_file(capsys):
    assert main(["config", "check", str(ROOT / "config" / "press.yaml")]) == 0
    assert "OK" in capsys.readouterr().out


def test_config_check_bad_file_exits_2_naming_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    text = (ROOT / "config" / "press.yaml").read_text()
    bad.write_text(text.replace("supply_pressure_pa: 2.0e+7", "supply_pressure_pa: 1.0e+6")
                   .replace("tank_pressure_pa: 0.0 ", "tank_pressure_pa: 2.0e+6 ")
                   .replace("frame_map: frames/", f"frame_map: {ROOT}/config/frames/"))
    assert main(["config", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "press.tank_pressure_pa" in err and "2000000.0" in err


def test_config_check_yaml_syntax_error(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("press:\n  mass_kg: [1, 2\n")
    assert main(["config", "check", str(bad)]) == 2
    assert "YAML syntax" in capsys.readouterr().err


def test_usage_error_exits_2():
    r = subprocess.run([sys.executable, "-m", "presscontrol.cli", "config", "check"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "FILE" in r.stderr
