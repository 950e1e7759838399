"""pressctl against a running pressd (in-process press): --wait on start and jog --distance, the status
additions (velocity, force in kN, NMT names, bar only), refusals naming the command in mm, status | head."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from presscontrol.config import load_press_config
from test_daemon import CONFIG, REPO, Daemon, enable, pressctl  # noqa: E402 - tests/sim on sys.path


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("pressd"))
    try:
        d.wait_up()
        yield d
    finally:
        d.kill()


def test_status_shows_velocity_force_nmt_and_one_pressure_unit(daemon):
    r = pressctl("status", "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert re.search(r"^velocity\s+-?\d+\.\d\d mm/s", out, re.M), out
    assert re.search(r"^force\s+-?\d+\.\d\d kN", out, re.M), out
    assert "MPa" not in out and " Pa" not in out and out.count(" bar") == 2, out
    assert re.search(r"node (OPERATIONAL|PRE-OPERATIONAL|STOPPED|BOOT-UP|UNKNOWN) \(\d+\)|node -", out), out
    st = json.loads(pressctl("status", "--json", "--socket", daemon.sock_path).stdout)
    press = load_press_config(CONFIG).press
    assert st["force_n"] == pytest.approx(press.area_cap_m2 * st["p1_pa"] - press.area_rod_m2 * st["p2_pa"])
    assert st["ring"]["name"].startswith("pressd-") and "x1_m" in st["ring"]["columns"]


def test_start_wait_returns_after_the_move_with_its_final_error(daemon):
    enable(daemon)
    r = pressctl("start", "--to", "100", "--speed", "25", "--wait", "--socket", daemon.sock_path, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"start: done in [\d.]+ s: position ([\d.]+) mm, target 100\.000 mm, error ([-+][\d.]+) um "
                  r"\(state HOLDING\)", r.stdout)
    assert m, r.stdout + r.stderr
    pos, err = float(m.group(1)), float(m.group(2))
    assert abs(pos - 100.0) < 0.3 and err == pytest.approx((pos - 100.0) * 1e3, abs=0.01)
    st = daemon.status()  # returned after the move, not while it runs
    assert st["state"] == "HOLDING" and abs(st["x1_m"] - 0.100) < 3e-4
    assert "MOVING" in r.stderr  # the progress (one line a second when not on a terminal)


def test_jog_distance_wait(daemon):
    daemon.wait_state("HOLDING")
    x0 = daemon.status()["x1d_m"]
    r = pressctl("jog", "--velocity", "-10", "--distance", "5", "--wait", "--socket", daemon.sock_path, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "jog: done" in r.stdout
    st = daemon.status()
    assert st["state"] == "HOLDING" and abs(st["x1_m"] - (x0 - 0.005)) < 3e-4
    r = pressctl("jog", "--velocity", "5", "--wait", "--socket", daemon.sock_path)
    assert r.returncode == 2 and "--wait needs --distance" in r.stderr


def test_refusals_name_the_command_in_the_operators_units(daemon):
    r = pressctl("start", "--to", "500", "--speed", "10", "--socket", daemon.sock_path)
    assert r.returncode == 1
    assert "pressctl start: refused: --to (field 'to_m'): 500 mm is outside the soft limits [5, 205] mm" in r.stderr, r.stderr
    r = pressctl("jog", "--velocity", "50", "--distance", "1", "--socket", daemon.sock_path)
    assert r.returncode == 1 and r.stderr.startswith("pressctl jog: refused: --velocity") and "20 mm/s" in r.stderr, r.stderr


def test_status_into_head_ends_without_a_traceback(daemon):
    p = subprocess.run(f"{sys.executable} -m presscontrol.cli status --socket {daemon.sock_path} | head -n 0",
                       shell=True, capture_output=True, text=True, timeout=60, cwd=REPO)
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr


def test_watch_once_from_the_daemons_ring(daemon):
    r = pressctl("watch", "--once", "--scope", "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("pressd ") and "position x1" in r.stdout and "loop    period" in r.stdout
    assert "x1_m [mm]" in r.stdout and "e_m [um]" in r.stdout and "u_v [V]" in r.stdout
    m = re.search(r"every cycle of the last [\d.]+ s, (\d+) cycles", r.stdout)
    assert m and int(m.group(1)) > 500, r.stdout
    r = pressctl("watch", "--once", "--scope", "nosuch_m", "--socket", daemon.sock_path)
    assert r.returncode == 2 and "nosuch_m" in r.stderr
    r = pressctl("watch", "--hz", "50", "--socket", daemon.sock_path)
    assert r.returncode == 2 and "--hz" in r.stderr
