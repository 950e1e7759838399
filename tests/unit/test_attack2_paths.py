"""Path arguments that once tracebacked (OSError: File name too long, from pathlib's is_file/is_symlink, which
only swallow ENOENT-like errors) or were written through: each exits 2 naming the option, before anything runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from presscontrol.cli import main

ROOT = Path(__file__).resolve().parents[2]
CFG = str(ROOT / "config" / "press.yaml")
CO = str(ROOT / "config" / "canopen" / "press-3nodes.yaml")
LONG = "a" * 3000  # longer than NAME_MAX / PATH_MAX


@pytest.mark.parametrize("argv,flag", [
    (["identify", "--csv", "x.csv", "--config", LONG], "--config"),
    (["identify", "--csv", "x.csv", "--scenario", LONG], "--scenario"),
    (["identify", "--csv", "/tmp/" + LONG], "--csv"),
    (["run", "--config", LONG, "--backend", "canopen", "--trajectory", "hold", "--out", "o.csv"], "--config"),
    (["run", "--config", CFG, "--backend", "inprocess", "--scenario", LONG, "--out", "o.csv"], "--scenario"),
    (["can", "simulate", "--config", CO, "--interface", "virtual", "--channel", "attack2-long", "--scenario", LONG,
      "--duration", "0.05"], "--scenario"),
])
def test_a_path_too_long_exits_2_naming_the_option(argv, flag, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err


def test_run_out_too_long_or_a_symlink_is_refused_before_the_run(tmp_path, capsys):
    for out, why in ((tmp_path / LONG, "usable file name"), (tmp_path / "link.csv", "symbolic link")):
        if why == "symbolic link":
            out.symlink_to(tmp_path / "elsewhere.csv")
        rc = main(["run", "--config", CFG, "--backend", "inprocess", "--trajectory", "hold", "--clock", "fake",
                   "--duration", "0.05", "--no-rt", "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and "--out" in err and why in err, err
    assert not (tmp_path / "elsewhere.csv").exists()  # nothing written through the link


def test_devices_canopen_too_long_exits_2_naming_the_key(tmp_path, capsys):
    text = (ROOT / "config" / "press.yaml").read_text()
    import re

    cfg = tmp_path / "press.yaml"
    cfg.write_text(re.sub(r"^  canopen: .*$", f"  canopen: {LONG}", text, flags=re.M).replace(
        "frame_map: frames/", f"frame_map: {ROOT}/config/frames/"))
    rc = main(["run", "--config", str(cfg), "--backend", "canopen", "--trajectory", "hold", "--duration", "0.1",
               "--no-rt", "--interface", "virtual", "--channel", "attack2-co", "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "devices.canopen" in err and "Traceback" not in err, err


@pytest.mark.parametrize("backend", ["loopback", "can", "canopen"])
def test_pressd_refuses_a_scenario_with_a_backend_that_is_not_the_simulator(backend, tmp_path):
    # pressd --backend can --scenario X came up on the real bus, the scenario silently ignored
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "presscontrol.service.daemon", "--config", CFG, "--backend", backend,
                        "--scenario", str(ROOT / "config" / "scenarios" / "identify.yaml"), "--socket",
                        str(tmp_path / "s.sock"), "--record-dir", str(tmp_path / "rec"), "--no-rt"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "--scenario" in r.stderr and "inprocess" in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "s.sock").exists()


@pytest.mark.parametrize("argv,flag", [
    (["--seconds", "1e-300"], "--seconds"),
    (["--max-compute-p99-us", "nan"], "--max-compute-p99-us"),
    (["--max-lateness-p50-us", "-5"], "--max-lateness-p50-us"),
    (["--max-lateness-p50-us", "inf"], "--max-lateness-p50-us"),
])
def test_latency_refuses_a_meaningless_duration_or_floor(argv, flag, capsys):
    # each ran: a NaN or negative floor reported MISSED whatever was measured, 1e-300 s judged a few cycles
    assert main(["latency", "--no-rt", *argv]) == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err


def test_canopen_with_no_interface_anywhere_names_the_keys_and_the_options(monkeypatch, capsys, tmp_path):
    # was only 'Unknown interface type "None"' from python-can: nothing said where to set it
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/can.conf
    monkeypatch.chdir(tmp_path)                # no ./can.ini
    rc = main(["run", "--config", CFG, "--backend", "canopen", "--trajectory", "hold", "--duration", "0.1", "--no-rt",
               "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "press-3nodes.yaml" in err and "--interface" in err, err


@pytest.mark.parametrize("old,new,needle", [
    ("signal: holding_valve_open}", "signal: hold_open}", "did you mean to rename 'hold_open'"),  # the old name
    ("signal: x1_m,", "signal: x1_mm,", "x1_m"),                                                # a typo
])
def test_canopen_nodes_without_a_signal_the_loop_needs_exit_2_before_the_bus(tmp_path, capsys, old, new, needle):
    # 'hold_open' (the old name) was written into a dummy slot: the holding valve never commanded, no error
    import shutil

    shutil.copytree(ROOT / "config", tmp_path / "config")
    co = tmp_path / "config" / "canopen" / "press-3nodes.yaml"
    text = co.read_text()
    assert old in text
    co.write_text(text.replace(old, new))
    rc = main(["run", "--config", str(tmp_path / "config" / "press.yaml"), "--backend", "canopen", "--trajectory",
               "hold", "--duration", "0.1", "--no-rt", "--interface", "virtual", "--channel", "attack2-sig",
               "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and "press-3nodes.yaml" in err and needle in err and "Traceback" not in err, err
    assert not (tmp_path / "o.csv").exists()


def test_config_check_knows_a_canopen_configuration(tmp_path, capsys):
    # it was taken for a frame map (it has bitrate_bps) and refused key by key: no way to check one
    co = ROOT / "config" / "canopen" / "press-3nodes.yaml"
    assert main(["config", "check", str(co)]) == 0
    assert "CANopen configuration" in capsys.readouterr().out
    import shutil

    shutil.copytree(ROOT / "config", tmp_path / "config")
    bad = tmp_path / "config" / "canopen" / "press-3nodes.yaml"
    bad.write_text(bad.read_text().replace("signal: holding_valve_open}", "signal: hold_open}"))
    assert main(["config", "check", str(bad)]) == 2
    out = capsys.readouterr()
    assert "did you mean to rename 'hold_open'" in out.out + out.err


def test_a_misspelt_default_controller_gets_a_did_you_mean(tmp_path, capsys):
    # --controller edoo said "did you mean 'edo'?", control.default_controller: edoo only listed the names
    p = tmp_path / "p.yaml"
    p.write_text(f"patch_of: {CFG}\ncontrol:\n  default_controller: edoo\n")
    assert main(["config", "check", str(p)]) == 2
    out = capsys.readouterr()
    assert "control.default_controller" in out.out + out.err and "did you mean 'edo'?" in out.out + out.err
