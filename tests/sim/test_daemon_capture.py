"""pressd's per-cycle capture, against real pressd processes (in-process simulated press, paper-II).

The RT child records every cycle into a shared-memory ring (``/dev/shm/pressd-<supervisor>-<rt>``); the
supervisor writes CSV captures from it around latched faults and on request. Every wait has a deadline; the
daemon's session is killed at teardown. No timing asserts (the VM is noisy): the cost per cycle is measured by
``benchmarks/bench_capture.py``.
"""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from presscontrol.record import read_csv
from test_daemon import Daemon, wait_for  # noqa: E402 - tests/sim is on sys.path (rootdir-relative, no package)

REPO = Path(__file__).resolve().parents[2]
PERIOD_S = 1e-3


@pytest.fixture
def daemon(tmp_path):
    d = Daemon(tmp_path)
    try:
        d.wait_up()
        wait_for(lambda: rings(d), 10, "the shared ring")
        yield d
    finally:
        d.stop()  # the orderly way first, so that the ring goes with it


def rings(d) -> list[str]:
    return glob.glob(f"/dev/shm/pressd-{d.proc.pid}-*")


def rt_pid(d) -> int:
    return int(rings(d)[0].rsplit("-", 1)[1]) if rings(d) else d.status()["rt_pid"]


def pressctl(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "presscontrol.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def loop_columns():
    """The columns the RT child's loop records (as pressctl run's file has them)."""
    import argparse
    import socket

    from presscontrol.service.rtchild import build

    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        args = argparse.Namespace(config=str(REPO / "config" / "press.yaml"), backend="inprocess",
                                  scenario=str(REPO / "config" / "scenarios" / "paper-II.yaml"), no_rt=True)
        _, loop, _, _ = build(args, b)
        return loop.columns
    finally:
        a.close()
        b.close()


def assert_contiguous(cols, data):
    t = data[:, cols.index("t_s")]
    period = data[:, cols.index("period_us")] * 1e-6
    dt = np.diff(t)
    assert np.all(dt > 0)
    # every cycle is there. The in-process press of pressd is lock-step and the loop runs in bus pacing on
    # it (its time is sample count x period, as on the HIL rig): t_s advances by exactly one period per row,
    # whatever the wall clock did (that is in period_us)
    assert np.allclose(dt, PERIOD_S, atol=2e-6), "rows missing from the capture"
    assert np.all(period > 0)


def test_on_demand_capture_writes_the_last_seconds(daemon, tmp_path):
    # let the ring hold more than we ask for: in cycles (a loaded machine misses slots: 2.5 s of wall time can
    # be fewer than 2000 cycles)
    wait_for(lambda: daemon.status()["cycle"] >= 2600, 30, "2600 cycles in the ring")
    out = daemon.record / "od.csv"   # --out: a new file in the record directory (its path, or its name)
    r = pressctl("capture", "--seconds", "2", "--out", str(out), "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out)
    cols, data = read_csv(out)
    assert cols == loop_columns()
    assert_contiguous(cols, data)
    t = data[:, cols.index("t_s")]
    assert t[-1] - t[0] >= 2.0 - 2 * PERIOD_S
    assert data.shape[0] >= 2000
    # the default place: the record directory, named by the time
    r = pressctl("capture", "--seconds", "0.5", "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stderr
    p = Path(r.stdout.strip())
    assert p.parent == daemon.record and p.name.startswith("capture-") and p.name.endswith("-ondemand.csv")
    ev = [e for e in daemon.events() if e["event"] == "capture_written"]
    assert {e["path"] for e in ev} == {str(out), str(p)}


@pytest.mark.parametrize("args, field", [
    (["--seconds", "0"], "'seconds'"),
    (["--seconds", "-1"], "'seconds'"),
    (["--seconds", "31"], "'seconds'"),          # longer than capture_ring_s (30 s)
    (["--out", "/no/such/dir/x.csv"], "'out'"),
    (["--out", "/tmp"], "'out'"),                # a directory
])
def test_bad_capture_requests_name_the_field(daemon, args, field):
    r = pressctl("capture", *args, "--socket", daemon.sock_path)
    assert r.returncode == 1
    assert field in r.stderr, r.stderr
    assert args[1] in r.stderr, r.stderr
    assert daemon.status()["state"] == "DISABLED"


def test_a_fault_writes_a_capture_around_the_latch(daemon):
    # more than capture_pre_s (2 s) of history, in cycles: 2.5 s of wall time held only 1.68 s of loop time on a
    # loaded machine (CI: "assert 1.676 - 0.0 >= 2.0 - 2 * 0.001")
    wait_for(lambda: daemon.status()["cycle"] >= 2600, 60, "2600 cycles in the ring")
    assert daemon.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": True})["ok"]
    ev = wait_for(lambda: [e for e in daemon.events() if e["event"] == "capture_written" and e["kind"] == "fault"],
                  15, "the fault capture")[0]
    # the loop's own range check latches first; the safety monitor's transducer fault (3-cycle filter) may
    # arrive in the same status record
    assert ev["faults"][0] == "MEASUREMENT_INVALID" and set(ev["faults"]) <= {"MEASUREMENT_INVALID", "P1_TRANSDUCER"}
    path = Path(ev["path"])
    assert path.parent == daemon.record and "MEASUREMENT_INVALID" in path.name
    cols, data = read_csv(path)
    assert cols == loop_columns()
    assert_contiguous(cols, data)
    t = data[:, cols.index("t_s")]
    bit = data[:, cols.index("fault_measurement_invalid")]
    i = int(np.flatnonzero(bit)[0])
    assert i > 0 and bit[i - 1] == 0 and np.all(bit[i:] == 1)   # 0 -> 1 inside the capture, once
    assert t[i] == pytest.approx(ev["trigger_t_s"])
    assert t[i] - t[0] >= 2.0 - 2 * PERIOD_S      # capture_pre_s before
    assert t[-1] - t[i] >= 0.5 - 2 * PERIOD_S     # capture_post_s after
    fl = [e for e in daemon.events() if e["event"] == "fault_latched"]
    assert fl and fl[0]["faults"][0] == "MEASUREMENT_INVALID"
    assert any("P1_TRANSDUCER" in e["faults"] for e in fl), fl   # the specific transducer fault is named too


def test_capture_keep_removes_the_oldest(tmp_path):
    cfg = tmp_path / "press.yaml"
    text = (REPO / "config" / "press.yaml").read_text()
    cfg.write_text(text + "\nservice:\n  capture_keep: 2\n  capture_ring_s: 5\n")
    import test_daemon as td

    old = td.CONFIG
    td.CONFIG = cfg
    try:
        d = Daemon(tmp_path)
    finally:
        td.CONFIG = old
    try:
        d.wait_up()
        time.sleep(0.5)
        paths = []
        for _ in range(4):
            r = pressctl("capture", "--seconds", "0.2", "--socket", d.sock_path)
            assert r.returncode == 0, r.stderr
            paths.append(r.stdout.strip())
            time.sleep(0.01)
        left = sorted(str(p) for p in d.record.glob("capture-*.csv"))
        assert left == sorted(paths[-2:])
        r = pressctl("capture", "--seconds", "6", "--socket", d.sock_path)
        assert r.returncode == 1 and "'seconds'" in r.stderr and "5 s" in r.stderr
    finally:
        if d.proc.poll() is None:
            d.proc.send_signal(signal.SIGTERM)
            d.proc.wait(timeout=10)
        d.kill()


def test_no_shared_memory_left_after_sigterm(daemon):
    names = rings(daemon)
    assert len(names) == 1
    daemon.proc.send_signal(signal.SIGTERM)
    assert daemon.proc.wait(timeout=15) == 0
    wait_for(lambda: not os.path.exists(names[0]), 5, f"{names[0]} removed")


def test_no_shared_memory_left_after_sigkill_of_the_supervisor(daemon):
    names = rings(daemon)
    child = rt_pid(daemon)
    os.kill(daemon.proc.pid, signal.SIGKILL)
    daemon.proc.wait(timeout=10)

    def child_gone():
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return True
        return False

    wait_for(child_gone, 15, "the RT child to exit")
    wait_for(lambda: not os.path.exists(names[0]), 5, f"{names[0]} removed")


def test_no_shared_memory_left_after_the_rt_child_is_killed(daemon):
    names = rings(daemon)
    os.kill(rt_pid(daemon), signal.SIGKILL)
    assert daemon.proc.wait(timeout=15) == 1  # the supervisor ends (systemd restarts the service)
    wait_for(lambda: not os.path.exists(names[0]), 10, f"{names[0]} removed")
