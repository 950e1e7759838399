"""One loop assembly (presscontrol/rt/assemble.py) for ``pressctl run``, ``pressctl latency`` and pressd's RT
child, and the backend registry (name -> module, imported lazily) the CLI's ``--backend`` choices come from."""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.config import load_press_config
from presscontrol.errors import ConfigError
from presscontrol.rt import assemble, backends
from presscontrol.safety.monitor import SafetyMonitor

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "press.yaml"
PAPER_II = ROOT / "config" / "scenarios" / "paper-II.yaml"


def test_the_registry_names_the_backends_and_imports_none_until_one_is_made():
    assert backends.backend_names()[:4] == ("inprocess", "can", "loopback", "canopen")
    code = ("import sys, presscontrol.rt.assemble as a; "
            "print(sorted(m for m in ('presscontrol.sim.inprocess', 'presscontrol.io.can', 'presscontrol.io.loopback', 'can',"
            " 'presscontrol.devices.backend', 'canopen')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_an_unknown_or_broken_backend_is_a_config_error_naming_it():
    cfg = load_press_config(CONFIG)
    ctx = assemble.context(cfg, CONFIG)
    with pytest.raises(ConfigError) as ei:
        assemble.make_backend("carrier-pigeon", ctx)
    assert ei.value.problems[0][:2] == ("--backend", "carrier-pigeon") and "loopback" in ei.value.problems[0][2]
    backends.register_backend("broken", "presscontrol.no_such_module:factory")
    try:
        with pytest.raises(ConfigError, match="no_such_module"):
            assemble.make_backend("broken", ctx)
    finally:
        del backends.BACKENDS["broken"]
    with pytest.raises(ValueError):
        backends.register_backend("bad", "no colon")


def test_a_registered_backend_is_one_line_and_a_choice_of_pressctl_run(tmp_path, capsys):
    backends.register_backend("echo-test", "presscontrol.rt.backends:loopback", "a second name for the loopback")
    try:
        rc = main(["run", "--config", str(CONFIG), "--backend", "echo-test", "--trajectory", "hold", "--duration", "0.2",
                   "--clock", "fake", "--no-rt", "--json", "--out", str(tmp_path / "r.csv")])
        out = json.loads(capsys.readouterr().out)
        assert rc == 0, out
        assert out["backend"] == "echo-test" and out["faults"] == []
    finally:
        del backends.BACKENDS["echo-test"]
    with pytest.raises(SystemExit) as ei:  # gone from the registry: gone from the choices (a usage error)
        main(["run", "--config", str(CONFIG), "--backend", "echo-test", "--trajectory", "hold",
              "--out", str(tmp_path / "r.csv")])
    assert ei.value.code == 2 and "echo-test" in capsys.readouterr().err


def test_run_latency_and_pressd_assemble_the_same_loop(tmp_path, monkeypatch, capsys):
    # the validity ranges used to differ (-0.625..26.56 MPa in run, -0.5..26 MPa in pressd, none in latency)
    built = []
    real = assemble.assemble_loop

    def spy(*a, **kw):
        loop = real(*a, **kw)
        built.append(loop)
        return loop

    monkeypatch.setattr(assemble, "assemble_loop", spy)
    assert main(["run", "--config", str(CONFIG), "--trajectory", "hold", "--duration", "0.1", "--clock", "fake",
                 "--no-rt", "--json", "--out", str(tmp_path / "r.csv")]) == 0
    assert main(["latency", "--seconds", "0.05", "--json", "--no-rt", "--max-compute-p99-us", "1e9",
                 "--max-lateness-p50-us", "1e9"]) == 0
    from presscontrol.service.rtchild import build

    sup, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        args = argparse.Namespace(config=str(CONFIG), backend="inprocess", scenario=str(PAPER_II), no_rt=True)
        _, loop, svc, _ = build(args, child)
    finally:
        sup.close()
    capsys.readouterr()
    assert len(built) == 3 and built[2] is loop
    cfg = load_press_config(CONFIG)
    (x_lo, x_hi), (p_lo, p_hi) = assemble.validity_ranges(cfg.sensors)
    assert (p_lo, p_hi) == pytest.approx((-0.625e6, 26.5625e6))   # NAMUR NE 43: 3.6 / 21 mA of 25 MPa
    for lp in built:
        assert (lp.x1_lo, lp.x1_hi, lp.p_lo, lp.p_hi) == (x_lo, x_hi, p_lo, p_hi)
        assert [type(m) for m in lp.monitors] == [SafetyMonitor]     # pressd's mode manager is no monitor
        assert lp.hold_mask == lp.monitors[0].hold_mask
    assert built[2].boundary == (svc.boundary,) and not built[0].boundary


def test_latency_refuses_a_frame_map_that_does_not_load(tmp_path, capsys):
    # it used to swallow the error and measure the plain struct codecs instead of the configured frame map
    text = CONFIG.read_text()
    fm = tmp_path / "frames.yaml"
    fm.write_text("frames: [this is not a frame map\n")
    cfg = tmp_path / "press.yaml"
    import re

    cfg.write_text(re.sub(r"(?m)^frame_map:.*$", f"frame_map: {fm}", text))
    assert f"frame_map: {fm}" in cfg.read_text()
    rc = main(["latency", "--config", str(cfg), "--seconds", "0.05", "--no-rt"])
    err = capsys.readouterr().err
    assert rc == 2 and "frames.yaml" in err and "Traceback" not in err


def test_pressd_and_pressctl_offer_the_registrys_backends():
    from presscontrol.cli import build_parser as pressctl_parser
    from presscontrol.service.daemon import build_parser as pressd_parser

    def choices(parser, *path):
        for name in path:
            sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            parser = sub.choices[name]
        return tuple(next(a for a in parser._actions if "--backend" in a.option_strings).choices)

    assert choices(pressd_parser()) == backends.backend_names()
    assert choices(pressctl_parser(), "run") == backends.backend_names()
