"""Socket fuzzing of pressd (issue 9): a seeded generator of hostile request lines against the REAL supervisor
and RT child (``pressd --backend inprocess``, paper-II), the axis enabled and holding.

Every generated line is invalid by construction (a field with a value outside its physical range, of the
wrong type, a huge integer literal, deep nesting, non-UTF-8, an over-long line, an unknown command or field, a
missing field, a renewal or jog end of a jog the connection does not own, a capture outside the record
directory, ...). For every one: exactly one reply, refused, naming the field (``field '...'``, ``missing field
'...'``) or the ``request line``, and of bounded length. Every 100 lines the status must show the axis still
HOLDING at the same reference (no refused request caused motion), no fault, the RT loop alive; at the end no
traceback in the daemon's log. PRESSCONTROL_FUZZ_N and PRESSCONTROL_FUZZ_SEED change the count (default
2400) and the seed (default: a new one each run, printed so a failure can be replayed).
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import random
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("pressd_harness", REPO / "tests" / "sim" / "test_daemon.py")
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)

N = int(os.environ.get("PRESSCONTROL_FUZZ_N", "2400"))
SEED = int(os.environ.get("PRESSCONTROL_FUZZ_SEED", str(random.SystemRandom().randrange(1 << 32))))

# the paper-II press with config/press.yaml's service defaults (soft limits 5 .. 205 mm)
RANGES = {
    ("start", "to_m"): (0.005, 0.205),
    ("start", "speed_mps"): (1e-4, 0.1),
    ("jog", "velocity_mps"): (1e-4, 0.02),    # |v|
    ("jog", "distance_m"): (1e-5, 0.21),
    ("jog", "lease_s"): (0.02, 1.0),
}
VALID = {
    "start": {"to_m": 0.1, "speed_mps": 0.01},
    "jog": {"velocity_mps": 0.005, "distance_m": 0.002},
    "jog_lease": {"velocity_mps": 0.005, "lease_s": 0.2},
}


def _out_of_range(rng: random.Random, lo: float, hi: float, signed: bool) -> float:
    k = rng.random()
    if k < 0.4:
        v = lo * 10.0 ** -rng.uniform(0.01, 320.0)           # down to the subnormals (and 0.0)
    elif k < 0.8:
        v = min(hi * 10.0 ** rng.uniform(0.01, 300.0), 1.7e308)
    else:
        v = -rng.choice([lo * 0.5, hi * 2.0, 1e-300, 1e300, 0.0]) if not signed else rng.choice([0.0, -0.0])
    if signed and k < 0.8 and rng.random() < 0.5:
        v = -v
    return v


def _bad_scalar(rng: random.Random) -> bytes:
    return rng.choice([
        b'"0.1"', b"true", b"false", b"null", b"[]", b"{}", b"[0.1]", b'{"v": 1}', b"NaN", b"Infinity", b"-Infinity",
        b"9" * rng.randint(21, 6000), b"-" + b"1" * rng.randint(309, 5000), b"1" * rng.randint(400, 600) + b".5",
        b"1e" + str(rng.randint(309, 100000)).encode(), b"0x10", b"1_000", b"+1", b".5", b"01",
    ])


def gen_line(rng: random.Random) -> tuple[bytes, str]:
    """(line without its newline, what kind of attack)."""
    k = rng.randrange(15)
    if k <= 3:  # one numeric field outside its physical range, the others valid
        (cmd, field), (lo, hi) = rng.choice(list(RANGES.items()))
        req = dict(VALID["jog_lease"] if field == "lease_s" else VALID[cmd])
        req[field] = _out_of_range(rng, lo, hi, signed=field == "velocity_mps")
        return json.dumps(dict(cmd=cmd, **req)).encode(), "range"
    if k == 4:  # a field of the wrong type / a hostile literal
        cmd = rng.choice(["start", "jog"])
        req = dict(VALID[cmd])
        field = rng.choice(list(req))
        body = json.dumps(dict(cmd=cmd, **req))
        return body.replace(json.dumps(req[field]), "\0", 1).encode().replace(b"\0", _bad_scalar(rng)), "type"
    if k == 5:  # nesting
        d = rng.randint(5, 5000)
        o, c = rng.choice([(b"[", b"]"), (b"{\"a\":", b"}")])
        return b'{"cmd": "start", "to_m": ' + o * d + b"1" + c * d + b', "speed_mps": 0.01}', "nesting"
    if k == 6:  # random bytes (no newline), often not UTF-8
        return bytes(rng.choice([b for b in range(256) if b != 10]) for _ in range(rng.randint(1, 400))), "bytes"
    if k == 7:  # over-long lines (one error each)
        n = rng.choice([65537, 70000, 200000]) if rng.random() < 0.5 else rng.randint(65537, 300000)
        return b'{"cmd": "status", "pad": "' + b"p" * n + b'"}', "long"
    if k == 8:  # unknown commands and fields, missing fields
        return rng.choice([
            json.dumps({"cmd": "".join(rng.choice("abcdefghij_") for _ in range(rng.randint(0, 50)))}),
            json.dumps({"cmd": "start", "to_m": 0.1}), json.dumps({"cmd": "start", "speed_mps": 0.01}),
            json.dumps({"cmd": "jog"}), json.dumps({"to_m": 0.1, "speed_mps": 0.01}),
            json.dumps({"cmd": "start", "to_m": 0.1, "speed_mps": 0.01, "force_n": 1e5}),
            json.dumps({"cmd": "enable", "now": True}), json.dumps({"cmd": rng.randint(-5, 5)}),
            json.dumps({"cmd": "stop", "id": [1, 2]}), json.dumps({"cmd": "status", "id": "i" * 500}),
            json.dumps({"cmd": "jog", "velocity_mps": 0.005, "distance_m": 0.002, "lease_s": 0.2}),
        ]).encode(), "schema"
    if k == 9:  # jog renewals/ends of a jog this connection does not own
        return rng.choice([
            json.dumps({"cmd": "jog", "velocity_mps": rng.choice([-1, 1]) * rng.uniform(1e-4, 0.02), "renew": True}),
            json.dumps({"cmd": "jog_end"}),
        ]).encode(), "jog"
    if k == 10:  # captures outside the record directory, bad names, bad durations
        out = rng.choice(["/etc/passwd", "/root/x.csv", "../x.csv", "..", ".part", ".x.csv.part", "events.jsonl",
                          "a/b.csv", "x.txt", "", "\u00e9.csv", "/tmp/" + "q" * rng.randint(1, 300) + ".csv",
                          "x" * 5000 + ".csv", "/dev/null"])
        req = {"cmd": "capture", "out": out}
        if rng.random() < 0.3:
            req["seconds"] = rng.choice([0, -1, 1e-300, 1e9, 31])
        return json.dumps(req).encode(), "capture"
    if k == 11:  # sim_fault with bad names or values
        return rng.choice([json.dumps({"cmd": "sim_fault", "fault": "meteor", "on": True}),
                           json.dumps({"cmd": "sim_fault", "fault": "p1_wire_break", "on": 1}),
                           json.dumps({"cmd": "sim_fault", "fault": 3, "on": True})]).encode(), "sim_fault"
    if k == 12:  # not an object
        return rng.choice([b"[1, 2]", b'"status"', b"42", b"null", b"true", b"{", b"}", b'{"cmd": "status",}',
                           b"{'cmd': 'status'}", b'{"cmd": "status"} {"cmd": "stop"}']), "json"
    if k == 13:  # numbers spelled by the value, not the field: valid JSON, every field present, one absurd
        req = dict(VALID["start"], cmd="start")
        req[rng.choice(["to_m", "speed_mps"])] = rng.choice([-0.0, 5e-324, -5e-324, 1.7976931348623157e308])
        return json.dumps(req).encode(), "extreme"
    # duplicate keys (refused whichever comes last: a second value never silently wins)
    return rng.choice([b'{"cmd": "start", "to_m": 0.1, "speed_mps": 0.01, "speed_mps": 1e-297}',
                       b'{"cmd": "start", "to_m": 0.1, "speed_mps": 1e-297, "speed_mps": 0.01}',
                       b'{"cmd": "jog", "cmd": "jog", "velocity_mps": 0.005, "distance_m": 0.002}']), "duplicate"


def names_the_field(err: str) -> bool:
    return "field '" in err or "request line" in err


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = H.Daemon(tmp_path_factory.mktemp("fuzz"))
    try:
        d.wait_up()
        assert d.request({"cmd": "enable"})["ok"]
        d.wait_state("HOLDING")
        yield d
    finally:
        d.stop()


def test_fuzz_the_operator_socket(daemon):
    rng = random.Random(SEED)
    print(f"socket fuzz: seed {SEED} (PRESSCONTROL_FUZZ_SEED={SEED} replays it), {N} lines")
    t0 = time.monotonic()
    before = daemon.status()
    assert before["state"] == "HOLDING"
    x_ref = before["x1d_m"]
    conn = daemon.connect()
    conn.settimeout(20)
    buf = b""
    kinds: dict[str, int] = {}
    sent = 0
    batch = 25
    while sent < N:
        lines = [gen_line(rng) for _ in range(min(batch, N - sent))]
        conn.sendall(b"".join(line + b"\n" for line, _ in lines))
        for line, kind in lines:
            while b"\n" not in buf:
                d = conn.recv(1 << 20)
                assert d, f"pressd closed the connection (seed {SEED}) after {line[:200]!r}"
                buf += d
            raw, buf = buf.split(b"\n", 1)
            rep = json.loads(raw)
            assert rep["ok"] is False, (SEED, kind, line[:300], rep)
            assert names_the_field(rep["error"]), (SEED, kind, line[:300], rep)
            assert len(raw) < 1000, (SEED, kind, len(raw))
            kinds[kind] = kinds.get(kind, 0) + 1
        sent += len(lines)
        if sent % 100 < batch:
            st = daemon.status()
            assert st["state"] == "HOLDING" and st["faults"] == [] and st["rt_alive"], (SEED, st)
            assert st["x1d_m"] == x_ref, (SEED, "the reference moved", st["x1d_m"], x_ref)
    conn.close()
    elapsed = time.monotonic() - t0
    st = daemon.status()
    assert st["state"] == "HOLDING" and st["x1d_m"] == x_ref and abs(st["x1_m"] - x_ref) < 3e-4
    assert daemon.proc.poll() is None
    text = daemon.stderr_text()
    assert "Traceback" not in text and "crash" not in text
    commands = [e for e in daemon.events() if e["event"] == "command" and e.get("ok")]
    assert [e["cmd"] for e in commands] == ["enable"]   # nothing but the enable ever reached the loop as accepted
    print(f"socket fuzz: {sent} lines in {elapsed:.1f} s, by kind {dict(sorted(kinds.items()))}")
    assert len(kinds) >= 12
    assert not math.isnan(elapsed)
