"""pressd's pieces without processes: the request validation, the online jerk-limited profile, sd_notify,
and the RT state machine (RtService, the loop's mode manager at the cycle boundary) stepped cycle by cycle on the in-process press."""

from __future__ import annotations

import argparse
import math
import os
import socket
import time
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
        (b"\xff\xfe", ["request line", "not UTF-8", "0xff"]),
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
    kind, rid, token, a, b, c, d = P.CMD.unpack(rec)
    assert (kind, rid, token, a, c) == (P.C_JOG, 9, 0, -0.01, 0.002) and b == lim.jog_lease_s and math.isnan(d)


def test_status_record_round_trip():
    vals = [P.M_STATUS, P.S_HOLDING, P.F_ENABLED | P.F_HOLD_OPEN] + list(range(len(P.STATUS_INTS))) \
        + [float(i) for i in range(len(P.STATUS_FLOATS))]
    vals[3 + len(P.STATUS_INTS)] = math.nan
    d = P.decode_status(P.STATUS.pack(*vals))
    assert d["state"] == "HOLDING" and d["enabled"] and d["holding_valve_open"] and not d["armed"]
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

    def send(self, code, a=math.nan, b=math.nan, c=math.nan, token=0, deadline=None):
        self.rid += 1
        if deadline is None:
            deadline = time.monotonic() + 10.0
        return self.send_record(P.CMD.pack(code, self.rid, token, a, b, c, deadline))

    def send_record(self, record):
        """Send one RT-link record (request id ``self.rid``), run a cycle, return its ACK's (code, extra)."""
        self.sup.send(record)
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
    assert rig.backend.last_u_v == 0.0 and rig.backend.last_holding_valve_open is False
    st = rig.drain()
    assert st["state"] == "DISABLED" and st["u_v"] == 0.0 and not st["holding_valve_open"]


def test_enable_move_stop_and_refusals(rig):
    rig.cycles(100)
    assert rig.send(P.C_START, 0.1, 0.02)[0] == P.R_NOT_ENABLED
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    x0 = rig.loop.fb.x1_m
    rig.cycles(100)
    assert rig.state() == "HOLDING" and rig.backend.last_holding_valve_open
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
    assert rig.state() == "DISABLED" and rig.backend.last_u_v == 0.0 and not rig.backend.last_holding_valve_open


def test_jog_lease_expiry_stops(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    assert rig.send(P.C_JOG, -0.01, 0.1)[0] == P.R_OK
    tok = rig.rid
    for _ in range(5):  # renewals keep it going
        rig.cycles(60)
        assert rig.state() == "JOGGING"
        assert rig.send(P.C_JOG, -0.01, 0.1, token=tok)[0] == P.R_OK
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
    tok = rig.rid
    codes = []
    for _ in range(10):
        rig.cycles(100)
        codes.append(rig.send(P.C_JOG, -0.02, 1.0, token=tok)[0])
    assert rig.state() == "HOLDING"
    assert codes[-1] == P.R_NO_JOG  # renewals are refused once the limit stopped the jog
    assert rig.send(P.C_JOG, -0.02, 1.0)[0] == P.R_SOFT_LIMIT  # and new jogs toward that limit too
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
    assert rig.backend.last_u_v == 0.0 and not rig.backend.last_holding_valve_open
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
    assert rig.backend.last_u_v == 0.0 and not rig.backend.last_holding_valve_open


@pytest.mark.parametrize("when", ["status", "ack"])
def test_a_socketpair_broken_for_sending_latches_in_that_cycle_and_stops(rig, when):
    """The supervisor can no longer read what the RT child sends (its end shut for reading: send -> EPIPE,
    recv -> EAGAIN, no EOF). Failing to send a status or an ACK is 'supervisor lost' like an EOF: latched in
    that very cycle (valve null, holding valve closed at its write) and the loop stops. It used to latch
    only in the next cycle after a failed ACK (the command it answered ran one cycle with the holding valve
    open) and never to stop the loop."""
    rig.cycles(100)
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    rig.cycles(100)
    assert rig.backend.last_holding_valve_open
    rig.drain()
    rig.sup.shutdown(socket.SHUT_RD)
    if when == "ack":
        rig.svc._count = -10 ** 6  # no status record in this cycle: only the ACK's send fails
        rig.rid += 1
        rig.sup.send(P.CMD.pack(P.C_START, rig.rid, 0, 0.10, 0.02, math.nan, time.monotonic() + 60))
        rig.cycles(1)
    else:
        for _ in range(rig.svc.every):
            rig.cycles(1)
            if rig.svc.lost:
                break
    assert rig.svc.lost
    assert rig.loop.fault_bits & (1 << 16)
    assert rig.backend.last_u_v == 0.0 and rig.backend.last_holding_valve_open is False  # in that same cycle
    assert rig.loop._stop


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


# ------------------------------------------------------------------------------------------ hostile lines (issue 9)
@pytest.mark.parametrize("line, words", [
    (b'{"cmd": "status", "id": ' + b"9" * 400 + b"}", ["request line", "400 digits"]),      # OverflowError in float()
    (b'{"cmd": "status", "id": ' + b"9" * 5000 + b"}", ["request line", "5000 digits"]),    # int() 4300-digit limit
    (b'{"cmd": "start", "to_m": 0.1, "speed_mps": ' + b"1" * 400 + b"}", ["request line", "digits"]),
    (b"[" * 990 + b"]" * 990, ["request line", "nested"]),                                    # RecursionError
    (b'{"cmd": "status", "x": ' + b"{" * 990 + b"}" * 990 + b"}", ["request line", "nested"]),
    (b'{"cmd": "start", "to_m": 0.1, "speed_mps": 1e-297}', ["'speed_mps'", "1e-297"]),      # OverflowError in the profile
    (b'{"cmd": "start", "to_m": 0.1, "speed_mps": 5e-324}', ["'speed_mps'"]),
    (b'{"cmd": "jog", "velocity_mps": 1e-120, "distance_m": 0.002}', ["'velocity_mps'", "1e-120"]),
    (b'{"cmd": "jog", "velocity_mps": -1e-120}', ["'velocity_mps'"]),
    (b'{"cmd": "jog", "velocity_mps": 0.01, "distance_m": 1e-300}', ["'distance_m'", "1e-300"]),
    (b'{"cmd": "jog", "velocity_mps": 0.01, "lease_s": 1e-9}', ["'lease_s'"]),
    (b'{"cmd": "jog", "velocity_mps": 0.01, "distance_m": 0.002, "renew": true}', ["'renew'"]),
    (b'{"cmd": "jog", "velocity_mps": 0.01, "renew": 1}', ["'renew'"]),
    (b'{"cmd": "start", "to_m": 1e308, "speed_mps": 0.01}', ["'to_m'"]),
    (b'{"cmd": "start", "to_m": 1e999, "speed_mps": 0.01}', ["'to_m'", "inf"]),
    (b'{"cmd": "status", "id": "' + b"x" * 5000 + b'"}', ["'id'", "5000"]),
    (b'{"cmd": "capture", "out": "' + b"x" * 5000 + b'"}', ["'out'", "5000"]),
    (b'{"cmd": "' + b"y" * 3000 + b'"}', ["'cmd'"]),
    (b'{"cmd": "status", "' + b"k" * 3000 + b'": 1}', ["field 'kkk"]),
    (b"\xc3\x28", ["request line", "UTF-8"]),
    (b'{"cmd": "start", "to_m": 0.1, "speed_mps": 1e-297, "speed_mps": 0.01}', ["'speed_mps'", "twice"]),
    (b'"just a string"', ["request line", "JSON object"]),
    (b"x" * (P.MAX_LINE + 1), ["request line", "longer"]),
])
def test_hostile_lines_are_refused_naming_the_field(line, words):
    with pytest.raises(P.ProtocolError) as ei:
        P.validate(P.parse_line(line), limits())
    msg = str(ei.value)
    for w in words:
        assert w in msg, (w, msg)
    assert len(msg) < 600  # bounded, whatever the line


def test_every_number_has_a_physical_minimum_and_maximum():
    """Walk each numeric field from 5e-324 to 1e308: what is accepted lies within the declared limits."""
    lim = limits()
    ranges = {("start", "speed_mps"): (lim.move_speed_min_mps, lim.move_speed_max_mps),
              ("jog", "velocity_mps"): (lim.jog_speed_min_mps, lim.jog_speed_max_mps),
              ("jog", "distance_m"): (lim.jog_distance_min_m, lim.stroke_m),
              ("jog", "lease_s"): (lim.jog_lease_min_s, lim.jog_lease_max_s),
              ("start", "to_m"): (lim.soft_min_m, lim.soft_max_m)}
    base = {"start": {"to_m": 0.1, "speed_mps": 0.01}, "jog": {"velocity_mps": 0.01}}
    for (cmd, field), (lo, hi) in ranges.items():
        assert 0.0 < lo < hi < 1e3
        for e in range(-324, 309, 3):
            for v in (float(f"1e{e}"), -float(f"1e{e}")):
                req = dict(base[cmd], cmd=cmd, **{field: v})
                if field == "lease_s":
                    req.pop("distance_m", None)
                try:
                    _, f = P.validate(req, lim)
                except P.ProtocolError as exc:
                    assert f"'{field}'" in str(exc), exc
                    continue
                x = abs(f[field]) if field == "velocity_mps" else f[field]
                assert lo <= x <= hi, (cmd, field, v)


def test_access_levels():
    from presscontrol.service.supervisor import access_level

    assert P.level_of("status") == P.READ
    for cmd in P.SCHEMA:
        if cmd != "status":
            assert P.level_of(cmd) == P.CONTROL, cmd
    # root and the daemon's own user: control; a control-group member: control; read-group member: read
    assert access_level(0, (0,), 1000, 50, 60) == P.CONTROL
    assert access_level(1000, (1000,), 1000, 50, 60) == P.CONTROL
    assert access_level(1001, (1001, 60), 1000, 50, 60) == P.CONTROL
    assert access_level(1001, (1001, 50), 1000, 50, 60) == P.READ
    assert access_level(1001, (1001, 50), 1000, 50, None) == P.READ  # no control group: nobody else commands
    assert access_level(1001, (1001,), 1000, 50, 60) is None


def test_rate_limit_counts_what_it_suppresses():
    from presscontrol.service.supervisor import RateLimit

    r = RateLimit(10.0, burst=5)
    got = [r.take() for _ in range(1000)]
    assert sum(1 for g in got if g is not None) <= 6
    assert r.suppressed_total >= 994
    time.sleep(0.25)
    n = r.take()
    assert n is not None and n >= 994  # the next logged record says how many were left out


def test_event_log_rotates_by_size_and_refuses_links(tmp_path):
    from presscontrol.service.eventlog import EventLog

    ev = EventLog(tmp_path, max_bytes=65536, keep=3)
    for i in range(5000):
        ev.write("bad_request", error="x" * 100, i=i)
    ev.close()
    files = sorted(tmp_path.iterdir())
    assert [f.name for f in files] == ["events.jsonl", "events.jsonl.1", "events.jsonl.2", "events.jsonl.3"]
    assert all(f.stat().st_size <= 65536 for f in files)
    assert ev.rotations > 3
    # the newest record is in events.jsonl, each line is whole JSON
    from presscontrol.service.eventlog import read_events

    assert read_events(tmp_path / "events.jsonl")[-1]["i"] == 4999
    d2 = tmp_path / "planted"
    d2.mkdir()
    (d2 / "events.jsonl").symlink_to(tmp_path / "victim")
    with pytest.raises(OSError):
        EventLog(d2)
    assert not (tmp_path / "victim").exists()


# ------------------------------------------------------------------------------------------ capture files
class _Ring:
    capacity_s = 30.0


def test_capture_out_only_into_the_record_directory(tmp_path):
    from presscontrol.service.capture import CaptureError, check_request

    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "old.csv").write_text("keep")
    (rec / "link.csv").symlink_to(tmp_path / "elsewhere.csv")
    ok = check_request({"out": "before-change.csv", "seconds": 1}, _Ring(), rec)
    assert ok == (1, rec.resolve() / "before-change.csv")
    assert check_request({"out": str(rec / "x.csv")}, _Ring(), rec)[1] == rec.resolve() / "x.csv"
    for out, words in [
        ("/etc/x.csv", ["outside the record directory"]),
        (str(tmp_path / "x.csv"), ["outside"]),
        (str(rec / ".." / "x.csv"), ["outside"]),
        ("../x.csv", ["not an absolute path"]),
        ("events.jsonl", ["not a capture file name"]),
        (".hidden.csv", ["not a capture file name"]),
        ("x.csv.part", ["not a capture file name"]),
        ("a b.csv", ["not a capture file name"]),
        ("old.csv", ["already exists"]),
        ("link.csv", ["already exists"]),
        ("", ["not a file name"]),
    ]:
        with pytest.raises(CaptureError) as ei:
            check_request({"out": out}, _Ring(), rec)
        assert "field 'out'" in str(ei.value)
        for w in words:
            assert w in str(ei.value), (out, str(ei.value))
    with pytest.raises(CaptureError, match="'seconds'"):
        check_request({"seconds": 1e-300}, _Ring(), rec)
    with pytest.raises(CaptureError, match="record-dir"):
        check_request({}, _Ring(), None)


def test_capture_write_never_overwrites_nor_follows_links(tmp_path):
    import numpy as np

    from presscontrol.service.capture import prune, write_rows

    rows = np.zeros((3, 2))
    victim = tmp_path / "victim"
    victim.write_text("precious")
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "events.csv").symlink_to(victim)
    with pytest.raises(FileExistsError):
        write_rows(rec / "events.csv", ("t_s", "x"), rows)
    (rec / "taken.csv").write_text("first")
    with pytest.raises(FileExistsError):
        write_rows(rec / "taken.csv", ("t_s", "x"), rows)
    assert victim.read_text() == "precious" and (rec / "taken.csv").read_text() == "first"
    # a planted .part link (the old fixed temporary name) is not followed
    (rec / ".new.csv.part").symlink_to(victim)
    write_rows(rec / "new.csv", ("t_s", "x"), rows)
    assert victim.read_text() == "precious"
    assert (rec / "new.csv").read_text().splitlines()[0] == "t_s,x"
    left = {p.name for p in rec.iterdir()}
    assert left == {"events.csv", "taken.csv", ".new.csv.part", "new.csv"}  # no temporary file of ours left
    # pruning removes the oldest regular captures only (never a link, never its target)
    for i in range(4):
        write_rows(rec / f"c{i}.csv", ("t_s",), np.zeros((1, 1)))
        time.sleep(0.01)
    gone = prune(rec, 2)
    assert len(gone) == 4 and (rec / "events.csv").is_symlink() and victim.exists()


# ------------------------------------------------------------------------------------------ RT side (issue 9)
def test_rt_refuses_a_command_read_after_its_deadline(rig):
    rig.cycles(100)
    assert rig.send(P.C_ENABLE, deadline=time.monotonic() - 0.001)[0] == P.R_EXPIRED
    assert rig.send(P.C_ENABLE, deadline=math.nan)[0] == P.R_EXPIRED   # no deadline: not carried out either
    rig.cycles(50)
    assert rig.state() == "DISABLED" and rig.svc.expired == 2
    assert rig.send(P.C_ENABLE)[0] == P.R_OK


def test_rt_refuses_values_outside_their_physical_range(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    x = rig.svc.pipe.x1d
    for a, b, c in [(0.1, 1e-297, math.nan), (0.1, math.nan, math.nan), (math.nan, 0.01, math.nan),
                    (0.1, math.inf, math.nan), (1e300, 0.01, math.nan)]:
        assert rig.send(P.C_START, a, b, c)[0] == P.R_BAD_VALUE, (a, b)
    for a, b, c in [(1e-120, 0.2, 0.002), (-1e-120, 0.2, math.nan), (0.01, 0.2, 1e-300), (0.01, 1e-9, math.nan),
                    (0.01, 1e9, math.nan), (math.nan, 0.2, math.nan), (0.5, 0.2, math.nan)]:
        assert rig.send(P.C_JOG, a, b, c)[0] == P.R_BAD_VALUE, (a, b, c)
    assert rig.send(P.C_SIM_FAULT, math.nan, 1.0)[0] in (P.R_NOT_SIM, P.R_BAD_VALUE)
    rig.cycles(200)
    assert rig.state() == "HOLDING" and abs(rig.svc.pipe.x1d - x) < 1e-12 and rig.loop.fault_bits == 0


def test_expired_jog_is_never_restarted_by_a_renewal(rig):
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    assert rig.send(P.C_JOG, -0.01, 0.1)[0] == P.R_OK
    tok = rig.rid
    rig.cycles(400)  # the client froze: the lease ran out, the axis stopped
    assert rig.state() == "HOLDING"
    x = rig.svc.pipe.x1d
    assert rig.send(P.C_JOG, -0.01, 0.1, token=tok)[0] == P.R_NO_JOG   # the frozen client resumes
    rig.cycles(300)
    assert rig.state() == "HOLDING" and abs(rig.svc.pipe.x1d - x) < 1e-12
    # a renewal in the very cycle the lease ends is refused too
    assert rig.send(P.C_JOG, -0.01, 0.05)[0] == P.R_OK
    tok = rig.rid
    rig.cycles(49)
    assert rig.send(P.C_JOG, -0.01, 0.05, token=tok)[0] == P.R_NO_JOG
    # only the jog's token ends it; stop always works
    rig.cycles(400)
    assert rig.send(P.C_JOG, 0.01, 0.5)[0] == P.R_OK
    tok = rig.rid
    assert rig.send(P.C_JOG_END, token=tok + 1000)[0] == P.R_NO_JOG
    assert rig.send(P.C_JOG_END)[0] == P.R_NO_JOG
    assert rig.send(P.C_JOG, 0.01, 0.5, token=tok + 1000)[0] == P.R_NO_JOG
    assert rig.send(P.C_JOG, 0.01, 0.5)[0] == P.R_BUSY  # a second start while it runs
    assert rig.state() == "JOGGING"
    assert rig.send(P.C_STOP)[0] == P.R_OK
    assert rig.state() == "STOPPING"
    assert rig.send(P.C_JOG_END, token=tok)[0] == P.R_OK   # its owner's end after the stop: harmless


def test_rt_keeps_an_ack_it_could_not_send(rig):
    """A full socketpair must not drop an answer: the RT child re-sends it before reading further commands."""
    rig.cycles(100)
    rig.sup.setblocking(False)
    # fill the child's send side with status records (the supervisor 'stalled')
    rig.cycles(20000)
    rig.rid += 1
    rig.sup.send(P.CMD.pack(P.C_ENABLE, rig.rid, 0, math.nan, math.nan, math.nan, time.monotonic() + 60))
    rig.rid += 1
    rig.sup.send(P.CMD.pack(P.C_DISABLE, rig.rid, 0, math.nan, math.nan, math.nan, time.monotonic() + 60))
    rig.cycles(10)
    assert rig.svc._ack_pending and rig.svc.dropped > 0
    acks = []
    for _ in range(200):
        try:
            while True:
                m = rig.sup.recv(4096)
                if m[0] == P.M_ACK:
                    acks.append(P.ACK.unpack(m)[1:3])
        except BlockingIOError:
            pass
        rig.cycles(1)
    assert acks == [(rig.rid - 1, P.R_OK), (rig.rid, P.R_OK)]  # both answers, in order, none lost


def test_service_limits_must_agree(tmp_path):
    from presscontrol.errors import ConfigError
    from presscontrol.service.settings import limits_of, load_daemon_config

    p = tmp_path / "press.yaml"
    p.write_text(CONFIG.read_text() + "\nservice:\n  jog_lease_min_s: 0.5\n  move_speed_min_mps: 0.2\n")
    cfg, sp = load_daemon_config(p)
    with pytest.raises(ConfigError) as ei:
        limits_of(cfg, sp)
    msg = str(ei.value)
    assert "service.jog_lease_min_s" in msg and "0.5" in msg and "service.move_speed_min_mps" in msg


def test_rt_side_fuzz_of_command_records(rig):
    """Hostile numbers in RT-link records (whatever the supervisor might let through): the loop never raises,
    never latches a fault from them, and accepts a start or jog only with every value in its physical range."""
    import random

    rng = random.Random(1234)
    hostile = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e-300, 1e-120, 1e-297, 1e300, -1e300,
               1.7976931348623157e308, 2.0 ** 63, 0.1, 0.01, -0.01, 0.005, 0.002, 0.2, 0.5, 1.0, 1e-5, 9e-5]
    plausible = [0.1, 0.12, 0.05, 0.01, 0.005, 0.002, 0.2, 0.15]
    lim = rig.svc.lim
    rig.cycles(100)
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    rig.cycles(100)
    codes = (P.C_START, P.C_JOG, P.C_STOP, P.C_JOG_END, P.C_DISABLE, P.C_ENABLE, P.C_RESET, 0, 99)
    accepted = 0
    for i in range(1500):
        code = rng.choice(codes)
        a, b, c = (rng.choice(plausible if rng.random() < 0.6 else hostile) * rng.choice((1, 1, -1)) for _ in range(3))
        if code == P.C_JOG and rng.random() < 0.5:
            c = math.nan
        token = rng.choice((0, 0, rig.svc.jog_token, rng.randrange(1 << 32)))
        r, _ = rig.send(code, a, b, c, token=token)
        if r == P.R_OK and code == P.C_START:
            assert lim.soft_min_m <= a <= lim.soft_max_m and lim.move_speed_min_mps <= b <= lim.move_speed_max_mps
            accepted += 1
        if r == P.R_OK and code == P.C_JOG:
            assert lim.jog_speed_min_mps <= abs(a) <= lim.jog_speed_max_mps
            assert (c != c and lim.jog_lease_min_s <= b <= lim.jog_lease_max_s) or lim.jog_distance_min_m <= c <= lim.stroke_m
            accepted += 1
        if code in (0, 99):
            assert r == P.R_UNKNOWN
        rig.cycles(rng.choice((1, 1, 5, 50)))
        assert rig.loop.error is None, rig.loop.error_text
        assert rig.loop.fault_bits == 0, (i, code, a, b, c)
        if rig.state() == "DISABLED" and rng.random() < 0.3:
            rig.send(P.C_ENABLE)
    assert accepted > 10  # (the fuzz did reach the motion code)


def test_commands_act_at_the_cycle_boundary_after_write_and_record(rig):
    # the mode manager was a loop monitor that changed the reference inside the supervise stage
    rig.cycles(100)
    rig.send(P.C_ENABLE)
    rig.cycles(100)
    seen = []
    do = rig.svc._do

    def spy(loop, *a, **kw):
        seen.append((loop.stage, loop.ring.count, loop.cycle, loop.state_name))
        return do(loop, *a, **kw)

    rig.svc._do = spy
    x_held = rig.svc.pipe.x1d
    assert rig.send(P.C_START, 0.10, 0.02)[0] == P.R_OK
    stage, rows, cycle, state = seen[0]
    assert stage == "boundary" and rows == cycle and state == "ACTIVE"   # this cycle was written and recorded
    x1d = rig.loop.ring.column("x1d_m")
    assert x1d[-1] == x_held                                               # ... with the old reference
    assert rig.state() == "MOVING"
    rig.cycles(50)
    assert rig.loop.ring.column("x1d_m")[-1] != x_held                      # the move from the next cycle on
