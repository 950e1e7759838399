"""The CAN frame map: which frames carry which signals, compiled at start-up into ``struct`` codecs.

A frame map (``config/frames/*.yaml``) lists every frame on the press's CAN segment: its name, 11-bit COB-ID,
direction (``rx``/``tx`` *from the controller's point of view*), kind (``pdo``, or one of the CANopen services
``nmt``, ``sync``, ``heartbeat``, ``emcy``), DLC, period, timeout and signals. Each signal has a start byte
(and a bit, for ``bool`` signals), a wire type, a byte order and a linear scaling to SI units::

    physical [unit] = raw * scale + offset

Scaling to wire units happens only here: everything outside this module is in SI units.

:func:`load_frame_map` validates a file with errors naming the key path (``frames[2].signals[1].start_byte``)
and compiles it into a :class:`FrameMap`, whose frames each hold a :class:`FrameCodec`: generated functions
around one precompiled ``struct.Struct`` per byte order, with ``unpack_from`` on the received payload and
``pack_into`` into a preallocated ``bytearray`` (no cantools, no allocation besides the unpacked tuple in the
1 kHz path; see ``benchmarks/bench_codecs.py``).

Encoding policy (documented here once, tested in ``tests/unit/test_frames.py``): a value is clamped to the
signal's ``min``/``max`` (when given) and to what the wire type can represent, then rounded to the nearest raw
step (ties to even); NaN encodes as physical 0 clamped into the range (for ``u_v`` that is valve null);
``bool`` signals encode truthy values as 1 and NaN as 0 (for ``holding_valve_open``: closed). Decoding never clamps:
out-of-range readings are the plausibility monitors' business. A payload whose length differs from the
frame's DLC is not decoded (``decode_into`` returns False; the backend counts it).

:func:`bus_load` gives the worst-case (maximal bit stuffing) share of the bitrate used by the periodic frames;
a map above :data:`MAX_BUS_LOAD` is refused. :func:`describe` is the text ``pressctl config check`` prints.
``pressctl dbc`` exports a map as a DBC file (``presscontrol/commands/dbc.py``; cantools only there).
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from presscontrol.data import data_path
from presscontrol.errors import ConfigError
from presscontrol.params import from_mapping, param
from presscontrol.yamlio import read_yaml

# --------------------------------------------------------------------------------------------------
# constants

#: the default map (CANopen, one analog I/O node at 1 Mbit/s)
DEFAULT_FRAME_MAP = data_path("config/frames/canopen-aio.yaml")  # the checkout's, or the installed wheel's copy

#: a map whose worst-case load is above this share of the bitrate is refused
MAX_BUS_LOAD = 0.70

#: type -> (struct code, bytes, raw min, raw max); bool is one bit at (start_byte, bit)
SIGNAL_TYPES = {
    "bool": (None, 0, 0, 1),
    "uint8": ("B", 1, 0, 0xFF),
    "int8": ("b", 1, -0x80, 0x7F),
    "uint16": ("H", 2, 0, 0xFFFF),
    "int16": ("h", 2, -0x8000, 0x7FFF),
    "uint32": ("I", 4, 0, 0xFFFFFFFF),
    "int32": ("i", 4, -0x80000000, 0x7FFFFFFF),
    "float32": ("f", 4, -3.4028234663852886e38, 3.4028234663852886e38),
}

FRAME_KINDS = ("pdo", "nmt", "sync", "heartbeat", "emcy")

#: the signals the controller needs, by direction (controller's point of view), and in which frame kind
CONTROLLER_RX_SIGNALS = ("x1_m", "p1_pa", "p2_pa")
CONTROLLER_TX_SIGNALS = ("u_v", "holding_valve_open", "alive")
#: controller signals that had another name (old -> new): a frame map with the old name is told the new one
RENAMED_SIGNALS = {"hold_open": "holding_valve_open"}
#: kind -> (direction, the signals a frame of that kind must have); each kind must appear exactly once
SERVICE_FRAMES = {
    "nmt": ("tx", ("nmt_command", "nmt_node")),
    "sync": ("tx", ()),
    "heartbeat": ("rx", ("nmt_state",)),
    "emcy": ("rx", ("emcy_code",)),
}
#: optional device signals the backend tracks when the map has them
DEVICE_ALIVE_SIGNAL = "dev_alive"
DEVICE_STATUS_SIGNAL = "dev_status"
#: the I/O node's permissive input (the e-stop / safety chain: 1 = closed, the axis may be enabled), if mapped
PERMISSIVE_SIGNAL = "permissive"

# CANopen (CiA 301) NMT commands and states
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL, NMT_RESET_NODE, NMT_RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82
STATE_BOOTUP, STATE_STOPPED, STATE_OPERATIONAL, STATE_PRE_OPERATIONAL = 0, 4, 5, 127
# EMCY error codes used by the simulated device (CiA 301 table 21 + the sensor group of the additional codes)
EMCY_NO_ERROR = 0x0000
EMCY_SENSOR = 0x7300           # + 1 position, + 2 p1, + 3 p2
EMCY_COMMUNICATION = 0x8100    # sent when NMT stop forces the outputs safe
EMCY_RPDO_TIMEOUT = 0x8250     # the command (RPDO) timed out: outputs forced safe
# bits of the simulated device's dev_status byte
DEV_SAFE_STATE = 0x01          # outputs forced safe (command timeout, not operational)
DEV_CMD_TIMEOUT = 0x02         # the command timeout has fired and not yet been cleared by a fresh command
DEV_SENSOR_FAULT = 0x04        # a sensor fault is active
DEV_PERMISSIVE_OPEN = 0x08     # the permissive input (e-stop chain) is open: outputs forced safe by the node

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,31}$")


# --------------------------------------------------------------------------------------------------
# the declarations (validated by params.from_mapping; the reference docs come from them)


@dataclass(frozen=True)
class SignalParams:
    """One signal in a frame: where it sits, its wire type and its scaling to SI units."""

    name: str = param("", "-", "signal name (a C identifier, unique in the map); the controller needs x1_m, p1_pa, p2_pa (rx) and u_v, holding_valve_open, alive (tx)", required=True)
    start_byte: int = param(0, "byte", "first payload byte of the signal (0 = first)", 0, 7)
    bit: int = param(0, "bit", "bool signals: bit within start_byte (0 = least significant); must be 0 for other types", 0, 7)
    type: str = param("uint8", "-", "wire type", choices=tuple(SIGNAL_TYPES), required=True)
    byte_order: str = param("little", "-", "byte order of multi-byte types (CANopen: little)", choices=("little", "big"))
    scale: float = param(1.0, "unit/LSB", "physical = raw * scale + offset; |scale| in [1e-12, 1e12]", -1e12, 1e12)
    offset: float = param(0.0, "unit", "physical value of raw 0", -1e12, 1e12)
    unit: str = param("-", "-", "physical (SI) unit, for documentation and the DBC file")
    min: float | None = param(None, "unit", "lowest physical value (encoding clamps to it; null: what the type allows)", -1e15, 1e15)
    max: float | None = param(None, "unit", "highest physical value (encoding clamps to it; null: what the type allows)", -1e15, 1e15)
    doc: str = param("", "-", "one-line description")

    def check(self):
        out = []
        if not _NAME_RE.match(self.name):
            out.append(("name", self.name, "a signal name: a letter or _, then letters, digits or _ (at most 32)"))
        if abs(self.scale) < 1e-12:
            out.append(("scale", self.scale, "a number with |scale| in [1e-12, 1e12] (physical = raw * scale + offset)"))
        if self.type != "bool" and self.bit != 0:
            out.append(("bit", self.bit, f"0 (a bit offset applies to bool signals only; this one is {self.type})"))
        if self.min is not None and self.max is not None and self.max <= self.min:
            out.append(("max", self.max, f"greater than min ({self.min:g})"))
        if abs(self.scale) >= 1e-12:
            lo, hi = _physical_range(self)
            for key, v in (("min", self.min), ("max", self.max)):
                if v is not None and not (lo - abs(self.scale) * 1e-6 <= v <= hi + abs(self.scale) * 1e-6):
                    out.append((key, v, f"within what {self.type} with scale {self.scale:g} and offset {self.offset:g} can carry: [{lo:g}, {hi:g}] {self.unit}"))
        return out


@dataclass(frozen=True)
class FrameParams:
    """One CAN frame (classic CAN, 11-bit identifier). ``rx``/``tx`` are from the controller's point of view."""

    name: str = param("", "-", "frame name (a C identifier, unique in the map)", required=True)
    id: int = param(-1, "-", "11-bit COB-ID, 0x000..0x7FF (YAML accepts 0x190)", required=True)
    direction: str = param("rx", "-", "rx: the controller receives it (sensors, heartbeat, EMCY); tx: the controller sends it", choices=("rx", "tx"), required=True)
    kind: str = param("pdo", "-", "pdo (process data) or the CANopen service it is", choices=FRAME_KINDS)
    dlc: int = param(8, "byte", "payload length; a received frame of another length is dropped and counted", 0, 8, required=True)
    period_s: float | None = param(None, "s", "transmission period (null: event-driven; not counted in the bus load)", 1e-4, 100.0)
    timeout_s: float | None = param(None, "s", "the receiver treats the frame as lost when none came for this long (>= period_s); required for sensor frames", 1e-4, 100.0)
    signals: tuple[SignalParams, ...] = param([], "-", "the signals in the payload")
    doc: str = param("", "-", "one-line description")

    def check(self):
        out = []
        if not _NAME_RE.match(self.name):
            out.append(("name", self.name, "a frame name: a letter or _, then letters, digits or _ (at most 32)"))
        if not (0 <= self.id <= 0x7FF):
            shown = f"0x{self.id:X}" if self.id >= 0 else "missing"
            out.append(("id", self.id, f"an 11-bit standard CAN identifier 0x000..0x7FF (got {shown})"))
        if self.period_s is not None and self.timeout_s is not None and self.timeout_s < self.period_s:
            out.append(("timeout_s", self.timeout_s, f"at least period_s ({self.period_s:g} s): a timeout shorter than the period fires between good frames"))
        occupied: dict[int, str] = {}
        for i, s in enumerate(self.signals):
            first, nbits = _bit_span(s)
            if first + nbits > 8 * self.dlc:
                last_byte = (first + nbits - 1) // 8
                out.append((f"signals[{i}].start_byte", s.start_byte, f"a signal inside the {self.dlc}-byte payload ({s.name}: {s.type} at byte {s.start_byte} ends in byte {last_byte}; raise dlc or move it)"))
                continue
            for b in range(first, first + nbits):
                if b in occupied:
                    out.append((f"signals[{i}]", s.name, f"a signal not overlapping {occupied[b]!r} (both use payload bit {b}: byte {b // 8}, bit {b % 8})"))
                    break
            for b in range(first, first + nbits):
                occupied.setdefault(b, s.name)
        return out


@dataclass(frozen=True)
class FrameMapParams:
    """A CAN frame map (``config/frames/*.yaml``): the bus, the node and every frame on the segment. A map whose
    worst-case bus load (maximal bit stuffing) exceeds 70 % of the bitrate is refused."""

    description: str = param("", "-", "one line shown by pressctl config check")
    bitrate_bps: int = param(1_000_000, "bit/s", "the segment's bitrate (set with ip link ... bitrate; checked at open where the system shows it)", 10_000, 1_000_000, required=True)
    node_id: int = param(0x10, "-", "CANopen node-id of the I/O node (1..127); heartbeat is 0x700 + node_id", 1, 127, required=True)
    frames: tuple[FrameParams, ...] = param([], "-", "the frames", required=True)

    def check(self):
        return _check_map(self)


def _bit_span(s: SignalParams) -> tuple[int, int]:
    """(first payload bit, number of bits) a signal occupies (bytes counted from 0, bits LSB first)."""
    if s.type == "bool":
        return 8 * s.start_byte + s.bit, 1
    return 8 * s.start_byte, 8 * SIGNAL_TYPES[s.type][1]


def _physical_range(s) -> tuple[float, float]:
    _, _, rmin, rmax = SIGNAL_TYPES[s.type]
    a, b = rmin * s.scale + s.offset, rmax * s.scale + s.offset
    return (a, b) if a <= b else (b, a)


def _check_map(m: FrameMapParams) -> list:
    out = []
    names: dict[str, int] = {}
    ids: dict[int, int] = {}
    sig_where: dict[str, tuple[int, int]] = {}
    for i, f in enumerate(m.frames):
        if f.name in names:
            out.append((f"frames[{i}].name", f.name, f"a frame name not already used by frames[{names[f.name]}]"))
        else:
            names[f.name] = i
        if 0 <= f.id <= 0x7FF:
            if f.id in ids:
                j = ids[f.id]
                out.append((f"frames[{i}].id", f.id, f"an identifier not already used by frames[{j}] ({m.frames[j].name!r}, 0x{f.id:03X})"))
            else:
                ids[f.id] = i
        for k, s in enumerate(f.signals):
            if s.name in sig_where:
                fi, sk = sig_where[s.name]
                out.append((f"frames[{i}].signals[{k}].name", s.name, f"a signal name not already used by frames[{fi}].signals[{sk}] ({m.frames[fi].name!r})"))
            else:
                sig_where[s.name] = (i, k)

    def frame_of(sig):
        return sig_where.get(sig, (None, None))[0]

    # the controller's signals
    for sig, want in [(s, "rx") for s in CONTROLLER_RX_SIGNALS] + [(s, "tx") for s in CONTROLLER_TX_SIGNALS]:
        fi = frame_of(sig)
        if fi is None:
            old = [o for o, new in RENAMED_SIGNALS.items() if new == sig and o in sig_where]
            hint = f" (did you mean to rename {old[0]!r}? it is called {sig!r} now)" if old else ""
            out.append(("frames", sig, f"a signal named {sig!r} in a {want} frame{hint}: the controller needs {', '.join(CONTROLLER_RX_SIGNALS)} (rx) and {', '.join(CONTROLLER_TX_SIGNALS)} (tx); known signals: {', '.join(sig_where) or 'none'}"))
            continue
        f = m.frames[fi]
        if f.direction != want or f.kind != "pdo":
            out.append((f"frames[{fi}].direction", f.direction, f"{want} in a pdo frame: {f.name!r} carries {sig!r}"))
        if want == "rx" and f.timeout_s is None:
            out.append((f"frames[{fi}].timeout_s", None, f"a timeout for the sensor frame {f.name!r} (it carries {sig!r}; freshness is judged by it)"))
        if want == "rx" and f.period_s is None:
            out.append((f"frames[{fi}].period_s", None, f"a period for the sensor frame {f.name!r} (it carries {sig!r})"))
    cmd_frames = {frame_of(s) for s in CONTROLLER_TX_SIGNALS if frame_of(s) is not None}
    if len(cmd_frames) > 1:
        out.append(("frames", sorted(m.frames[i].name for i in cmd_frames), "u_v, holding_valve_open and alive in one frame (one send per cycle)"))
    for s in ("alive", DEVICE_ALIVE_SIGNAL):
        fi = frame_of(s)
        if fi is not None:
            sp = m.frames[fi].signals[sig_where[s][1]]
            if sp.type not in ("uint8", "uint16") or sp.scale != 1.0 or sp.offset != 0.0:
                out.append((f"frames[{fi}].signals[{sig_where[s][1]}].type", sp.type, f"uint8 or uint16 with scale 1 and offset 0 for the counter {s!r}"))
    # the CANopen services the controller and the device use
    for kind, (want, sigs) in SERVICE_FRAMES.items():
        found = [i for i, f in enumerate(m.frames) if f.kind == kind]
        if not found:
            out.append(("frames", kind, f"one frame with kind: {kind} ({want}); kinds present: {', '.join(sorted({f.kind for f in m.frames})) or 'none'}"))
            continue
        for i in found[1:]:
            out.append((f"frames[{i}].kind", kind, f"only one {kind} frame (frames[{found[0]}] is one already)"))
        f = m.frames[found[0]]
        if f.direction != want:
            out.append((f"frames[{found[0]}].direction", f.direction, f"{want} for the {kind} frame"))
        have = {s.name for s in f.signals}
        for sig in sigs:
            if sig not in have:
                out.append((f"frames[{found[0]}].signals", sorted(have), f"a signal named {sig!r} in the {kind} frame"))
        if kind == "nmt" and f.id != 0:
            out.append((f"frames[{found[0]}].id", f.id, "0x000 (the CANopen NMT identifier)"))
        if kind == "heartbeat" and f.id != 0x700 + m.node_id:
            out.append((f"frames[{found[0]}].id", f.id, f"0x{0x700 + m.node_id:03X} (0x700 + node_id 0x{m.node_id:02X})"))
    if not out:
        load = bus_load(m)
        if load > MAX_BUS_LOAD:
            out.append(("bitrate_bps", m.bitrate_bps, f"a bitrate at which the map's worst-case bus load is at most {MAX_BUS_LOAD:.0%} (it is {load:.1%} of {m.bitrate_bps} bit/s: {bus_bits_per_s(m):.0f} bit/s); pack signals into fewer frames, lengthen periods or raise the bitrate"))
    return out


# --------------------------------------------------------------------------------------------------
# bus load


def frame_bits_worst(dlc: int) -> int:
    """Bits on the wire of one classic CAN frame with an 11-bit ID and ``dlc`` data bytes, worst-case stuffing,
    including the 3-bit interframe space: 47 + 8 dlc fixed, plus one stuff bit per 4 bits of the 34 + 8 dlc
    stuffed bits (SOF to CRC) after the first."""
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def bus_bits_per_s(m) -> float:
    return sum(frame_bits_worst(f.dlc) / f.period_s for f in _spec(m).frames if f.period_s)


def bus_load(m, bitrate: float | None = None) -> float:
    """Worst-case share of ``bitrate`` (default: the map's) used by the map's periodic frames (0..1+)."""
    spec = _spec(m)
    return bus_bits_per_s(spec) / float(bitrate or spec.bitrate_bps)


def _spec(m) -> FrameMapParams:
    return m.spec if isinstance(m, FrameMap) else m


# --------------------------------------------------------------------------------------------------
# the compiled map


class Signal:
    """A compiled signal: the declaration plus its raw limits and where the codec puts it."""

    __slots__ = ("name", "frame", "index", "start_byte", "bit", "type", "byte_order", "scale", "offset", "unit",
                 "min", "max", "raw_min", "raw_max", "doc", "nbytes")

    def __init__(self, spec: SignalParams, frame: "Frame", index: int):
        self.name, self.frame, self.index = spec.name, frame, index
        self.start_byte, self.bit, self.type, self.byte_order = spec.start_byte, spec.bit, spec.type, spec.byte_order
        self.scale, self.offset, self.unit, self.min, self.max, self.doc = spec.scale, spec.offset, spec.unit, spec.min, spec.max, spec.doc
        _, self.nbytes, tmin, tmax = SIGNAL_TYPES[spec.type]
        rlo, rhi = float(tmin), float(tmax)
        if spec.min is not None or spec.max is not None:
            plo = -math.inf if spec.min is None else spec.min
            phi = math.inf if spec.max is None else spec.max
            a, b = (plo - spec.offset) / spec.scale, (phi - spec.offset) / spec.scale
            a, b = (a, b) if a <= b else (b, a)
            if spec.type != "float32":
                a = math.ceil(a - 1e-9) if math.isfinite(a) else a
                b = math.floor(b + 1e-9) if math.isfinite(b) else b
            rlo, rhi = max(rlo, a), min(rhi, b)
        self.raw_min, self.raw_max = rlo, rhi

    @property
    def is_float(self) -> bool:
        return self.type == "float32"

    @property
    def is_signed(self) -> bool:
        return self.type.startswith("int") or self.type == "float32"

    @property
    def length_bits(self) -> int:
        return 1 if self.type == "bool" else 8 * self.nbytes

    def physical_limits(self) -> tuple[float, float]:
        """The physical values encode() can produce: [lo, hi]."""
        a, b = self.raw_min * self.scale + self.offset, self.raw_max * self.scale + self.offset
        return (a, b) if a <= b else (b, a)

    def __repr__(self) -> str:
        return f"Signal({self.name!r} in {self.frame.name!r}: {self.type} {self.byte_order} @ byte {self.start_byte} x {self.scale:g} + {self.offset:g} {self.unit})"


class FrameCodec:
    """Precompiled encoder/decoder of one frame's payload.

    Hot path (no allocation besides the unpacked tuple, nothing raises for a well-typed sequence):

    * ``decode_into(data, out) -> bool``: physical values in signal order into the list ``out``; False (and
      ``out`` untouched) when ``len(data) != dlc``.
    * ``encode_into(buf, values)``: ``values`` (a sequence in signal order) into the ``bytearray`` ``buf`` of
      length dlc, with the clamping policy of the module docstring.

    Tools and tests: ``decode(data) -> dict | None``, ``encode(mapping) -> bytes``, ``new_buffer()``. The
    generated source is kept in ``source`` for inspection.
    """

    def __init__(self, frame: "Frame"):
        self.frame = frame
        self.dlc = frame.dlc
        self.names = tuple(s.name for s in frame.signals)
        chunks = _chunks(frame)
        self.formats = tuple((fmt, offset) for fmt, offset, _ in chunks)
        self.source = _codec_source(frame, chunks)
        namespace: dict = {"_round": round}
        for c, (fmt, _, _) in enumerate(chunks):
            namespace[f"_s{c}"] = struct.Struct(fmt)
        exec(compile(self.source, f"<codec {frame.name}>", "exec"), namespace)  # noqa: S102 - generated from a validated map
        self.decode_into = namespace["decode_into"]
        self.encode_into = namespace["encode_into"]

    def new_buffer(self) -> bytearray:
        return bytearray(self.dlc)

    def decode(self, data) -> dict | None:
        out = [0.0] * len(self.names)
        if not self.decode_into(data, out):
            return None
        return dict(zip(self.names, out))

    def encode(self, values) -> bytes:
        """``values``: a mapping name -> physical value (missing signals encode as 0) or a sequence."""
        if isinstance(values, dict):
            unknown = set(values) - set(self.names)
            if unknown:
                raise KeyError(f"frame {self.frame.name!r} has no signal(s) {sorted(unknown)}; it has {list(self.names)}")
            values = [values.get(n, 0.0) for n in self.names]
        buf = self.new_buffer()
        self.encode_into(buf, values)
        return bytes(buf)


def _chunks(frame):
    """How the non-bool signals are packed: a list of (struct format, byte offset, signals). One chunk per frame
    when every multi-byte signal has the same byte order; one chunk per signal when orders are mixed (a struct
    has one byte order, and its pad bytes would overwrite the other order's fields)."""
    sigs = sorted((s for s in frame.signals if s.type != "bool"), key=lambda s: s.start_byte)
    orders = {s.byte_order for s in sigs if s.nbytes > 1}
    if len(orders) > 1:
        return [((">" if s.byte_order == "big" else "<") + SIGNAL_TYPES[s.type][0], s.start_byte, [s]) for s in sigs]
    if not sigs:
        return []
    order = ">" if orders == {"big"} else "<"
    fmt, pos = order, sigs[0].start_byte
    for s in sigs:
        if s.start_byte > pos:
            fmt += f"{s.start_byte - pos}x"
        fmt += SIGNAL_TYPES[s.type][0]
        pos = s.start_byte + s.nbytes
    return [(fmt, sigs[0].start_byte, sigs)]


def _lit(x: float) -> str:
    if x == math.inf:
        return "float('inf')"
    if x == -math.inf:
        return "float('-inf')"
    return repr(float(x))


def _codec_source(frame, chunks) -> str:
    bools = [s for s in frame.signals if s.type == "bool"]
    dec = ["def decode_into(data, out):", f"    if len(data) != {frame.dlc}:", "        return False"]
    enc = ["def encode_into(buf, v):"]
    for c, (_, offset, sigs) in enumerate(chunks):
        raws = [f"r{s.index}" for s in sigs]
        dec.append(f"    {', '.join(raws)}, = _s{c}.unpack_from(data, {offset})")
        for s in sigs:
            expr = f"r{s.index}"
            if s.scale != 1.0:
                expr += f" * {_lit(s.scale)}"
            if s.offset != 0.0:
                expr += f" + {_lit(s.offset)}"
            dec.append(f"    out[{s.index}] = {expr}")
    for s in bools:
        dec.append(f"    out[{s.index}] = (data[{s.start_byte}] >> {s.bit}) & 1")
    dec.append("    return True")

    for c, (_, offset, sigs) in enumerate(chunks):
        for s in sigs:
            i = s.index
            enc.append(f"    x = v[{i}]")
            enc.append("    if x != x:")           # NaN -> physical 0, then clamped into range
            enc.append("        x = 0.0")
            expr = "x"
            if s.offset != 0.0:
                expr = f"(x - {_lit(s.offset)})"
            if s.scale != 1.0:
                expr = f"{expr} * {_lit(1.0 / s.scale)}"
            enc.append(f"    r = {expr}")
            enc.append(f"    if r > {_lit(s.raw_max)}:")
            enc.append(f"        r = {_lit(s.raw_max)}")
            enc.append(f"    elif r < {_lit(s.raw_min)}:")
            enc.append(f"        r = {_lit(s.raw_min)}")
            enc.append(f"    r{i} = r" if s.is_float else f"    r{i} = _round(r)")
        enc.append(f"    _s{c}.pack_into(buf, {offset}, {', '.join(f'r{s.index}' for s in sigs)})")
    by_byte: dict[int, list] = {}
    for s in bools:
        by_byte.setdefault(s.start_byte, []).append(s)
    for byte, sigs in sorted(by_byte.items()):
        for s in sigs:
            enc.append(f"    x = v[{s.index}]")
            enc.append(f"    b{s.index} = {1 << s.bit} if (x == x and x) else 0")
        # the bits of this byte no signal uses are written as 0
        enc.append(f"    buf[{byte}] = {' | '.join(f'b{s.index}' for s in sigs)}")
    if len(enc) == 1:
        enc.append("    pass")
    return "\n".join(dec) + "\n\n" + "\n".join(enc) + "\n"


class Frame:
    """A compiled frame: the declaration, its compiled signals and its codec."""

    def __init__(self, spec: FrameParams, index: int):
        self.spec = spec
        self.index = index
        self.name, self.id, self.direction, self.kind, self.dlc = spec.name, spec.id, spec.direction, spec.kind, spec.dlc
        self.period_s, self.timeout_s, self.doc = spec.period_s, spec.timeout_s, spec.doc
        self.signals = tuple(Signal(s, self, i) for i, s in enumerate(spec.signals))
        self.by_name = {s.name: s for s in self.signals}
        self.codec = FrameCodec(self)

    @property
    def bits_worst(self) -> int:
        return frame_bits_worst(self.dlc)

    def __repr__(self) -> str:
        return f"Frame({self.name!r}, 0x{self.id:03X}, {self.direction}, {self.kind}, dlc {self.dlc})"


class FrameMap:
    """A validated, compiled frame map. Look-ups: ``frames``, ``by_name``, ``by_id``, ``signal(name)``,
    ``service(kind)``; the controller's frames: ``sensor_frames`` (rx frames carrying x1_m/p1_pa/p2_pa) and
    ``command_frame`` (the tx frame with u_v, holding_valve_open, alive)."""

    def __init__(self, spec: FrameMapParams, source: str | None = None):
        self.spec = spec
        self.source = source
        self.description = spec.description
        self.bitrate_bps = spec.bitrate_bps
        self.node_id = spec.node_id
        self.frames = tuple(Frame(f, i) for i, f in enumerate(spec.frames))
        self.by_name = {f.name: f for f in self.frames}
        self.by_id = {f.id: f for f in self.frames}
        self.signals = {s.name: s for f in self.frames for s in f.signals}
        self.command_frame = self.signals["u_v"].frame
        seen = []
        for n in CONTROLLER_RX_SIGNALS:
            f = self.signals[n].frame
            if f not in seen:
                seen.append(f)
        self.sensor_frames = tuple(seen)

    def signal(self, name: str) -> Signal:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"frame map {self.source or ''} has no signal {name!r}; it has {', '.join(self.signals)}") from None

    def service(self, kind: str) -> Frame | None:
        for f in self.frames:
            if f.kind == kind:
                return f
        return None

    def frames_for(self, direction: str) -> tuple[Frame, ...]:
        return tuple(f for f in self.frames if f.direction == direction)

    @property
    def rx_ids(self) -> tuple[int, ...]:
        return tuple(f.id for f in self.frames_for("rx"))

    @property
    def tx_ids(self) -> tuple[int, ...]:
        return tuple(f.id for f in self.frames_for("tx"))

    @property
    def cycle_s(self) -> float | None:
        """The SYNC period (the control cycle), if the SYNC frame declares one."""
        sync = self.service("sync")
        return sync.period_s if sync is not None else None

    def bus_load(self, bitrate: float | None = None) -> float:
        return bus_load(self, bitrate)


# --------------------------------------------------------------------------------------------------
# loading


def parse_frame_map(data, source: str | None = None) -> FrameMap:
    """Validate a mapping (the parsed YAML) and compile it; ConfigError lists every problem with its key path."""
    try:
        spec = from_mapping(FrameMapParams, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=source) from None
    return FrameMap(spec, source)


def load_frame_map(path=None) -> FrameMap:
    """Load, validate and compile a frame map file (default: ``config/frames/canopen-aio.yaml``)."""
    path = Path(path) if path is not None else DEFAULT_FRAME_MAP
    data = read_yaml(path)
    return parse_frame_map(data, source=str(path))


def describe(m: FrameMap) -> str:
    """Frames, periods and the worst-case bus load, as ``pressctl config check`` prints it."""
    spec = _spec(m)
    total = bus_bits_per_s(spec)
    lines = [f"{spec.description or 'frame map'}: node 0x{spec.node_id:02X}, {len(spec.frames)} frames, "
             f"bitrate {spec.bitrate_bps} bit/s",
             f"{'frame':<14} {'id':>5} {'dir':<3} {'kind':<9} {'dlc':>3} {'period':>8} {'timeout':>8} {'bits':>4} {'load':>6}  signals"]
    for f in spec.frames:
        per = f"{f.period_s * 1e3:g} ms" if f.period_s else "event"
        tmo = f"{f.timeout_s * 1e3:g} ms" if f.timeout_s else "-"
        bits = frame_bits_worst(f.dlc)
        load = f"{bits / f.period_s / spec.bitrate_bps:.1%}" if f.period_s else "-"
        sigs = ", ".join(s.name for s in f.signals)
        lines.append(f"{f.name:<14} 0x{f.id:03X} {f.direction:<3} {f.kind:<9} {f.dlc:>3} {per:>8} {tmo:>8} {bits:>4} {load:>6}  {sigs}")
    verdict = "ok" if total / spec.bitrate_bps <= MAX_BUS_LOAD else "REFUSED"
    lines.append(f"bus load (worst-case bit stuffing): {total / spec.bitrate_bps:.1%} of {spec.bitrate_bps} bit/s "
                 f"({total:.0f} bit/s; limit {MAX_BUS_LOAD:.0%}): {verdict}")
    return "\n".join(lines)


__all__ = [
    "DEFAULT_FRAME_MAP", "MAX_BUS_LOAD", "SIGNAL_TYPES", "FrameMapParams", "FrameParams", "SignalParams",
    "FrameMap", "Frame", "Signal", "FrameCodec", "load_frame_map", "parse_frame_map", "bus_load",
    "frame_bits_worst", "describe",
]
