"""pressd's pieces without processes: the request validation, the online jerk-limited profile, sd_notify,
and the RT state machine (RtService as a loop monitor) stepped cycle by cycle on the in-process press."""

from __future__ import annotations

import argparse
import math
import os
import socket
from pathlib import Path

import pytest

from presscontrol.service import protocol as P
from presscontrol.service.motion import VelocityProfile
from presscontrol.service.sdnotify import Notifier, watchdog_interval_s

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config" / "press.yaml"
SCENARIO = REPO / "config" / "scenarios" / "paper-II.yaml"


def limits():
    return P.Limits(0.005, 0.205, 0.1, 0.02, 0.2, 1.0, 0.21, sim_faults=("p1_wire_break", "x1_frozen"))


# ------------------------------------------------------------------------------------------ protocol
@pytest.mark.parametrize(
    "line, words",
    [
        (b"garbage", ["not a JSON line"]),
        (b"[1, 2]", ["JSON object"]),
        (b"\xff\xfe", ["not a JSON line"]),
        (b'{"to_m": 1}', ["missing field 'cmd'"]),
        (b'{"cmd": "launch"}', ["'cmd'", "launch"]),
        (b'{"cmd": 7}', ["'cmd'", "7"]),
        (b'{"cmd": "start", "to_m": 0.1}', ["missing field 'speed_mps'"]),
        (b'{"cmd": "start", "to_m": "0.1", "speed_mps": 0.01}', ["'to_m'", '"0.1"']),
        (b'{"cmd": "start", "to_m": true, "speed_mps": 0.01}', ["'to_m'", "true"]),
        (b'{"cmd": "start", "to_m": 0.1, "speed_mps": 0.01, "force": 3}', ["'force'"]),
        (b'{"cmd": "start", "to_m": 0.3, "speed_mps": 0.01}', ["'to_m'", "0.3", "soft limits"]),
        (b'{"cmd": "start", "to_m": 0.001, "speed_mps": 0.01}', ["'to_m'", "0.001"]),
        (b'{"cmd": "start", "to_m": 0.1, "speed_mps": 5}', ["'speed_mps'", "5"]),
        (b'{"cmd": "start", "to_m": 0.1, "speed_mps": -0.01}', ["'speed_mps'", "-0.01"]),
        (b'{"cmd": "start", "to_m": NaN, "speed_mps": 0.01}', ["'to_m'", "nan"]),
        (b'{"cmd": "jog", "velocity_mps": 0}', ["'velocity_mps'", "0"]),
        (b'{"cmd": "jog", "velocity_mps": 0.5}', ["'velocity_mps'", "0.5"]),
        (b'{"cmd": "jog", "velocity_mps": 0.01, "lease_s": 9}', ["'lease_s'", "9"]),
        (b'{"cmd": "jog", "velocity_mps": 0.01, "distance_m": -1}', ["'distance_m'", "-1"]),
        (b'{"cmd": "status", "verbose": true}', ["'verbose'"]),
        (b'{"cmd": "status", "id": [1]}', ["'id'"]),
        (b'{"cmd": "sim_fault", "fault": "meteor", "on": true}', ["'fault'", "meteor"]),
        (b'{"cmd": "sim_fault", "fault": "x1_frozen", "on": 1}', ["'on'", "1"]),
    ],
)
def test_bad_requests_name_the_field_and_value(line, words):
    with pytest.raises(P.ProtocolError) as ei:
        P.validate(P.parse_line(line), limits())
    msg = str(ei.value)
    for w in words:
        assert w in msg, (w, msg)


def test_good_requests():
    lim = limits()
    assert P.validate({"cmd": "status", "id": 3}, lim) == ("status", {})
    cmd, f = P.validate({"cmd": "start", "to_m": 0.1, "speed_mps": 0.02}, lim)
    assert cmd == "start" and f == {"to_m": 0.1, "speed_mps": 0.02}
    cmd, f = P.validate({"cmd": "jog", "velocity_mps": -0.01, "distance_m": 0.002}, lim)
    rec = P.encode_command(P.C_JOG, 9, cmd, f, lim)
    kind, rid, a, b, c, d = P.CMD.unpack(rec)
    assert (kind, rid, a, c) == (P.C_JOG, 9, -0.01, 0.002) and b == lim.jog_lease_s and math.isnan(d)


def test_status_record_round_trip():
    vals = [P.M_STATUS, P.S_HOLDING, P.F_ENABLED | P.F_HOLD_OPEN] + list(range(len(P.STATUS_INTS))) \
        + [float(i) for i in range(len(P.STATUS_FLOATS))]
    vals[3 + len(P.STATUS_INTS)] = math.nan
    d = P.decode_status(P.STATUS.pack(*vals))
    assert d["state"] == "HOLDING" and d["enabled"] and d["hold_open"] and not d["armed"]
    assert d["t_s"] is None and d[P.STATUS_FLOATS[1]] == 1.0 and d["fault_bits"] == 1


# ------------------------------------------------------------------------------------------ motion
def _run_profile(pr, seconds, dt=1e-3, t0=0.0):
    out = []
    t = t0
    for _ in range(int(seconds / dt)):
        t += dt
        out.append(pr.eval(t))
    return out, t


def test_profile_respects_limits_and_reaches_velocity():
    pr = VelocityProfile(0.1, 0.0, 0.0, a_max=0.2, j_max=5.0)
    pr.target_v = 0.02
    out, t = _run_profile(pr, 1.0)
    assert abs(out[-1][1] - 0.02) < 1e-9 and out[-1][2] == 0.0
    assert max(abs(o[2]) for o in out) <= 0.2 + 1e-9
    assert max(abs(o[3]) for o in out) <= 5.0 + 1e-9
    assert max(o[1] for o in out) <= 0.02 * 1.01  # no real overshoot
    # controlled stop: at rest within the braking distance bound
    x_before = pr.x
    bound = pr.braking_distance()
    pr.target_v = 0.0
    out, _ = _run_profile(pr, 1.0, t0=t)
    assert pr.at_rest
    assert 0.0 < pr.x - x_before <= bound
    assert min(o[1] for o in out) >= -1e-6  # never reverses


def test_profile_stops_from_a_moving_reference_state():
    pr = VelocityProfile(0.1, -0.05, -0.3, a_max=0.5, j_max=10.0)  # still accelerating away
    out, _ = _run_profile(pr, 2.0)
    assert pr.at_rest and abs(out[-1][1]) == 0.0
    assert max(abs(o[3]) for o in out) <= 10.0 + 1e-9


# ------------------------------------------------------------------------------------------ sd_notify
def test_notifier_sends_datagrams_to_abstract_and_path(tmp_path):
    for addr in (f"@presscontrol-test-{os.getpid()}", str(tmp_path / "n.sock")):
        rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        rx.bind("\0" + addr[1:] if addr.startswith("@") else addr)
        rx.settimeout(2)
        n = Notifier(addr)
        assert n.notify("READY=1", "STATUS=x")
        assert rx.recv(100) == b"READY=1\nSTATUS=x"
        n.close()
        rx.close()
    bad = Notifier(str(tmp_path / "nobody.sock"))
    assert not bad.notify("WATCHDOG=1") and bad.failures == 1 and bad.last_error


def test_watchdog_interval(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert watchdog_interval_s() == pytest.approx(1.0)
    monkeypatch.setenv("WATCHDOG_PID", "1")
    assert watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_USEC")
    assert watchdog_interval_s() is None


# ------------------------------------------------------------------------------------------ RT state machine
class Rig:
    """The RT child's objects built as pressd builds them, stepped by hand (1 ms per cycle)."""

    def __init__(self):
        from presscontrol.service.rtchild import build

        self.sup, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        args = argparse.Namespace(config=str(CONFIG), backend="inprocess", scenario=str(SCENARIO), no_rt=True)
        self.cfg, self.loop, self.svc, self.backend = build(args, child)
        self.t = 0.0
        self.rid = 0
        self.sup.settimeout(1.0)
        self.status = None

    def cycles(self, n):
        for _ in range(n):
            self.t += 1e-3
            self.loop.step_cycle(self.t, self.t, 1e-3, 0.0)

    def send(self, code, a=math.nan, b=math.nan, c=math.nan):
        self.rid += 1
        self.sup.send(P.CMD.pack(code, self.rid, a, b, c, math.nan))
        self.cycles(1)
        while True:
            m = self.sup.recv(4096)
            if m[0] == P.M_ACK:
                _, rid, code_, extra = P.ACK.unpack(m)
                assert rid == self.rid
                return code_, extra
            if m[0] == P.M_STATUS:
                self.status = P.decode_status(m)

    def drain(self):
        self.sup.setblocking(False)
        try:
            while True:
                m = self.sup.recv(4096)
                if m and m[0] == P.M_STATUS:
                    self.status = P.decode_status(m)
        except BlockingIOError:
            pass
        finally:
            self.sup.settimeout(1.0)
        return self.status

    def state(self):
        return P.STATE_NAMES[self.svc.state(self.loop)]


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.sup.close()


def test_comes_up_disabled_with_safe_outputs(rig):
    rig.cycles(100)
    assert rig.state() == "DISABLED"
    assert rig.backend.last_u_v == 0.0 and rig.backend.last_hold_open is False
    st = rig.drain()
    assert st["state"] == "DISABLED" and st["u_v"] == 0.0 and not st["hold_open"]


def test_enable_move_stop_and_refusals(rig):
    rig.cycles(100)
    assert rig.send(P.C_START, 0.1, 0.02)[0] == P.R_NOT_ENABLED
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    x0 = rig.loop.fb.x1_m
    rig.cycles(100)
    assert rig.state() == "HOLDING" and rig.backend.last_hold_open
    assert abs(rig.svc.pipe.x1d - x0) < 2e-4  # holds where it was enabled
    assert rig.send(P.C_START, 0.3, 0.02)[0] == P.R_SOFT_LIMIT  # the RT side checks too
    assert rig.send(P.C_START, 0.10, 0.02)[0] == P.R_OK
    assert rig.state() == "MOVING"
    assert rig.send(P.C_JOG, 0.01, 0.2)[0] == P.R_BUSY
    rig.cycles(300)
    x_mid = rig.loop.fb.x1_m
    assert rig.send(P.C_STOP)[0] == P.R_OK
    assert rig.state() == "STOPPING"
    rig.cycles(1000)
    assert rig.state() == "HOLDING"
    x_stop = rig.loop.fb.x1_m
    assert 0.10 < x_stop < x_mid  # stopped short of the target, past where the stop was asked
    assert rig.send(P.C_DISABLE)[0] == P.R_OK
    rig.cycles(5)
    assert rig.state() == "DISABLED" and rig.backend.last_u_v == 0.0 and not rig.backend.last_hold_open


def test_jog_lease_expiry_stops(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    assert rig.send(P.C_JOG, -0.01, 0.1)[0] == P.R_OK
    for _ in range(5):  # renewals keep it going
        rig.cycles(60)
        assert rig.state() == "JOGGING"
        assert rig.send(P.C_JOG, -0.01, 0.1)[0] == P.R_OK
    rig.cycles(150)  # lease (0.1 s) runs out
    assert rig.state() in ("STOPPING", "HOLDING")
    rig.cycles(500)
    assert rig.state() == "HOLDING"
    assert rig.svc.profile.at_rest


def test_jog_stops_before_the_soft_limit(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    x0 = rig.loop.fb.x1_m
    rig.svc.lim.soft_min_m = x0 - 0.002  # a limit 2 mm away
    assert rig.send(P.C_JOG, -0.02, 1.0)[0] == P.R_OK
    codes = []
    for _ in range(10):
        rig.cycles(100)
        codes.append(rig.send(P.C_JOG, -0.02, 1.0)[0])
    assert rig.state() == "HOLDING"
    assert codes[-1] == P.R_SOFT_LIMIT  # renewals toward the limit are refused once it stopped the jog
    assert rig.send(P.C_JOG, 0.005, 0.1)[0] == P.R_OK  # away from it is fine
    assert rig.svc.profile.x >= x0 - 0.002
    assert rig.loop.fb.x1_m > x0 - 0.0025


def test_fault_latches_and_reset_only_when_cause_gone(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    i = rig.svc.sim_faults.index("p1_wire_break")
    assert rig.send(P.C_SIM_FAULT, float(i), 1.0)[0] == P.R_OK
    rig.cycles(5)
    assert rig.state() == "FAULT"
    assert rig.backend.last_u_v == 0.0 and not rig.backend.last_hold_open
    assert rig.send(P.C_ENABLE)[0] == P.R_FAULT
    code, extra = rig.send(P.C_RESET)
    assert code == P.R_CAUSE_PRESENT and extra
    assert rig.state() == "FAULT"
    rig.send(P.C_SIM_FAULT, float(i), 0.0)
    rig.cycles(5)
    assert rig.send(P.C_RESET)[0] == P.R_OK
    rig.cycles(2)
    assert rig.state() == "DISABLED"  # not enabled by the reset


def test_supervisor_eof_latches_and_stops(rig):
    rig.cycles(50)
    rig.sup.close()
    rig.cycles(1)
    assert rig.svc.lost and rig.loop._stop
    assert rig.loop.fault_bits & (1 << 16)
    assert rig.backend.last_u_v == 0.0 and not rig.backend.last_hold_open


def test_fault_capture_covers_its_window_across_skipped_slots():
    # an overrun leaves a gap in t_s; the capture must still reach capture_post_s after the latch (CI saw a
    # capture end 3 ms short where a 6 ms gap straddled the window's end)
    import types

    import numpy as np

    from presscontrol.service.capture import RingReader

    t = np.concatenate((np.arange(0.0, 3.0, 1e-3), np.arange(3.006, 4.0, 1e-3)))   # slots 3.000-3.005 skipped
    fb = (t >= 2.5).astype(float)
    rows = np.column_stack((t, fb))
    rr = RingReader.__new__(RingReader)
    rr.view = types.SimpleNamespace(snapshot=lambda: (None, rows))
    rr.rate_hz, rr.i_t, rr.i_fb = 1000.0, 0, 1
    t_trig, sel = rr.around_fault(1, 2.0, 0.5)
    assert t_trig == t[np.flatnonzero(fb)[0]]
    assert sel[0, 0] <= t_trig - 2.0 + 1e-9 and sel[-1, 0] >= t_trig + 0.5 - 1e-9
    assert sel[-1, 0] - t_trig < 0.5 + 0.007      # and not much more
