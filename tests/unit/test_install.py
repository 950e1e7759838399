"""The wheel carries the configuration templates, systemd files and docs; ``pressctl install`` lays them out
(never overwriting /etc); ``pressctl latency`` runs from the installed wheel, outside the checkout."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from presscontrol.commands import install as INST
from presscontrol.data import data_root

REPO = Path(__file__).resolve().parents[2]


def test_install_lays_out_every_file_and_never_overwrites_etc(tmp_path, capsys):
    root = data_root()
    pressd = "/srv/venv/bin/pressd"
    done = INST.install(tmp_path, False, pressd, root)
    assert not done["kept"] and not done["same"] and not done["replaced"]
    for rel in ("etc/systemd/system/pressd.service", "etc/systemd/network/80-can0.network",
                "etc/systemd/network/80-can0.link", "usr/lib/sysusers.d/presscontrol.conf",
                "usr/lib/tmpfiles.d/presscontrol.conf", "etc/presscontrol/press.yaml",
                "etc/presscontrol/frames/canopen-aio.yaml", "usr/share/presscontrol/config/press.yaml",
                "usr/share/presscontrol/config/scenarios/paper-I.yaml", "usr/share/doc/presscontrol/deployment.md"):
        assert (tmp_path / rel).is_file(), rel
    unit = (tmp_path / "etc/systemd/system/pressd.service").read_text()
    assert f"ExecStart={pressd} --config /etc/presscontrol/press.yaml" in unit
    assert INST.SHIPPED_PRESSD not in unit
    # the installed configuration loads, its frame map found beside it
    assert INST.check_installed(tmp_path, False, root).endswith("etc/presscontrol/press.yaml")

    # an operator's edits in /etc survive a second install; package files are put back
    cfg = tmp_path / "etc/presscontrol/press.yaml"
    cfg.write_text(cfg.read_text() + "# site edit\n")
    unitf = tmp_path / "etc/systemd/system/pressd.service"
    unitf.write_text(unit.replace("WatchdogSec=2s", "WatchdogSec=3s"))
    tmpf = tmp_path / "usr/lib/tmpfiles.d/presscontrol.conf"
    tmpf.write_text("garbage\n")
    capsys.readouterr()
    done = INST.install(tmp_path, False, pressd, root)
    out = capsys.readouterr().out
    assert sorted(done["kept"]) == ["/etc/presscontrol/press.yaml", "/etc/systemd/system/pressd.service"]
    assert done["replaced"] == ["/usr/lib/tmpfiles.d/presscontrol.conf"]
    assert cfg.read_text().endswith("# site edit\n") and "WatchdogSec=3s" in unitf.read_text()
    assert tmpf.read_text() == (root / "systemd/presscontrol.tmpfiles").read_text()
    assert "kept" in out and "not overwritten" in out


def test_dry_run_writes_nothing(tmp_path, capsys):
    done = INST.install(tmp_path / "root", True, "/x/pressd", data_root())
    assert done["new"] and not (tmp_path / "root").exists()
    assert "would new" in capsys.readouterr().out


def test_bad_prefix_is_exit_2_naming_it(tmp_path, capsys):
    from presscontrol.cli import main

    f = tmp_path / "file"
    f.write_text("x")
    assert main(["install", "--prefix", str(f)]) == 2
    assert "--prefix" in capsys.readouterr().err
    assert main(["install", "--prefix", str(tmp_path / "p"), "--pressd", "rel/pressd"]) == 2
    assert "--pressd" in capsys.readouterr().err


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)


def test_wheel_carries_the_data_and_works_installed(tmp_path):
    """Build the wheel, install it into a fresh venv (dependencies from this environment), then
    ``pressctl install --prefix`` and ``pressctl latency --seconds 1`` from outside the checkout."""
    r = _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "dist"), str(REPO)])
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = (tmp_path / "dist").glob("presscontrol-*.whl")
    names = set(zipfile.ZipFile(whl).namelist())
    for rel in ("config/press.yaml", "config/frames/canopen-aio.yaml", "config/scenarios/paper-I.yaml",
                "systemd/pressd.service", "systemd/presscontrol.sysusers", "systemd/presscontrol.tmpfiles",
                "systemd/80-can0.network", "systemd/80-can0.link", "docs/deployment.md", "docs/operating.md"):
        assert "presscontrol/_data/" + rel in names, rel

    venv = tmp_path / "venv"
    r = _run([sys.executable, "-m", "venv", str(venv)])
    assert r.returncode == 0, r.stderr
    vpy = venv / "bin" / "python"
    r = _run([str(vpy), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(whl)])
    assert r.returncode == 0, r.stderr[-3000:]
    # the dependencies (numpy, pyyaml, python-can, structlog) from this environment, without its presscontrol
    vsite = Path(_run([str(vpy), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    deps = [p for p in site.getsitepackages() if Path(p, "numpy").is_dir()]
    assert deps
    (vsite / "zz-deps.pth").write_text("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run([str(vpy), "-c", "import presscontrol, presscontrol.frames as f; print(presscontrol.__file__); "
                                  "print(f.DEFAULT_FRAME_MAP)"], cwd=work, env=env)
    assert where.returncode == 0, where.stderr
    pkg, fmap = where.stdout.split()
    assert pkg.startswith(str(venv)) and "/_data/config/frames/" in fmap

    pressctl = str(venv / "bin" / "pressctl")
    r = _run([pressctl, "install", "--prefix", str(tmp_path / "stage")], cwd=work, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"ExecStart={venv}/bin/pressd " in (tmp_path / "stage/etc/systemd/system/pressd.service").read_text()
    assert (tmp_path / "stage/etc/presscontrol/press.yaml").is_file()

    r = _run([pressctl, "latency", "--seconds", "1", "--no-rt", "--json",
              "--max-compute-p99-us", "1e9", "--max-lateness-p50-us", "1e9"], cwd=work, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    rep = json.loads(r.stdout)
    assert rep["cycles"] > 100 and "_data/config/frames" in json.dumps(rep["backend"])


@pytest.mark.parametrize("rel", ["systemd/pressd.service", "config/press.yaml", "docs/deployment.md"])
def test_data_path_finds_the_checkouts_files(rel):
    from presscontrol.data import data_path

    assert data_path(rel).is_file()
