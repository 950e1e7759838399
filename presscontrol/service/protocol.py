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
    start      ``to_m`` (number, within the soft limits), ``speed_mps`` (number in [move min, move max])
    stop       -
    jog        ``velocity_mps`` (``jog min <= |v| <= jog max``); optional ``distance_m`` (number in
               [jog_distance_min_m, stroke]: incremental jog of that length in the velocity's direction);
               optional ``lease_s`` (continuous jog: the deadman lease, in [jog_lease_min_s,
               jog_lease_max_s]); optional ``renew`` (true: renew THIS connection's running continuous jog;
               refused, never a restart, once its lease ran out or it was stopped)
    jog_end    - (ends this connection's continuous jog; only the connection that started it may)
    reset      -
    sim_fault  ``fault`` (a simulated sensor fault name), ``on`` (true/false); inprocess backend only
    cycle      ``recipe`` (the path of a press-cycle recipe file, read and checked by the supervisor against
               the daemon's press configuration; errors name the key path), optional ``part_id`` (a serial
               number stored with the part, at most :data:`MAX_PART_ID` characters): runs one press cycle
               (docs/cycle.md); the axis must be enabled and holding. ``stop`` during it decompresses, then
               holds; the result is stored by the supervisor in ``<record dir>/results.sqlite``
    identify   ``recipe`` (the path of an identification-stroke recipe, ``identify:``, checked by the supervisor
               against the press configuration): runs the stroke open loop in its position window (state
               IDENTIFY; the ram must be within the window, enabled and holding); the supervisor writes
               its per-cycle rows as ``<record dir>/identify-<time>.csv`` (status ``identify``)
    sim_param  ``name`` (:data:`SIM_PARAMS`), ``value`` (a factor in [0, 100] of the scenario's value);
               inprocess backend only (condition-monitoring tests: a valve whose leakage grows)
    capture    optional ``seconds`` (number in (0, capture_ring_s]; default 10 or the ring),
               optional ``out`` (a new file name in the record directory, or its absolute path there):
               the supervisor writes the last ``seconds`` of per-cycle rows as CSV, replies ``path``
    =========  ===================================================================================

    Replies: ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``; the error names the field and the
    value (or ``request line`` for a line that is not a JSON object at all). A refused request leaves the
    loop's state unchanged. A line is at most :data:`MAX_LINE` bytes of UTF-8, nested at most
    :data:`MAX_DEPTH` deep, with integer literals of at most :data:`MAX_INT_DIGITS` digits: anything else is
    refused before the JSON parser could recurse or convert it.

    Access (:data:`LEVELS`): ``status`` needs the read level, everything else the control level.

RT link (the socketpair between the supervisor and the RT child, SOCK_SEQPACKET)
    Fixed-size little-endian records packed with :mod:`struct` into preallocated buffers: commands one
    way, acknowledgements and status the other. Nothing here allocates per cycle on the RT side except
    the unpacking of a command when one arrives.

    Every command carries a DEADLINE (``time.monotonic()``, CLOCK_MONOTONIC, the same clock in both
    processes): the RT child refuses a command it reads after its deadline (``R_EXPIRED``) without acting
    on it. The supervisor sets the deadline to half its own answer timeout, so a command it answered "did
    not answer in time" can never run later (a stalled child that resumes finds it expired). Jog renewals
    and jog ends carry the TOKEN of the jog they belong to (the request id of its start): a renewal of a jog
    that is no longer running is refused, never a new start.

    A press cycle (``C_CYCLE``) is the one variable-length command: the CMD record followed by the pickled,
    already validated :class:`~presscontrol.cycle.recipe.Recipe` (the supervisor built it; at most
    :data:`MAX_CYCLE_RECORD` bytes). The RT child compiles it into a sequencer while the axis holds and starts
    it at the same cycle boundary, before the reference stage; no YAML is ever parsed in the RT child. At the
    end of each press cycle the RT child sends one ``M_RESULT`` record (kind byte + a JSON object: key values,
    step times, ok/nok reason, the loop times of the cycle's start and end), non-blocking (kept and re-sent
    next cycle if the socket is full); the force-displacement curve is read by the supervisor from the shared
    ring between those times.
"""

from __future__ import annotations

import json
import math
import re
import struct

# ------------------------------------------------------------------------------------------ RT link
C_ENABLE, C_DISABLE, C_START, C_STOP, C_JOG, C_JOG_END, C_RESET, C_SIM_FAULT, C_CYCLE = 1, 2, 3, 4, 5, 6, 7, 8, 9
C_IDENTIFY, C_SIM_PARAM = 10, 11  # the identification stroke (pickled IdentStroke, like C_CYCLE); a plant parameter (sim)
CMD_CODES = {"enable": C_ENABLE, "disable": C_DISABLE, "start": C_START, "stop": C_STOP, "jog": C_JOG,
             "jog_end": C_JOG_END, "reset": C_RESET, "sim_fault": C_SIM_FAULT, "cycle": C_CYCLE,
             "identify": C_IDENTIFY, "sim_param": C_SIM_PARAM}
#: plant parameters ``sim_param`` may set (inprocess backend): factors of the scenario's value
SIM_PARAMS = ("null_leakage_factor",)
SIM_PARAM_MAX = 100.0
# kind, request id, jog token, three numbers (meaning per command), deadline (time.monotonic() s)
CMD = struct.Struct("<BxxxIIxxxxdddd")

M_ACK, M_STATUS, M_BYE, M_HELLO, M_RESULT = 1, 2, 3, 4, 5
#: the largest RT-link record (a cycle command with its recipe; the RT child's receive buffer)
MAX_CYCLE_RECORD = 60000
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
    9: "the command reached the RT loop after its deadline and was NOT carried out (the loop was stalled)",
    10: "a value is outside its physical range (refused by the RT loop)",
    11: "no such jog is running (its lease ran out, or it was stopped or ended): a renewal never restarts "
        "motion, start a new jog",
    12: "the configured controller has no force control (control.default_controller: a controller with force "
        "control runs press cycles; pressctl config controllers lists them)",
    13: "the recipe could not be compiled in the RT loop",
    14: "a press cycle is running (pressctl stop ends it: decompress, then hold)",
    15: "the ram is outside the identification stroke's window centre_m +- window_m (move it to centre_m first)",
    16: "the identification stroke could not be started in the RT loop",
}
(R_FAULT, R_FEEDBACK, R_NOT_ENABLED, R_BUSY, R_SOFT_LIMIT, R_CAUSE_PRESENT, R_NOT_SIM, R_UNKNOWN,
 R_EXPIRED, R_BAD_VALUE, R_NO_JOG, R_NO_FORCE, R_RECIPE, R_IN_CYCLE, R_IDENT_WINDOW, R_IDENT) = range(1, 17)

# RT child states
S_DISABLED, S_ENABLING, S_HOLDING, S_MOVING, S_JOGGING, S_STOPPING, S_FAULT, S_CYCLE, S_IDENTIFY = range(9)
STATE_NAMES = ("DISABLED", "ENABLING", "HOLDING", "MOVING", "JOGGING", "STOPPING", "FAULT", "CYCLE", "IDENTIFY")

F_ENABLED, F_ARMED, F_FRESH, F_HOLD_OPEN, F_VALID = 1, 2, 4, 8, 16

STATUS_INTS = ("cycle", "fault_bits", "active_bits", "overruns", "missed_slots", "bus_timeouts")
STATUS_FLOATS = (
    "t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "x1d_m", "v1d_mps", "target_m", "jog_lease_left_s",
    "period_us", "period_max_us", "lateness_us", "lateness_max_us", "compute_max_us",
    "first_fault_t_s", "soft_min_m", "soft_max_m",
    "io_rx_frames", "io_tx_frames", "io_tx_fail", "io_rx_missed_cycles", "io_sensor_age_s", "io_bus_off",
    "io_error_passive", "io_device_state", "io_emcy_code",
    # the press cycle: force A1 p1 - A2 p2 from the transducers (always); step index, phase index, time since
    # the cycle's start and its peak force so far (NaN -> null outside a cycle)
    "force_n", "cycle_step", "cycle_phase", "cycle_elapsed_s", "cycle_peak_force_n",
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
    d["holding_valve_open"] = bool(flags & F_HOLD_OPEN)
    d["valid"] = bool(flags & F_VALID)
    return d


# ------------------------------------------------------------------------------------------ operator side
MAX_LINE = 65536        # bytes of one request line (without its newline)
MAX_DEPTH = 4           # nesting of JSON arrays/objects in a request (a request is one flat object)
MAX_INT_DIGITS = 20     # digits of an integer literal (the largest id is 2**63)
MAX_STR = 4096          # characters of a string value (a path, a fault name, an id)
MAX_ID = 128            # characters of a string id
MAX_PART_ID = 128       # characters of a cycle's part_id

# who may send what: "read" = members of service.socket_group, "control" = members of service.control_group
LEVELS = {"status": "read"}
READ, CONTROL = "read", "control"


def level_of(cmd: str) -> str:
    return LEVELS.get(cmd, CONTROL)


class ProtocolError(ValueError):
    """A request that is refused before it reaches the loop (the message names the field and value)."""


def show(v, n: int = 60) -> str:
    """A value for an error message, cut to ``n`` characters (the log and the reply stay bounded)."""
    try:
        t = json.dumps(v)
    except (TypeError, ValueError):
        t = repr(v)
    return t if len(t) <= n else t[: n - 3] + "..."


def _num(field, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ProtocolError(f"field {field!r}: expected a number, got {show(v)}")
    v = float(v)  # integers are at most MAX_INT_DIGITS digits here: no OverflowError
    if not math.isfinite(v):
        raise ProtocolError(f"field {field!r}: expected a finite number, got {v}")
    return v


def _in_range(field, v, lo, hi, unit):
    if not (lo <= v <= hi):
        raise ProtocolError(f"field {field!r}: {v:g} {unit} is outside [{lo:g}, {hi:g}] {unit}")
    return v


# the fields of each command: name -> (required, kind)
SCHEMA = {
    "status": {},
    "enable": {},
    "disable": {},
    "start": {"to_m": (True, "num"), "speed_mps": (True, "num")},
    "stop": {},
    "jog": {"velocity_mps": (True, "num"), "distance_m": (False, "num"), "lease_s": (False, "num"),
            "renew": (False, "bool")},
    "jog_end": {},
    "reset": {},
    "sim_fault": {"fault": (True, "str"), "on": (True, "bool")},
    "capture": {"seconds": (False, "num"), "out": (False, "str")},  # values checked by the supervisor (the ring)
    "cycle": {"recipe": (True, "str"), "part_id": (False, "str")},  # the recipe: checked by the supervisor
    "identify": {"recipe": (True, "str")},  # an identification-stroke recipe: checked by the supervisor
    "sim_param": {"name": (True, "str"), "value": (True, "num")},
}


class Limits:
    """What a request's values are checked against (from the press configuration and ServiceParams): every
    number has a physical minimum and maximum, checked by the supervisor and again by the RT child."""

    def __init__(self, soft_min_m, soft_max_m, move_speed_max_mps, jog_speed_max_mps, jog_lease_s, jog_lease_max_s,
                 stroke_m, sim_faults=(), move_speed_min_mps=1e-4, jog_speed_min_mps=1e-4, jog_distance_min_m=1e-5,
                 jog_lease_min_s=0.02):
        self.soft_min_m = float(soft_min_m)
        self.soft_max_m = float(soft_max_m)
        self.move_speed_min_mps = float(move_speed_min_mps)
        self.move_speed_max_mps = float(move_speed_max_mps)
        self.jog_speed_min_mps = float(jog_speed_min_mps)
        self.jog_speed_max_mps = float(jog_speed_max_mps)
        self.jog_distance_min_m = float(jog_distance_min_m)
        self.jog_lease_min_s = float(jog_lease_min_s)
        self.jog_lease_s = float(jog_lease_s)
        self.jog_lease_max_s = float(jog_lease_max_s)
        self.stroke_m = float(stroke_m)
        self.sim_faults = tuple(sim_faults)


_TOKENS = re.compile(r'["\\\[\]{}]')


def _check_depth(text: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH before json.loads recurses: one linear pass over the structural
    characters, skipping string contents and escapes."""
    depth = 0
    in_str = False
    skip = -1
    for m in _TOKENS.finditer(text):
        i = m.start()
        if i <= skip:
            continue
        ch = text[i]
        if in_str:
            if ch == "\\":
                skip = i + 1
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                raise ProtocolError(f"request line: nested deeper than {MAX_DEPTH} (a request is one flat JSON object)")
        elif ch in "]}":
            depth -= 1


def _parse_int(s: str):
    digits = len(s.lstrip("-"))
    if digits > MAX_INT_DIGITS:
        raise ProtocolError(f"request line: an integer literal of {digits} digits (at most {MAX_INT_DIGITS}): "
                            f"{s[:12]}...")
    return int(s)


def _parse_float(s: str):
    if len(s) > 64:
        raise ProtocolError(f"request line: a number literal of {len(s)} characters (at most 64): {s[:12]}...")
    return float(s)


def _object(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise ProtocolError(f"field {(k if len(k) <= 40 else k[:37] + '...')!r}: given twice (which one was meant?)")
        d[k] = v
    return d


def parse_line(line: bytes | str) -> dict:
    """One request line -> a JSON object (ProtocolError for anything else; never another exception)."""
    if len(line) > MAX_LINE:
        raise ProtocolError(f"request line: {len(line)} bytes, longer than {MAX_LINE}")
    if isinstance(line, bytes):
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"request line: not UTF-8 (byte 0x{line[exc.start]:02x} at offset {exc.start})") from None
    _check_depth(line)
    try:
        req = json.loads(line, parse_int=_parse_int, parse_float=_parse_float, object_pairs_hook=_object)
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"request line: not a JSON line ({exc.msg} at column {exc.colno})") from None
    except RecursionError:  # pragma: no cover - _check_depth refuses it first
        raise ProtocolError("request line: nested too deep") from None
    if not isinstance(req, dict):
        raise ProtocolError(f"request line: expected a JSON object with a 'cmd' field, got {show(req)}")
    return req


def validate(req: dict, lim: Limits) -> tuple[str, dict]:
    """Check a request against the schema and the limits. Returns (cmd, fields) or raises ProtocolError."""
    if "cmd" not in req:
        raise ProtocolError("missing field 'cmd' (one of " + ", ".join(SCHEMA) + ")")
    cmd = req["cmd"]
    if not isinstance(cmd, str) or cmd not in SCHEMA:
        raise ProtocolError(f"field 'cmd': unknown command {show(cmd)} (one of " + ", ".join(SCHEMA) + ")")
    if "id" in req:
        i = req["id"]
        if isinstance(i, bool) or not isinstance(i, (str, int)):
            raise ProtocolError(f"field 'id': expected a string or an integer, got {show(i)}")
        if isinstance(i, str) and len(i) > MAX_ID:
            raise ProtocolError(f"field 'id': a string of {len(i)} characters (at most {MAX_ID})")
    schema = SCHEMA[cmd]
    extra = [k for k in req if k not in schema and k not in ("cmd", "id")]
    if extra:
        allowed = ", ".join(schema) or "none"
        k = extra[0]
        raise ProtocolError(f"field {(k if len(k) <= 40 else k[:37] + '...')!r}: not a field of {cmd!r} (its fields: {allowed})")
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
                raise ProtocolError(f"field {name!r}: expected a string, got {show(v)}")
            if len(v) > MAX_STR:
                raise ProtocolError(f"field {name!r}: a string of {len(v)} characters (at most {MAX_STR})")
            out[name] = v
        elif kind == "bool":
            if not isinstance(v, bool):
                raise ProtocolError(f"field {name!r}: expected true or false, got {show(v)}")
            out[name] = v
    if cmd == "start":
        if not (lim.soft_min_m <= out["to_m"] <= lim.soft_max_m):
            raise ProtocolError(f"field 'to_m': {out['to_m']:g} m is outside the soft limits [{lim.soft_min_m:g}, {lim.soft_max_m:g}] m")
        _in_range("speed_mps", out["speed_mps"], lim.move_speed_min_mps, lim.move_speed_max_mps, "m/s")
    elif cmd == "jog":
        v = out["velocity_mps"]
        if not (lim.jog_speed_min_mps <= abs(v) <= lim.jog_speed_max_mps):
            raise ProtocolError(f"field 'velocity_mps': {v:g} m/s must have {lim.jog_speed_min_mps:g} <= |v| <= "
                                f"{lim.jog_speed_max_mps:g} m/s")
        if "distance_m" in out:
            _in_range("distance_m", out["distance_m"], lim.jog_distance_min_m, lim.stroke_m, "m")
            for k in ("lease_s", "renew"):
                if k in out:
                    raise ProtocolError(f"field {k!r}: only for a continuous jog (without 'distance_m')")
        if "lease_s" in out:
            _in_range("lease_s", out["lease_s"], lim.jog_lease_min_s, lim.jog_lease_max_s, "s")
    elif cmd == "cycle":
        pid = out.get("part_id")
        if pid is not None and not (0 < len(pid) <= MAX_PART_ID and pid.isprintable()):
            raise ProtocolError(f"field 'part_id': {show(pid)} must be 1 to {MAX_PART_ID} printable characters")
        if not out["recipe"]:
            raise ProtocolError("field 'recipe': an empty path")
    elif cmd == "identify":
        if not out["recipe"]:
            raise ProtocolError("field 'recipe': an empty path")
    elif cmd == "sim_param":
        if out["name"] not in SIM_PARAMS:
            raise ProtocolError(f"field 'name': unknown plant parameter {show(out['name'])} (one of " + ", ".join(SIM_PARAMS) + ")")
        _in_range("value", out["value"], 0.0, SIM_PARAM_MAX, "(factor)")
    elif cmd == "sim_fault":
        if out["fault"] not in lim.sim_faults:
            raise ProtocolError(f"field 'fault': unknown fault {show(out['fault'])} (one of " + ", ".join(lim.sim_faults) + ")")
    return cmd, out


def encode_command(code: int, req_id: int, cmd: str, f: dict, lim: Limits, token: int = 0,
                   deadline: float = math.nan) -> bytes:
    """The RT-link record of a validated request (``deadline``: time.monotonic() after which the RT child
    must not act on it; ``token``: the jog a renewal or a jog_end belongs to)."""
    a = b = c = math.nan
    if cmd == "start":
        a, b = f["to_m"], f["speed_mps"]
    elif cmd == "jog":
        a = f["velocity_mps"]
        b = f.get("lease_s", lim.jog_lease_s)
        c = f.get("distance_m", math.nan)
    elif cmd == "sim_param":
        a, b = float(SIM_PARAMS.index(f["name"])), f["value"]
    elif cmd == "sim_fault":
        a = float(lim.sim_faults.index(f["fault"]))
        b = 1.0 if f["on"] else 0.0
    return CMD.pack(code, req_id, token, a, b, c, deadline)


def encode_cycle(req_id: int, recipe, deadline: float, code: int = C_CYCLE) -> bytes:
    """The RT-link record of a press cycle (or, ``code`` C_IDENTIFY, of an identification stroke): the CMD
    header and the pickled, validated Recipe/IdentStroke (ValueError if it would exceed MAX_CYCLE_RECORD)."""
    import pickle

    body = pickle.dumps(recipe, protocol=pickle.HIGHEST_PROTOCOL)
    rec = CMD.pack(code, req_id, 0, math.nan, math.nan, math.nan, deadline) + body
    if len(rec) > MAX_CYCLE_RECORD:
        raise ValueError(f"the compiled recipe is {len(rec)} bytes (at most {MAX_CYCLE_RECORD}): fewer steps or windows")
    return rec


__all__ = [n for n in dir() if n.isupper() or n in ("decode_status", "ProtocolError", "Limits", "parse_line", "validate",
                                                    "encode_command", "encode_cycle", "level_of", "show")]
