"""pressd's two protocols.

Operator protocol (the UNIX stream socket, JSON lines)
    One request per line, one JSON object; one reply line per request. SI units on the wire.
    Every request may carry ``"id"`` (a string or an integer), echoed in the reply.

    =========  ===================================================================================
    cmd        fields
    =========  ===================================================================================
    status     -
    enable     -
    disable    -
    start      ``to_m`` (number, within the soft limits), ``speed_mps`` (number in (0, move max])
    stop       -
    jog        ``velocity_mps`` (non-zero number, ``|v| <=`` jog max); optional ``distance_m`` (number
               > 0: incremental jog of that length in the velocity's direction); optional ``lease_s``
               (continuous jog: the deadman lease; renew by sending the same request again)
    jog_end    -
    reset      -
    sim_fault  ``fault`` (a simulated sensor fault name), ``on`` (true/false); inprocess backend only
    capture    optional ``seconds`` (number in (0, capture_ring_s]; default 10 or the ring),
               optional ``out`` (an absolute file path; default the record directory): the
               supervisor writes the last ``seconds`` of per-cycle rows as CSV, replies ``path``
    =========  ===================================================================================

    Replies: ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``; the error names the field and the
    value. A refused request leaves the loop's state unchanged.

RT link (the socketpair between the supervisor and the RT child, SOCK_SEQPACKET)
    Fixed-size little-endian records packed with :mod:`struct` into preallocated buffers: commands one
    way, acknowledgements and status the other. Nothing here allocates per cycle on the RT side except
    the unpacking of a command when one arrives.
"""

from __future__ import annotations

import json
import math
import struct

# ------------------------------------------------------------------------------------------ RT link
C_ENABLE, C_DISABLE, C_START, C_STOP, C_JOG, C_JOG_END, C_RESET, C_SIM_FAULT = 1, 2, 3, 4, 5, 6, 7, 8
CMD_CODES = {"enable": C_ENABLE, "disable": C_DISABLE, "start": C_START, "stop": C_STOP, "jog": C_JOG,
             "jog_end": C_JOG_END, "reset": C_RESET, "sim_fault": C_SIM_FAULT}
# kind, request id, four numbers (meaning per command)
CMD = struct.Struct("<BxxxIdddd")

M_ACK, M_STATUS, M_BYE, M_HELLO = 1, 2, 3, 4
# kind, request id, code, extra (bits still latched for a refused reset)
ACK = struct.Struct("<BxxxIiI")

# refusal codes of the RT child (0 = accepted)
R_OK = 0
REFUSALS = {
    1: "a fault is latched (pressctl reset once its cause is gone)",
    2: "the feedback is not valid and fresh (no enable without a good measurement)",
    3: "the axis is not enabled (pressctl enable first)",
    4: "the axis is busy with a move or jog (pressctl stop first)",
    5: "outside the soft limits",
    6: "the cause of the fault is still present",
    7: "not available with this backend",
    8: "unknown command",
}
R_FAULT, R_FEEDBACK, R_NOT_ENABLED, R_BUSY, R_SOFT_LIMIT, R_CAUSE_PRESENT, R_NOT_SIM, R_UNKNOWN = range(1, 9)

# RT child states
S_DISABLED, S_ENABLING, S_HOLDING, S_MOVING, S_JOGGING, S_STOPPING, S_FAULT = range(7)
STATE_NAMES = ("DISABLED", "ENABLING", "HOLDING", "MOVING", "JOGGING", "STOPPING", "FAULT")

F_ENABLED, F_ARMED, F_FRESH, F_HOLD_OPEN, F_VALID = 1, 2, 4, 8, 16

STATUS_INTS = ("cycle", "fault_bits", "active_bits", "overruns", "missed_slots", "bus_timeouts")
STATUS_FLOATS = (
    "t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "x1d_m", "v1d_mps", "target_m", "jog_lease_left_s",
    "period_us", "period_max_us", "lateness_us", "lateness_max_us", "compute_max_us",
    "first_fault_t_s", "soft_min_m", "soft_max_m",
    "io_rx_frames", "io_tx_frames", "io_tx_fail", "io_rx_missed_cycles", "io_sensor_age_s", "io_bus_off",
    "io_error_passive", "io_device_state", "io_emcy_code",
)
STATUS = struct.Struct("<BBBx" + "Q" + "I" * (len(STATUS_INTS) - 1) + "d" * len(STATUS_FLOATS))


def decode_status(buf) -> dict:
    vals = STATUS.unpack_from(buf)
    state, flags = vals[1], vals[2]
    d = {"state": STATE_NAMES[state] if state < len(STATE_NAMES) else f"STATE_{state}"}
    k = 3
    for n in STATUS_INTS:
        d[n] = vals[k]
        k += 1
    for n in STATUS_FLOATS:
        v = vals[k]
        d[n] = v if math.isfinite(v) else None
        k += 1
    d["enabled"] = bool(flags & F_ENABLED)
    d["armed"] = bool(flags & F_ARMED)
    d["fresh"] = bool(flags & F_FRESH)
    d["hold_open"] = bool(flags & F_HOLD_OPEN)
    d["valid"] = bool(flags & F_VALID)
    return d


# ------------------------------------------------------------------------------------------ operator side
class ProtocolError(ValueError):
    """A request that is refused before it reaches the loop (the message names the field and value)."""


def _num(field, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(f"field {field!r}: expected a number, got {json.dumps(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise ProtocolError(f"field {field!r}: expected a finite number, got {v}")
    return v


# the fields of each command: name -> (required, kind)
SCHEMA = {
    "status": {},
    "enable": {},
    "disable": {},
    "start": {"to_m": (True, "num"), "speed_mps": (True, "num")},
    "stop": {},
    "jog": {"velocity_mps": (True, "num"), "distance_m": (False, "num"), "lease_s": (False, "num")},
    "jog_end": {},
    "reset": {},
    "sim_fault": {"fault": (True, "str"), "on": (True, "bool")},
    "capture": {"seconds": (False, "num"), "out": (False, "str")},  # values checked by the supervisor (the ring)
}


class Limits:
    """What a request's values are checked against (from the press configuration and ServiceParams)."""

    def __init__(self, soft_min_m, soft_max_m, move_speed_max_mps, jog_speed_max_mps, jog_lease_s, jog_lease_max_s,
                 stroke_m, sim_faults=()):
        self.soft_min_m = float(soft_min_m)
        self.soft_max_m = float(soft_max_m)
        self.move_speed_max_mps = float(move_speed_max_mps)
        self.jog_speed_max_mps = float(jog_speed_max_mps)
        self.jog_lease_s = float(jog_lease_s)
        self.jog_lease_max_s = float(jog_lease_max_s)
        self.stroke_m = float(stroke_m)
        self.sim_faults = tuple(sim_faults)


def parse_line(line: bytes | str) -> dict:
    """One request line -> a JSON object (ProtocolError for anything else)."""
    try:
        if isinstance(line, bytes):
            line = line.decode("utf-8")
        req = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"not a JSON line ({exc})") from None
    if not isinstance(req, dict):
        raise ProtocolError(f"expected a JSON object with a 'cmd' field, got {json.dumps(req)[:80]}")
    return req


def validate(req: dict, lim: Limits) -> tuple[str, dict]:
    """Check a request against the schema and the limits. Returns (cmd, fields) or raises ProtocolError."""
    if "cmd" not in req:
        raise ProtocolError("missing field 'cmd' (one of " + ", ".join(SCHEMA) + ")")
    cmd = req["cmd"]
    if not isinstance(cmd, str) or cmd not in SCHEMA:
        raise ProtocolError(f"field 'cmd': unknown command {json.dumps(cmd)} (one of " + ", ".join(SCHEMA) + ")")
    if "id" in req and (isinstance(req["id"], bool) or not isinstance(req["id"], (str, int))):
        raise ProtocolError(f"field 'id': expected a string or an integer, got {json.dumps(req['id'])}")
    schema = SCHEMA[cmd]
    extra = [k for k in req if k not in schema and k not in ("cmd", "id")]
    if extra:
        allowed = ", ".join(schema) or "none"
        raise ProtocolError(f"field {extra[0]!r}: not a field of {cmd!r} (its fields: {allowed})")
    out = {}
    for name, (required, kind) in schema.items():
        if name not in req:
            if required:
                raise ProtocolError(f"missing field {name!r} of {cmd!r}")
            continue
        v = req[name]
        if kind == "num":
            out[name] = _num(name, v)
        elif kind == "str":
            if not isinstance(v, str):
                raise ProtocolError(f"field {name!r}: expected a string, got {json.dumps(v)}")
            out[name] = v
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ProtocolError(f"field {name!r}: expected true or false, got {json.dumps(v)}")
            out[name] = v
    if cmd == "start":
        if not (lim.soft_min_m <= out["to_m"] <= lim.soft_max_m):
            raise ProtocolError(f"field 'to_m': {out['to_m']:g} m is outside the soft limits [{lim.soft_min_m:g}, {lim.soft_max_m:g}] m")
        if not (0.0 < out["speed_mps"] <= lim.move_speed_max_mps):
            raise ProtocolError(f"field 'speed_mps': {out['speed_mps']:g} m/s is outside (0, {lim.move_speed_max_mps:g}] m/s")
    elif cmd == "jog":
        v = out["velocity_mps"]
        if v == 0.0 or abs(v) > lim.jog_speed_max_mps:
            raise ProtocolError(f"field 'velocity_mps': {v:g} m/s must be non-zero with |v| <= {lim.jog_speed_max_mps:g} m/s")
        if "distance_m" in out and not (0.0 < out["distance_m"] <= lim.stroke_m):
            raise ProtocolError(f"field 'distance_m': {out['distance_m']:g} m is outside (0, {lim.stroke_m:g}] m")
        if "lease_s" in out:
            if "distance_m" in out:
                raise ProtocolError("field 'lease_s': only for a continuous jog (without 'distance_m')")
            if not (0.02 <= out["lease_s"] <= lim.jog_lease_max_s):
                raise ProtocolError(f"field 'lease_s': {out['lease_s']:g} s is outside [0.02, {lim.jog_lease_max_s:g}] s")
    elif cmd == "sim_fault":
        if out["fault"] not in lim.sim_faults:
            raise ProtocolError(f"field 'fault': unknown fault {json.dumps(out['fault'])} (one of " + ", ".join(lim.sim_faults) + ")")
    return cmd, out


def encode_command(code: int, req_id: int, cmd: str, f: dict, lim: Limits, sim_faults=()) -> bytes:
    """The RT-link record of a validated request."""
    a = b = c = d = math.nan
    if cmd == "start":
        a, b = f["to_m"], f["speed_mps"]
    elif cmd == "jog":
        a = f["velocity_mps"]
        b = f.get("lease_s", lim.jog_lease_s)
        c = f.get("distance_m", math.nan)
    elif cmd == "sim_fault":
        a = float(lim.sim_faults.index(f["fault"]))
        b = 1.0 if f["on"] else 0.0
    return CMD.pack(code, req_id, a, b, c, d)


__all__ = [n for n in dir() if n.isupper() or n in ("decode_status", "ProtocolError", "Limits", "parse_line", "validate", "encode_command")]
