"""pressd against a hostile or clumsy operator (issue 9, "The operator socket" and the start-up errors), as
real processes on the in-process simulated press (paper-II). Each test is the regression test of one class
of defect found by an adversarial test of main (4155e01). Every wait has a deadline; the daemons' sessions
are killed at teardown. The only time bound asserted is the watchdog's (pings never more than 1 s apart,
systemd kills at 2 s): a requirement, with a margin far beyond the VM's stalls.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from test_daemon import CONFIG, REPO, SCENARIO, Daemon, enable, paced_config_text, wait_for  # noqa: E402 - tests/sim is on sys.path


def config_with(tmp_path: Path, service: str, name: str = "press.yaml") -> Path:
    p = tmp_path / name
    p.write_text(paced_config_text() + "\nservice:\n" + service)   # (the tests' press is the paced one)
    return p


@pytest.fixture
def daemon(tmp_path):
    d = Daemon(tmp_path)
    try:
        d.wait_up()
        yield d
    finally:
        stop(d)


def stop(d: Daemon) -> None:
    d.stop()


def pressd(*args, timeout=60, **kw):
    kw.setdefault("capture_output", True)
    return subprocess.run([sys.executable, "-m", "presscontrol.service.daemon", *args], text=True, timeout=timeout,
                          cwd=REPO, **kw)


def read_reply(conn, buf=b""):
    while b"\n" not in buf:
        d = conn.recv(65536)
        assert d, "pressd closed the connection"
        buf += d
    line, rest = buf.split(b"\n", 1)
    return json.loads(line), rest


# ------------------------------------------------------------------------------------------ one daemon per press
def test_a_second_daemon_on_the_same_socket_exits_and_leaves_the_first_alone(daemon, tmp_path):
    ino = os.stat(daemon.sock_path).st_ino
    r = pressd("--config", str(CONFIG), "--backend", "inprocess", "--scenario", str(SCENARIO), "--socket",
               daemon.sock_path, "--record-dir", str(tmp_path / "rec2"), "--no-rt", timeout=60)
    assert r.returncode == 2, r.stderr
    assert "another pressd" in r.stderr and str(daemon.proc.pid) in r.stderr and "Traceback" not in r.stderr
    assert os.stat(daemon.sock_path).st_ino == ino          # the first one's socket was not touched
    assert daemon.status()["state"] == "DISABLED"            # and it is still reachable
    assert os.path.exists(daemon.sock_path + ".lock")


@pytest.mark.parametrize("kind", ["file", "symlink", "live"])
def test_a_taken_socket_path_is_never_removed(tmp_path, kind):
    path = tmp_path / "taken.sock"
    other = None
    if kind == "file":
        path.write_text("precious")
    elif kind == "symlink":
        (tmp_path / "target").write_text("precious")
        path.symlink_to(tmp_path / "target")
    else:  # a live socket of some other program (no pressd lock)
        other = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        other.bind(str(path))
        other.listen(1)
    try:
        r = pressd("--config", str(CONFIG), "--backend", "inprocess", "--scenario", str(SCENARIO), "--socket",
                   str(path), "--no-rt")
        assert r.returncode == 2 and "not removed" in r.stderr and "Traceback" not in r.stderr, r.stderr
        st = os.lstat(path)
        if kind == "file":
            assert path.read_text() == "precious"
        elif kind == "symlink":
            assert stat.S_ISLNK(st.st_mode) and (tmp_path / "target").read_text() == "precious"
        else:
            assert stat.S_ISSOCK(st.st_mode)
            c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            c.connect(str(path))  # still the other program's
            c.close()
    finally:
        if other is not None:
            other.close()


def _answers(path) -> bool:
    c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        c.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        c.close()


def test_a_stale_socket_is_replaced(tmp_path):
    path = tmp_path / "pressd.sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))
    s.close()  # a socket file nobody answers on (a pressd killed outright)
    d = Daemon(tmp_path)
    try:
        wait_for(lambda: d.proc.poll() is not None or _answers(path), 30, "a new socket in place of the stale one")
        d.wait_up()
        assert d.status()["state"] == "DISABLED"
    finally:
        stop(d)
    assert not path.exists()  # its own socket is removed at the orderly exit


# ------------------------------------------------------------------------------------------ start-up errors
def _startup(tmp_path, *extra, config=None, **kw):
    args = ["--config", str(config or CONFIG), "--backend", "inprocess", "--scenario", str(SCENARIO), "--no-rt"]
    if "--socket" not in extra:
        args += ["--socket", str(tmp_path / "s.sock")]
    return pressd(*args, *extra, **kw)


def _one_line_error(r, *words):
    text = (r.stderr or "") + (r.stdout or "")
    assert r.returncode == 2, (r.returncode, text)
    assert "Traceback" not in text, text
    lines = [ln for ln in text.splitlines() if ln.startswith("pressd: error:")]
    assert len(lines) == 1, text
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_startup_socket_path_too_long(tmp_path):
    long_dir = tmp_path / ("d" * 100)
    long_dir.mkdir()
    r = _startup(tmp_path, "--socket", str(long_dir / "pressd.sock"))
    _one_line_error(r, "--socket", "at most 107")


def test_startup_record_dir_not_writable(tmp_path):
    (tmp_path / "afile").write_text("x")
    r = _startup(tmp_path, "--record-dir", str(tmp_path / "afile" / "rec"))
    _one_line_error(r, "--record-dir", "afile")
    r = _startup(tmp_path, "--record-dir", "/proc/self/pressd-rec")   # a read-only file system (procfs)
    _one_line_error(r, "--record-dir", "/proc/self/pressd-rec")


@pytest.mark.parametrize("key", ["socket_group", "control_group"])
def test_startup_unknown_group(tmp_path, key):
    cfg = config_with(tmp_path, f"  {key}: no-such-group-xyz\n")
    r = _startup(tmp_path, config=cfg)
    text = r.stderr + r.stdout
    assert r.returncode == 2 and "Traceback" not in text, text
    assert "no-such-group-xyz" in text and key in text, text


def test_startup_unwritable_stderr(tmp_path):
    with open("/dev/full", "w") as full:
        r = _startup(tmp_path, stderr=full, capture_output=False, stdout=subprocess.PIPE)
    assert r.returncode == 2 and "Traceback" not in r.stdout
    assert r.stdout.startswith("pressd: error:") and "stderr" in r.stdout, r.stdout
    r = _startup(tmp_path, capture_output=False, stdout=subprocess.PIPE, preexec_fn=lambda: os.close(2))
    assert r.returncode == 2 and "stderr" in r.stdout, r.stdout
    assert not (tmp_path / "s.sock").exists()


# ------------------------------------------------------------------------------------------ deadlines
def test_a_command_that_timed_out_never_runs_after_the_stall(daemon):
    st = enable(daemon)
    x0 = st["x1d_m"]
    rt = st["rt_pid"]
    os.kill(rt, signal.SIGSTOP)
    try:
        time.sleep(0.2)
        rep = daemon.request({"cmd": "start", "to_m": 0.06, "speed_mps": 0.05})
        assert rep["ok"] is False and "did not answer in time" in rep["error"] and "not carried out" in rep["error"]
        rep = daemon.request({"cmd": "jog", "velocity_mps": 0.01})
        assert rep["ok"] is False
    finally:
        os.kill(rt, signal.SIGCONT)
    wait_for(lambda: daemon.status()["rt_alive"], 10, "the RT loop to report again")
    time.sleep(1.0)
    st = daemon.status()
    # the in-process press follows the wall clock, so a stall of the RT child longer than
    # loop.overrun_fault_slots latches LOOP_OVERRUN (outputs safe): either way nothing the stall refused ran
    assert st["state"] in ("HOLDING", "FAULT"), st
    if st["state"] == "FAULT":
        assert st["faults"] == ["LOOP_OVERRUN"], st
    if st["state"] == "HOLDING":
        assert abs(st["x1d_m"] - x0) < 1e-9 and abs(st["x1_m"] - x0) < 3e-4, st
    else:  # the ram drifted under the held command through the stall (as on a press until the valve's timeout)
        assert abs(st["x1_m"] - x0) < 5e-3, st  # the refused start would have moved it 65 mm
    # the RT child refused them as expired (the late answers are logged, not sent to anyone)
    wait_for(lambda: sum(1 for e in daemon.events() if e["event"] == "late_ack") >= 1, 5, "late_ack events")
    assert not [e for e in daemon.events() if e["event"] == "late_ack_ok"]
    if st["state"] == "FAULT":
        assert daemon.request({"cmd": "reset"})["ok"]
        enable(daemon)
    assert daemon.request({"cmd": "start", "to_m": x0 - 0.002, "speed_mps": 0.01})["ok"]  # works again


# ------------------------------------------------------------------------------------------ jog deadman
def test_a_frozen_jog_client_cannot_restart_the_motion(daemon):
    st = enable(daemon)
    conn = daemon.connect()
    # a 0.5 s lease renewed every 0.05 s: a loaded machine holding this process back must not end it early
    rep = daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.5}, conn)
    assert rep["ok"] and rep["jog"] > 0
    for _ in range(5):
        time.sleep(0.05)
        assert daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.5, "renew": True}, conn)["ok"]
    time.sleep(1.2)  # the client froze: the lease ran out (HOLDING is waited for below)
    held = daemon.wait_state("HOLDING", timeout_s=5)
    rep = daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.2, "renew": True}, conn)
    assert rep["ok"] is False and "never restarts" in rep["error"], rep
    rep = daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.2, "renew": True}, conn)
    assert rep["ok"] is False and "'renew'" in rep["error"], rep   # the connection's jog is forgotten
    time.sleep(0.5)
    after = daemon.status()
    assert after["state"] == "HOLDING" and abs(after["x1d_m"] - held["x1d_m"]) < 1e-9
    assert st["x1_m"] - after["x1_m"] > 0.002  # (it did move while the lease was renewed)
    conn.close()


def test_only_the_jogging_connection_may_renew_or_end_its_jog(daemon):
    enable(daemon)
    owner, other = daemon.connect(), daemon.connect()
    assert daemon.request({"cmd": "jog", "velocity_mps": 0.005, "lease_s": 1.0}, owner)["ok"]
    daemon.wait_state("JOGGING", timeout_s=5)  # (the status record is up to status_every_cycles old)
    rep = daemon.request({"cmd": "jog", "velocity_mps": 0.02, "lease_s": 1.0, "renew": True}, other)
    assert rep["ok"] is False and "'renew'" in rep["error"]
    rep = daemon.request({"cmd": "jog_end"}, other)
    assert rep["ok"] is False and "only the connection that started" in rep["error"]
    rep = daemon.request({"cmd": "jog", "velocity_mps": 0.02, "lease_s": 1.0}, other)
    assert rep["ok"] is False and "busy" in rep["error"]
    assert daemon.status()["state"] == "JOGGING"
    assert daemon.request({"cmd": "jog", "velocity_mps": 0.005, "lease_s": 1.0, "renew": True}, owner)["ok"]
    assert daemon.request({"cmd": "stop"}, other)["ok"]          # stop always works, for anyone
    daemon.wait_state("HOLDING", timeout_s=5)
    assert daemon.request({"cmd": "jog", "velocity_mps": 0.005, "lease_s": 1.0}, owner)["ok"]
    assert daemon.request({"cmd": "jog_end"}, owner)["ok"]       # its owner ends it
    daemon.wait_state("HOLDING", timeout_s=5)
    owner.close()
    other.close()


# ------------------------------------------------------------------------------------------ access levels
def _as_user(uid, gid, sock_path, lines):
    """Send request lines as another user (a child that drops root); the replies, or the error."""
    code = ("import json, socket, sys\n"
            "s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM); s.settimeout(5); s.connect(sys.argv[1])\n"
            "f = s.makefile('rwb')\n"
            "for line in sys.argv[2:]:\n"
            "    try:\n"
            "        f.write(line.encode() + b'\\n'); f.flush()\n"
            "    except BrokenPipeError:\n"
            "        pass  # refused at connect: the daemon's one line is still there to read\n"
            "    print(f.readline().decode().strip(), flush=True)\n")

    def drop():
        os.setgroups([])
        os.setgid(gid)
        os.setuid(uid)

    r = subprocess.run(["/usr/bin/python3", "-c", code, sock_path, *lines], capture_output=True, text=True,
                       timeout=20, preexec_fn=drop, cwd="/")
    return [json.loads(ln) for ln in r.stdout.splitlines() if ln.strip()], r.stderr


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to act as other users")
def test_read_and_control_access_are_checked_by_the_daemon(tmp_path):
    import grp

    try:
        nogroup = grp.getgrnam("nogroup").gr_gid
    except KeyError:
        pytest.skip("no group 'nogroup'")
    import shutil
    import tempfile

    sock_dir = Path(tempfile.mkdtemp(prefix="pressd-access-", dir="/tmp"))  # (pytest's tmp dirs are 0700)
    os.chmod(sock_dir, 0o755)
    cfg = config_with(tmp_path, "  socket_group: nogroup\n  control_group: ''\n")
    d = Daemon(tmp_path, config=cfg, sock_path=sock_dir / "pressd.sock")
    try:
        d.wait_up()
        st = os.stat(d.sock_path)
        assert st.st_gid == nogroup and stat.S_IMODE(st.st_mode) == 0o660
        # a member of socket_group reads the status, but may not command
        reps, err = _as_user(65534, nogroup, d.sock_path, ['{"cmd": "status"}', '{"cmd": "enable"}',
                                                             '{"cmd": "capture"}', '{"cmd": "stop"}'])
        assert len(reps) == 4, err
        assert reps[0]["ok"] and reps[0]["state"] == "DISABLED"
        for rep in reps[1:]:
            assert rep["ok"] is False and "control access" in rep["error"] and "field 'cmd'" in rep["error"], rep
        assert d.status()["state"] == "DISABLED"
        # the file mode is not the only check: with the socket opened to everyone, a stranger is still refused
        os.chmod(d.sock_path, 0o666)
        reps, err = _as_user(4242, 4242, d.sock_path, ['{"cmd": "status"}'])
        assert len(reps) == 1 and reps[0]["ok"] is False and "access denied" in reps[0]["error"], (reps, err)
        assert any(e["event"] == "connection_refused" and e["peer_uid"] == 4242 for e in d.events())
    finally:
        stop(d)
        shutil.rmtree(sock_dir, ignore_errors=True)


# ------------------------------------------------------------------------------------------ signals, crash
def test_sighup_and_sigusr1_do_not_kill_and_sigquit_stops_safely(daemon):
    enable(daemon)
    rt = daemon.status()["rt_pid"]
    daemon.proc.send_signal(signal.SIGHUP)
    daemon.proc.send_signal(signal.SIGUSR1)
    os.kill(rt, signal.SIGHUP)          # the whole session hangs up: the RT child must survive it too
    os.kill(rt, signal.SIGUSR1)
    wait_for(lambda: {"sighup", "report"} <= {e["event"] for e in daemon.events()}, 5, "sighup and report events")
    st = daemon.status()
    assert st["state"] == "HOLDING" and st["rt_pid"] == rt and st["rt_alive"]
    daemon.proc.send_signal(signal.SIGQUIT)
    assert daemon.proc.wait(timeout=15) == 0, daemon.stderr_text()
    ex = [e for e in daemon.events() if e["event"] == "rt_exited"]
    assert ex and ex[-1]["bye"]["last_u_v"] == 0.0 and ex[-1]["bye"]["last_holding_valve_open"] is False
    assert [e for e in daemon.events() if e["event"] == "exit"][-1]["code"] == 0
    assert not os.path.exists(daemon.sock_path)


def test_sigquit_to_the_rt_child_stops_it_safely(daemon):
    enable(daemon)
    os.kill(daemon.status()["rt_pid"], signal.SIGQUIT)
    assert daemon.proc.wait(timeout=15) == 1   # the child ended by itself: the supervisor exits non-zero
    died = [e for e in daemon.events() if e["event"] == "rt_died"]
    assert died and died[-1]["bye"]["last_u_v"] == 0.0 and died[-1]["bye"]["last_holding_valve_open"] is False


def test_after_a_supervisor_crash_the_event_log_does_not_say_exit_0(tmp_path):
    code = (
        "import sys, time\n"
        "from presscontrol.service import supervisor as S\n"
        "orig = S.Supervisor._tick\n"
        "def tick(self):\n"
        "    orig(self)\n"
        "    if self.ready and self.status and self.status['state'] == 'HOLDING':\n"
        "        raise RuntimeError('injected supervisor bug')\n"
        "S.Supervisor._tick = tick\n"
        "from presscontrol.service.daemon import main\n"
        "sys.exit(main(sys.argv[1:]))\n")
    rec = tmp_path / "rec"
    p = subprocess.Popen([sys.executable, "-c", code, "--config", str(CONFIG), "--backend", "inprocess", "--scenario",
                          str(SCENARIO), "--socket", str(tmp_path / "c.sock"), "--record-dir", str(rec), "--no-rt"],
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for(lambda: os.path.exists(tmp_path / "c.sock"), 30, "the socket")
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        c.settimeout(5)
        c.connect(str(tmp_path / "c.sock"))
        wait_for(lambda: (c.sendall(b'{"cmd": "status"}\n'), read_reply(c)[0])[1].get("state") == "DISABLED", 30, "DISABLED")
        c.sendall(b'{"cmd": "enable"}\n')
        _, err = p.communicate(timeout=30)
        c.close()
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 1, err
    from presscontrol.service.eventlog import read_events

    ev = read_events(rec / "events.jsonl")
    names = [e["event"] for e in ev]
    assert "crash" in names and "injected supervisor bug" in ev[names.index("crash")]["traceback"]
    assert ev[-1]["event"] == "exit" and ev[-1]["code"] == 1
    ex = [e for e in ev if e["event"] == "rt_exited"]
    # the RT child was stopped the orderly way: safe outputs
    assert ex and ex[-1]["bye"]["last_u_v"] == 0.0 and ex[-1]["bye"]["last_holding_valve_open"] is False, ev[-4:]
    assert '"event": "crash"' in err


# ------------------------------------------------------------------------------------------ lines and floods
def test_a_10_mb_line_gets_one_bounded_error_and_the_connection_goes_on(daemon):
    conn = daemon.connect()
    conn.settimeout(10)
    chunk = b"x" * (1 << 20)
    for _ in range(10):
        conn.sendall(chunk)
    conn.sendall(b"\n" + b'{"cmd": "status", "id": 7}\n')
    rep, rest = read_reply(conn)
    assert rep["ok"] is False and "request line" in rep["error"] and "longer than" in rep["error"]
    assert len(json.dumps(rep)) < 600
    rep, rest = read_reply(conn, rest)
    assert rep["ok"] and rep.get("id") == 7 and rep["state"] == "DISABLED"   # one error only, then the next line
    conn.close()
    bad = [e for e in daemon.events() if e["event"] == "bad_request"]
    assert len(bad) == 1 and len(bad[0]["line"]) <= 120 and bad[0]["line_bytes"] > 65536


def test_bad_request_logging_is_rate_limited(daemon):
    conn = daemon.connect()
    size0 = (daemon.record / "events.jsonl").stat().st_size
    err0 = len(daemon.stderr_text())
    batch = b"".join(b'{"cmd": "fly", "x": "' + b"y" * 2000 + b'"}\n' for _ in range(100))
    replies = 0
    t_end = time.monotonic() + 2.0
    while time.monotonic() < t_end:
        conn.sendall(batch)
        want = replies + 100
        while replies < want:
            d = conn.recv(1 << 20)
            assert d
            replies += d.count(b"\n")
    conn.close()
    time.sleep(0.3)
    grown_events = (daemon.record / "events.jsonl").stat().st_size - size0
    grown_journal = len(daemon.stderr_text()) - err0
    assert replies >= 500
    # at most log_rate_per_s (20/s, bursts of 40) records of a few hundred bytes each, whatever was sent
    assert grown_events < 200_000 and grown_journal < 200_000, (grown_events, grown_journal)


FLOOD = r'''
import os, socket, sys, time
path, seconds = sys.argv[1], float(sys.argv[2])
conns = []
for i in range(100):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(path)
    s.setblocking(False)
    conns.append(s)
idle = []
for i in range(150):   # idle connections beyond max_clients
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(path)
    except OSError:
        s.close()
        continue
    idle.append(s)
payloads = [b'{"cmd": "status"}\n' * 400, b"z" * 70000, b"\xff\xfe" * 1000 + b"\n",
            b'{"cmd": "status", "id": ' + b"9" * 5000 + b"}\n", b"[" * 5000 + b"\n"]
sent = 0
t_end = time.monotonic() + seconds
while time.monotonic() < t_end:       # never reads a reply
    for i, s in enumerate(conns):
        try:
            sent += s.send(payloads[i % len(payloads)])
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            pass
    time.sleep(0.001)
print(sent)
'''


def test_watchdog_pings_go_on_while_100_clients_flood_the_socket(daemon):
    stamps: list[float] = []
    stop_ev = threading.Event()
    daemon.notify.settimeout(0.05)

    def listen():
        while not stop_ev.is_set():
            try:
                m = daemon.notify.recv(4096).decode()
            except (socket.timeout, BlockingIOError):
                continue
            except OSError:
                return
            for line in m.split("\n"):
                if line == "WATCHDOG=1":
                    stamps.append(time.monotonic())

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    try:
        wait_for(lambda: len(stamps) >= 3, 10, "watchdog pings before the flood")
        t0 = time.monotonic()
        flood = subprocess.Popen([sys.executable, "-c", FLOOD, daemon.sock_path, "6"], stdout=subprocess.PIPE, text=True)
        time.sleep(1.5)
        # legitimate pressctl calls in the middle of the flood get through
        oks = 0
        for _ in range(3):
            r = subprocess.run([sys.executable, "-m", "presscontrol.cli", "status", "--json", "--socket", daemon.sock_path],
                               capture_output=True, text=True, timeout=30, cwd=REPO)
            oks += r.returncode == 0 and json.loads(r.stdout)["state"] == "DISABLED"
        out, _ = flood.communicate(timeout=60)
        t1 = time.monotonic()
        time.sleep(0.5)
    finally:
        stop_ev.set()
        th.join(timeout=5)
    during = [t for t in stamps if t0 - 0.5 <= t <= t1 + 0.5]
    gaps = [b - a for a, b in zip(during, during[1:])]
    print(f"flood: {out.strip()} bytes sent; {len(during)} pings, largest gap {max(gaps or [0]):.3f} s")
    assert int(out.strip()) > 200_000, out   # the flood did send (bytes; then pressd stopped reading them)
    assert len(during) >= (t1 - t0) / 0.4, (len(during), t1 - t0)
    assert max(gaps) < 1.0, f"watchdog gap {max(gaps):.3f} s during the flood"
    assert oks == 3
    daemon.conn.close()  # (the test's own idle connection was closed to make room during the flood)
    daemon.conn = None
    assert daemon.proc.poll() is None and daemon.status()["rt_alive"]
    assert "Traceback" not in daemon.stderr_text()
    print(f"watchdog during a 100-client flood: {len(during)} pings, largest gap {max(gaps):.3f} s")


def test_running_out_of_file_descriptors_does_not_crash_it(tmp_path):
    cfg = config_with(tmp_path, "  max_clients: 1000\n")

    def low_fd_limit():
        resource.setrlimit(resource.RLIMIT_NOFILE, (64, 64))

    d = Daemon(tmp_path, config=cfg, preexec_fn=low_fd_limit)
    conns = []
    try:
        d.wait_up()
        for _ in range(200):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.settimeout(2)
            try:
                s.connect(d.sock_path)
                conns.append(s)
            except OSError:
                s.close()
        time.sleep(0.5)
        assert d.proc.poll() is None, d.stderr_text()
        wait_for(lambda: any(e["event"] == "accept_failed" for e in d.events()), 10, "accept_failed (EMFILE)")
        for s in conns:
            s.close()
        conns = []
        wait_for(lambda: d.status()["state"] == "DISABLED", 10, "status again")
        assert "Traceback" not in d.stderr_text()
    finally:
        for s in conns:
            s.close()
        stop(d)


def test_connection_limit_makes_room_by_closing_the_longest_idle(tmp_path):
    cfg = config_with(tmp_path, "  max_clients: 4\n")
    d = Daemon(tmp_path, config=cfg)
    try:
        d.wait_up()
        if d.conn is not None:
            d.conn.close()
            d.conn = None
        idle = []
        for _ in range(6):
            s = d.connect()
            idle.append(s)
            time.sleep(0.05)
        s = d.connect()
        assert d.request({"cmd": "status"}, s)["ok"]   # the newest connection is served
        assert any(e["event"] == "connection_evicted" for e in d.events())
        rep, _ = read_reply(idle[0])                   # the oldest idle one was told why, and closed
        assert rep["ok"] is False and "too many connections" in rep["error"]
        s.close()
        for c in idle:
            c.close()
    finally:
        stop(d)


def test_a_client_that_never_reads_is_closed_and_stops_being_read(tmp_path):
    cfg = config_with(tmp_path, "  client_timeout_s: 0.5\n  client_buffer_bytes: 65536\n")
    d = Daemon(tmp_path, config=cfg)
    try:
        d.wait_up()
        hog = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        hog.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        hog.connect(d.sock_path)
        hog.setblocking(False)
        sent = 0
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:   # status requests, never a reply read
            try:
                sent += hog.send(b'{"cmd": "status"}\n' * 200)
            except BlockingIOError:
                time.sleep(0.01)       # pressd stopped reading: its replies do not fit
            except OSError:
                break                  # closed by pressd
        assert sent < 20_000_000       # not an unbounded sink
        wait_for(lambda: any(e["event"] == "client_stalled" for e in d.events()), 10, "the stalled client closed")
        assert d.status()["state"] == "DISABLED"       # others are served all along
        hog.close()
    finally:
        stop(d)


def test_the_listen_backlog_takes_a_burst_of_connections(daemon):
    """While the supervisor cannot accept (stopped), 300 connection attempts are queued by the kernel, not
    refused (a backlog of 16 refused pressctl calls in a flood)."""
    socks, refused = [], 0
    os.kill(daemon.proc.pid, signal.SIGSTOP)
    try:
        for _ in range(300):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.setblocking(False)
            try:
                s.connect(daemon.sock_path)
            except BlockingIOError:
                refused += 1           # EAGAIN: the backlog is full
            socks.append(s)
    finally:
        os.kill(daemon.proc.pid, signal.SIGCONT)
    for s in socks:
        s.close()
    assert refused == 0
    # the burst may have evicted the test's own idle connection (max_clients: the longest-idle goes first)
    daemon.conn.close()
    daemon.conn = None
    wait_for(lambda: daemon.status()["rt_alive"], 10, "the daemon serving again")


def test_with_the_wall_clock_press_a_long_stall_latches_loop_overrun(tmp_path):
    """--plant-clock wall (pressd's default): the simulated press moves on while the RT child is stopped, as a
    real one does, and a stall longer than loop.overrun_fault_slots latches LOOP_OVERRUN: outputs safe."""
    d = Daemon(tmp_path, plant_clock="wall")
    try:
        d.wait_up()
        enable(d)
        rt = d.status()["rt_pid"]
        os.kill(rt, signal.SIGSTOP)
        time.sleep(0.4)                                    # 400 slots at 1 kHz (the limit is 100)
        os.kill(rt, signal.SIGCONT)
        st = d.wait_state("FAULT", 10)
        assert "LOOP_OVERRUN" in st["faults"] and st["u_v"] == 0.0 and st["holding_valve_open"] is False, st
    finally:
        stop(d)
