"""pressd as real processes against the in-process simulated press (paper-II scenario).

Each test starts ``pressd --backend inprocess --scenario config/scenarios/paper-II.yaml --socket <tmp>
--no-rt`` as a subprocess in its own session (killed at teardown), with NOTIFY_SOCKET pointing at a datagram
socket the test owns and WATCHDOG_USEC set, and talks to it over its socket (and through ``pressctl``).
Timing bounds are generous and every wait polls with a deadline: the VM is noisy.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "press.yaml"
SCENARIO = REPO / "config" / "scenarios" / "paper-II.yaml"
WATCHDOG_USEC = 400_000  # pings every 0.2 s
# The tests' press (--plant-clock paced) is lock-step: it waits through a stall of this machine, as the HIL
# rig's does. At the shipped loop.overrun_fault_slots (100 at 1 kHz) a 0.1 s stall of the loaded test machine
# latched LOOP_OVERRUN in tests that are about something else (seen: FAULT after a refused capture request,
# while DISABLED). The overrun policy is tested with the wall-clock press and the shipped setting
# (test_daemon_hardening) and in tests/sim/test_stall.py; with the paced press only a 1 s stall latches.
PACED_OVERRUN_FAULT_SLOTS = 1000


def paced_config_text(text: str | None = None) -> str:
    """config/press.yaml's text (or ``text``) with loop.overrun_fault_slots set to PACED_OVERRUN_FAULT_SLOTS."""
    import re

    text = CONFIG.read_text() if text is None else text
    out, n = re.subn(r"(?m)^(\s+overrun_fault_slots:\s*)\d+", rf"\g<1>{PACED_OVERRUN_FAULT_SLOTS}", text)
    assert n == 1, "config/press.yaml: no (or more than one) loop.overrun_fault_slots line to change"
    return out


def wait_for(pred, timeout_s, what, poll_s=0.02):
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = pred()
        if last:
            return last
        time.sleep(poll_s)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what} (last: {last!r})")


class Daemon:
    def __init__(self, tmp_path: Path, extra_env=None, config=None, sock_path=None, preexec_fn=None, name="pressd",
                 scenario=None, plant_clock="paced"):
        self.dir = tmp_path
        self.sock_path = str(sock_path or tmp_path / "pressd.sock")
        self.name = name
        self.notify_path = str(tmp_path / f"{name}-notify.sock")
        self.record = tmp_path / "rec"
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.notify.bind(self.notify_path)
        self.notify.setblocking(False)
        self.messages: list[tuple[float, str]] = []
        env = dict(os.environ, NOTIFY_SOCKET=self.notify_path, WATCHDOG_USEC=str(WATCHDOG_USEC), PYTHONUNBUFFERED="1")
        env.pop("WATCHDOG_PID", None)
        env.update(extra_env or {})
        if config is None and plant_clock == "paced":
            config = tmp_path / f"{name}-press.yaml"
            config.write_text(paced_config_text())
        self.stderr = open(tmp_path / f"{name}.stderr", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "presscontrol.service.daemon", "--config", str(config or CONFIG), "--backend", "inprocess",
             "--scenario", str(scenario or SCENARIO), "--socket", self.sock_path, "--record-dir", str(self.record), "--no-rt",
             "--plant-clock", plant_clock],
            env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=self.stderr, start_new_session=True,
            preexec_fn=preexec_fn)
        self.conn = None

    # ---- notify socket
    def pump(self) -> list[str]:
        while True:
            try:
                m = self.notify.recv(4096).decode()
            except BlockingIOError:
                break
            for line in m.split("\n"):
                self.messages.append((time.monotonic(), line))
        return [m for _, m in self.messages]

    def count(self, line: str, since: float = 0.0) -> int:
        self.pump()
        return sum(1 for t, m in self.messages if m == line and t >= since)

    # ---- operator socket
    def connect(self):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(5.0)
        s.connect(self.sock_path)
        return s

    def request(self, req, conn=None) -> dict:
        raw = req if isinstance(req, (bytes, str)) else json.dumps(req)
        if isinstance(raw, str):
            raw = raw.encode()
        own = conn is None
        if own:
            if self.conn is None:
                self.conn = self.connect()
            conn = self.conn
        conn.sendall(raw + b"\n")
        buf = b""
        while b"\n" not in buf:
            d = conn.recv(65536)
            assert d, "pressd closed the connection"
            buf += d
        return json.loads(buf.split(b"\n", 1)[0])

    def status(self) -> dict:
        return self.request({"cmd": "status"})

    def wait_state(self, state, timeout_s=10.0):
        return wait_for(lambda: (lambda s: s if s.get("state") == state else None)(self.status()), timeout_s,
                        f"state {state}")

    def wait_up(self, timeout_s=30.0):
        wait_for(lambda: os.path.exists(self.sock_path) or self.proc.poll() is not None, timeout_s, "the socket")
        assert self.proc.poll() is None, self.stderr_text()
        return self.wait_state("DISABLED", timeout_s)

    def stderr_text(self) -> str:
        self.stderr.flush()
        return (self.dir / f"{self.name}.stderr").read_text(errors="replace")

    def events(self) -> list[dict]:
        p = self.record / "events.jsonl"
        if not p.exists():
            return []
        out = []
        for line in p.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out

    def stop(self):
        """The orderly way first (SIGTERM: the ring and the socket go with it), then :meth:`kill`."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        self.kill()
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def kill(self):
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(timeout=10)
        self.notify.close()
        self.stderr.close()


@pytest.fixture
def daemon(tmp_path):
    d = Daemon(tmp_path)
    try:
        d.wait_up()
        yield d
    finally:
        d.kill()
        # the RT child is in the same session: make sure nothing is left (it exits on its own; this is teardown)
        try:
            os.killpg(d.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def pressctl(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "presscontrol.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)


def enable(d):
    assert d.request({"cmd": "enable"})["ok"]
    return d.wait_state("HOLDING")


# ------------------------------------------------------------------------------------------ tests
def test_comes_up_disabled_with_valve_at_null(daemon):
    st = daemon.status()
    assert st["state"] == "DISABLED" and st["faults"] == []
    assert st["u_v"] == 0.0 and st["holding_valve_open"] is False and st["enabled"] is False
    assert 0.0 < st["x1_m"] < 0.21 and st["cycle"] > 0
    wait_for(lambda: "READY=1" in daemon.pump(), 10, "READY=1")
    r = pressctl("status", "--socket", daemon.sock_path)
    assert r.returncode == 0 and "DISABLED" in r.stdout and "0.0000 V" in r.stdout, r.stdout + r.stderr
    r = pressctl("status", "--json", "--socket", daemon.sock_path)
    assert json.loads(r.stdout)["state"] == "DISABLED"


def test_enable_is_bumpless_and_holds(daemon):
    before = daemon.status()
    assert daemon.request({"cmd": "enable"})["ok"]
    seen = []
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and len(seen) < 15:
        st = daemon.status()
        if st["state"] == "HOLDING":
            seen.append(st)
        time.sleep(0.005)
    assert seen, "never HOLDING"
    # the first reports after the enable (u was 0 V before): no jump
    assert max(abs(s["u_v"]) for s in seen[:5]) < 0.05, [s["u_v"] for s in seen[:5]]
    assert abs(seen[0]["x1d_m"] - before["x1_m"]) < 5e-4
    assert seen[-1]["holding_valve_open"] is True
    time.sleep(1.0)
    st = daemon.status()
    assert st["state"] == "HOLDING" and abs(st["x1_m"] - seen[0]["x1d_m"]) < 5e-4


def test_move_reaches_target(daemon):
    enable(daemon)
    r = pressctl("start", "--to", "100", "--speed", "25", "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stdout + r.stderr
    st = daemon.wait_state("HOLDING", timeout_s=15)
    assert abs(st["target_m"] - 0.100) < 1e-9
    wait_for(lambda: abs(daemon.status()["x1_m"] - 0.100) < 3e-4, 10, "x1 within 0.3 mm of 100 mm")
    ev = [e for e in daemon.events() if e["event"] == "command" and e["cmd"] == "start"]
    assert ev and ev[-1]["ok"] and ev[-1]["peer_pid"] > 0 and "peer_uid" in ev[-1]


def test_stop_during_move_is_controlled(daemon):
    enable(daemon)
    x0 = daemon.status()["x1_m"]
    assert daemon.request({"cmd": "start", "to_m": 0.02, "speed_mps": 0.05})["ok"]
    wait_for(lambda: daemon.status()["state"] == "MOVING" and daemon.status()["x1_m"] < x0 - 0.01, 10, "moving")
    assert daemon.request({"cmd": "stop"})["ok"]
    st = daemon.wait_state("HOLDING", timeout_s=10)
    assert 0.03 < st["x1_m"] < x0 - 0.01  # stopped well before the target


def test_jog_lease_expiry_stops_the_motion(daemon):
    enable(daemon)
    x0 = daemon.status()["x1_m"]
    conn = daemon.connect()
    # a 0.5 s lease renewed every 0.05 s (the CLI renews every lease/3): a loaded machine may hold this test
    # process back a few hundred ms between two renewals, which must not end the jog before the test stops
    # renewing (0.2 s left too little)
    assert daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.5}, conn)["ok"]
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:  # renew like the CLI does
        time.sleep(0.05)
        assert daemon.request({"cmd": "jog", "velocity_mps": -0.01, "lease_s": 0.5, "renew": True}, conn)["ok"]
    assert daemon.status()["state"] == "JOGGING"
    # stop renewing but keep the connection open: the lease alone must end the jog
    st = daemon.wait_state("HOLDING", timeout_s=5)
    x_stop = st["x1_m"]
    assert x_stop < x0 - 0.003  # it did move
    time.sleep(0.5)
    assert abs(daemon.status()["x1_m"] - x_stop) < 3e-4  # and it stays
    conn.close()


def test_jog_ends_when_the_cli_is_interrupted(daemon):
    enable(daemon)
    # --lease 1 (renewed every 0.33 s): the shipped 0.2 s lease ends the jog if the CLI process is held back
    # 0.2 s on a loaded machine, before the SIGINT this test is about
    p = subprocess.Popen([sys.executable, "-m", "presscontrol.cli", "jog", "--velocity", "-8", "--lease", "1",
                          "--socket", daemon.sock_path],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        daemon.wait_state("JOGGING", timeout_s=15)
        time.sleep(0.5)
        assert daemon.status()["state"] == "JOGGING"
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0, err
        daemon.wait_state("HOLDING", timeout_s=5)
        # ended by the CLI's jog_end (not by its lease running out)
        assert [e for e in daemon.events() if e["event"] == "command" and e["cmd"] == "jog_end" and e["ok"]]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_incremental_jog(daemon):
    enable(daemon)
    x0 = daemon.status()["x1d_m"]
    r = pressctl("jog", "--velocity", "10", "--distance", "4", "--socket", daemon.sock_path)
    assert r.returncode == 0, r.stderr
    wait_for(lambda: daemon.status()["state"] == "HOLDING" and abs(daemon.status()["x1_m"] - (x0 + 0.004)) < 3e-4,
             10, "4 mm further down")


@pytest.mark.parametrize("line, field", [
    (b"this is not json", "JSON"),
    (b'{"cmd": "fly"}', "'cmd'"),
    (b'{"cmd": "start", "to_m": 0.1}', "'speed_mps'"),
    (b'{"cmd": "start", "to_m": 0.1, "speed_mps": "fast"}', "'speed_mps'"),
    (b'{"cmd": "start", "to_m": 0.5, "speed_mps": 0.01}', "'to_m'"),
    (b'{"cmd": "jog", "velocity_mps": 0.01, "extra": 1}', "'extra'"),
    (b'{"cmd": "enable", "now": true}', "'now'"),
])
def test_bad_messages_leave_the_state_unchanged(daemon, line, field):
    enable(daemon)
    before = daemon.status()
    rep = daemon.request(line)
    assert rep["ok"] is False and field in rep["error"], rep
    after = daemon.status()
    assert after["state"] == before["state"] == "HOLDING"
    assert abs(after["x1d_m"] - before["x1d_m"]) < 1e-9
    # the connection still works
    assert daemon.request({"cmd": "status", "id": 5})["id"] == 5


def test_exit_codes_of_pressctl(daemon, tmp_path):
    r = pressctl("start", "--to", "100", "--speed", "10", "--socket", daemon.sock_path)
    assert r.returncode == 1 and "not enabled" in r.stderr
    r = pressctl("start", "--to", "500", "--speed", "10", "--socket", daemon.sock_path)
    assert r.returncode == 1 and "to_m" in r.stderr
    r = pressctl("start", "--to", "abc", "--speed", "10", "--socket", daemon.sock_path)
    assert r.returncode == 2
    missing = str(tmp_path / "nobody.sock")
    r = pressctl("status", "--socket", missing)
    assert r.returncode == 3 and missing in r.stderr


def test_reset_refused_while_the_cause_persists(daemon):
    enable(daemon)
    assert daemon.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": True})["ok"]
    st = daemon.wait_state("FAULT")
    assert "MEASUREMENT_INVALID" in st["faults"]
    wait_for(lambda: daemon.status()["u_v"] == 0.0 and not daemon.status()["holding_valve_open"], 5, "safe outputs")
    rep = daemon.request({"cmd": "reset"})
    assert rep["ok"] is False and "still present" in rep["error"] and "MEASUREMENT_INVALID" in rep["error"]
    r = pressctl("reset", "--socket", daemon.sock_path)
    assert r.returncode == 1
    assert daemon.request({"cmd": "enable"})["ok"] is False
    assert daemon.status()["state"] == "FAULT"
    assert daemon.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": False})["ok"]
    wait_for(lambda: daemon.request({"cmd": "reset"})["ok"], 5, "reset accepted once the cause is gone")
    st = daemon.wait_state("DISABLED")
    assert st["faults"] == [] and st["u_v"] == 0.0
    ev = [e["event"] for e in daemon.events()]
    assert "fault_latched" in ev and "faults_cleared" in ev


def test_sigterm_sends_stopping_and_leaves_null(daemon):
    enable(daemon)
    daemon.proc.send_signal(signal.SIGTERM)
    assert daemon.proc.wait(timeout=15) == 0, daemon.stderr_text()
    wait_for(lambda: "STOPPING=1" in daemon.pump(), 5, "STOPPING=1")
    ev = daemon.events()
    ex = [e for e in ev if e["event"] == "rt_exited"]
    assert ex, ev[-3:]
    bye = ex[-1]["bye"]
    assert bye["last_u_v"] == 0.0 and bye["last_holding_valve_open"] is False
    assert not os.path.exists(daemon.sock_path)


def test_supervisor_sigkill_makes_the_rt_child_go_safe(daemon):
    enable(daemon)
    rt_pid = daemon.status()["rt_pid"]
    os.kill(daemon.proc.pid, signal.SIGKILL)
    daemon.proc.wait(timeout=10)

    def gone():
        try:
            with open(f"/proc/{rt_pid}/stat") as f:
                return f.read().split(")")[-1].split()[0] in ("Z", "X")
        except FileNotFoundError:
            return True
    wait_for(gone, 10, "the RT child to exit")
    text = wait_for(lambda: (lambda t: t if "supervisor_lost" in t else None)(daemon.stderr_text()), 5,
                    "the RT child's supervisor_lost report")
    rec = json.loads([line for line in text.splitlines() if "supervisor_lost" in line][-1])
    assert rec["last_u_v"] == 0.0 and rec["last_holding_valve_open"] is False


def test_rt_child_death_ends_the_supervisor_nonzero(daemon):
    rt_pid = daemon.status()["rt_pid"]
    os.kill(rt_pid, signal.SIGKILL)
    assert daemon.proc.wait(timeout=15) != 0
    assert any(e["event"] == "rt_died" for e in daemon.events())


def test_watchdog_pings_only_while_the_loop_runs(daemon):
    wait_for(lambda: daemon.count("WATCHDOG=1") >= 3, 10, "watchdog pings")
    rt_pid = daemon.status()["rt_pid"]
    os.kill(rt_pid, signal.SIGSTOP)
    try:
        time.sleep(1.5)  # stall_timeout_s (0.5 s) + margin
        daemon.pump()  # what was sent before now is stamped before t0
        t0 = time.monotonic()
        time.sleep(1.5)
        assert daemon.count("WATCHDOG=1", since=t0) == 0, "pings went on while the RT loop was stopped"
        st = daemon.status()
        assert st["rt_alive"] is False
    finally:
        os.kill(rt_pid, signal.SIGCONT)
    daemon.pump()
    t1 = time.monotonic()
    wait_for(lambda: daemon.count("WATCHDOG=1", since=t1) >= 2, 10, "pings to resume")
