"""The ``canopen`` configuration: the bus and the nodes on it (node-id, profile, EDS/DCF file, expected
identity, heartbeat times, PDO mapping, extra SDO settings).

Declared with :func:`presscontrol.params.param` like every configuration; :func:`load_canopen_config` reads a
file (``config/canopen/*.yaml``) and, besides the per-key checks, checks each node against its EDS file
(every mapped object exists, may be PDO-mapped, a PDO fits 8 bytes) with errors naming the key path
(``nodes[1].tpdos[0].entries[2].index``).

Units: times in s (written to the devices in their units: 0x1017 and 0x1016 in ms), everything else as the
object dictionary has it. A mapped entry's ``signal`` names the frame-map signal it carries, with the linear
scaling ``physical [unit] = raw * scale + offset`` to SI units, exactly as in ``config/frames/*.yaml``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from presscontrol.errors import ConfigError
from presscontrol.params import from_mapping, param
from presscontrol.yamlio import read_yaml

PROFILES = ("valve_cia408", "transducer_cia404", "io_cia401")
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,31}$")
#: the directory ``eds:`` paths are also looked up in (besides the configuration file's own directory)
REPO_ROOT = Path(__file__).resolve().parent.parent.parent


@dataclass(frozen=True)
class BitParams:
    """One bool signal carried by one bit of a mapped (digital) object."""

    bit: int = param(0, "bit", "bit of the mapped object (0 = least significant)", 0, 31, required=True)
    signal: str = param("", "-", "frame-map signal name of this bit", required=True)


@dataclass(frozen=True)
class EntryParams:
    """One object mapped into a PDO, in mapping order (the first entry starts at payload byte 0)."""

    index: int = param(0, "-", "object index, 0x1000..0xFFFF (YAML accepts 0x6300)", 0x1000, 0xFFFF, required=True)
    subindex: int = param(0, "-", "object sub-index", 0, 255)
    signal: str = param("", "-", "frame-map signal carried by the whole object ('' when only bits are used or the object is not used by the controller)")
    scale: float = param(1.0, "unit/LSB", "physical = raw * scale + offset", -1e12, 1e12)
    offset: float = param(0.0, "unit", "physical value of raw 0", -1e12, 1e12)
    unit: str = param("-", "-", "physical (SI) unit of the signal")
    min: float | None = param(None, "unit", "lowest physical value (encoding clamps to it)", -1e15, 1e15)
    max: float | None = param(None, "unit", "highest physical value (encoding clamps to it)", -1e15, 1e15)
    bits: tuple[BitParams, ...] = param([], "-", "bool signals carried by single bits of this object")
    doc: str = param("", "-", "one-line description")

    def check(self):
        out = []
        if self.signal and not _NAME_RE.match(self.signal):
            out.append(("signal", self.signal, "a signal name: a letter or _, then letters, digits or _ (at most 32)"))
        if self.signal and self.bits:
            out.append(("bits", [b.signal for b in self.bits], f"no bit signals when the whole object is the signal {self.signal!r}"))
        if abs(self.scale) < 1e-12:
            out.append(("scale", self.scale, "a number with |scale| in [1e-12, 1e12]"))
        return out


@dataclass(frozen=True)
class PdoParams:
    """One PDO of a node: its number, COB-ID, transmission type and mapping. TPDOs are sent by the node
    (received by the controller), RPDOs received by the node."""

    number: int = param(1, "-", "PDO number 1..4 (TPDO1: 0x1800/0x1A00, RPDO1: 0x1400/0x1600)", 1, 4, required=True)
    cob_id: int | None = param(None, "-", "11-bit COB-ID (null: the CiA 301 default, 0x180/0x200 + 0x100 (number-1) + node-id)", 0x081, 0x7FF)
    transmission_type: int = param(1, "-", "CiA 301 transmission type: 1..240 synchronous (every n-th SYNC), 254/255 event-driven", 0, 255)
    period_s: float | None = param(None, "s", "event-driven PDOs: the period the controller expects (synchronous ones: SYNC period x transmission type)", 1e-4, 100.0)
    timeout_s: float = param(0.005, "s", "the receiver treats the PDO as lost when none came for this long", 1e-4, 100.0)
    entries: tuple[EntryParams, ...] = param([], "-", "the mapped objects in order (at most 8, at most 64 bits)", required=True)
    doc: str = param("", "-", "one-line description")

    def check(self):
        out = []
        if not self.entries:
            out.append(("entries", [], "at least one mapped object"))
        if len(self.entries) > 8:
            out.append(("entries", f"{len(self.entries)} entries", "at most 8 mapped objects"))
        if 1 <= self.transmission_type <= 240 or self.transmission_type in (254, 255):
            pass
        else:
            out.append(("transmission_type", self.transmission_type, "1..240 (synchronous) or 254/255 (event-driven); acyclic 0 and RTR 252/253 are not used by the cycle"))
        if self.transmission_type >= 254 and self.period_s is None:
            out.append(("period_s", None, "a period for an event-driven PDO (transmission type 254/255)"))
        return out


@dataclass(frozen=True)
class SdoWriteParams:
    """An SDO download at start-up (device mode, fault reaction, hold setpoint ...), written after the PDO
    mapping and read back."""

    index: int = param(0, "-", "object index", 0x1000, 0xFFFF, required=True)
    subindex: int = param(0, "-", "object sub-index", 0, 255)
    value: int = param(0, "-", "raw value (integer objects)", -(1 << 31), (1 << 32) - 1, required=True)
    doc: str = param("", "-", "why it is written")


@dataclass(frozen=True)
class NodeParams:
    """One CANopen node: what it must be (identity), how to set it up and what it carries."""

    name: str = param("", "-", "node name used in messages (a C identifier)", required=True)
    node_id: int = param(1, "-", "CANopen node-id 1..127", 1, 127, required=True)
    profile: str = param("io_cia401", "-", "device profile", choices=PROFILES, required=True)
    eds: str = param("", "-", "EDS or DCF file (relative to this file's directory or to the repository)", required=True)
    vendor_id: int = param(0, "-", "expected identity 0x1018:1 vendor-ID", 0, 0xFFFFFFFF, required=True)
    product_code: int = param(0, "-", "expected identity 0x1018:2 product code", 0, 0xFFFFFFFF, required=True)
    revision: int | None = param(None, "-", "expected identity 0x1018:3 revision number (null: any)", 0, 0xFFFFFFFF)
    heartbeat_producer_s: float = param(0.1, "s", "the node's heartbeat period, written to 0x1017 (ms)", 0.001, 65.535, required=True)
    heartbeat_consumer_s: float = param(0.35, "s", "the controller declares the node lost when no heartbeat came for this long (> heartbeat_producer_s)", 0.002, 100.0, required=True)
    master_heartbeat_timeout_s: float = param(0.0, "s", "written to the node's 0x1016:1 (consumer of the controller's heartbeat; 0: off)", 0.001, 65.535, zero_ok=True)
    tpdos: tuple[PdoParams, ...] = param([], "-", "PDOs the node sends (the controller receives)")
    rpdos: tuple[PdoParams, ...] = param([], "-", "PDOs the node receives (the controller sends)")
    sdo_writes: tuple[SdoWriteParams, ...] = param([], "-", "further objects written at start-up, in order")
    doc: str = param("", "-", "one-line description")

    def check(self):
        out = []
        if not _NAME_RE.match(self.name):
            out.append(("name", self.name, "a node name: a letter or _, then letters, digits or _ (at most 32)"))
        if self.heartbeat_consumer_s <= self.heartbeat_producer_s:
            out.append(("heartbeat_consumer_s", self.heartbeat_consumer_s, f"more than heartbeat_producer_s ({self.heartbeat_producer_s:g} s); 2-3.5 x is usual"))
        for key, pdos in (("tpdos", self.tpdos), ("rpdos", self.rpdos)):
            seen = {}
            for i, p in enumerate(pdos):
                if p.number in seen:
                    out.append((f"{key}[{i}].number", p.number, f"a PDO number not already used by {key}[{seen[p.number]}]"))
                seen.setdefault(p.number, i)
        return out

    def cob_id(self, direction: str, pdo: PdoParams) -> int:
        """The PDO's COB-ID: configured, or the CiA 301 default. ``direction``: 'tpdo' or 'rpdo'."""
        if pdo.cob_id is not None:
            return pdo.cob_id
        base = 0x180 if direction == "tpdo" else 0x200
        return base + 0x100 * (pdo.number - 1) + self.node_id


@dataclass(frozen=True)
class CanopenParams:
    """The CANopen network: the bus (python-can interface and channel; null: python-can's own configuration,
    ``~/can.conf`` / ``CAN_INTERFACE`` / ``CAN_CHANNEL``), the controller's own services and the nodes."""

    interface: str | None = param(None, "-", "python-can interface name (socketcan, pcan, kvaser, virtual, ...; null: python-can's configuration)")
    channel: str | None = param(None, "-", "python-can channel (can0, PCAN_USBBUS1, ...; null: python-can's configuration)")
    bitrate_bps: int = param(1_000_000, "bit/s", "bitrate passed to interfaces that set it (socketcan does not: ip link)", 10_000, 1_000_000)
    sync_period_s: float = param(0.001, "s", "the SYNC period (the control cycle)", 1e-4, 1.0)
    master_node_id: int = param(0x7F, "-", "node-id of the controller's own heartbeat (0x700 + id), consumed by nodes with master_heartbeat_timeout_s", 1, 127)
    master_heartbeat_s: float = param(0.05, "s", "the controller's heartbeat period", 0.001, 65.535)
    sdo_timeout_s: float = param(0.3, "s", "an SDO request unanswered for this long fails (a missing node)", 0.01, 10.0)
    boot_timeout_s: float = param(2.0, "s", "set-up waits this long for a node that has not answered yet", 0.0, 60.0, zero_ok=True)
    nodes: tuple[NodeParams, ...] = param([], "-", "the nodes on the bus", required=True)

    def check(self):
        out = []
        if not self.nodes:
            out.append(("nodes", [], "at least one node"))
        ids, names, sigs, cobs = {}, {}, {}, {}
        for i, n in enumerate(self.nodes):
            if n.node_id in ids:
                out.append((f"nodes[{i}].node_id", n.node_id, f"a node-id not already used by nodes[{ids[n.node_id]}] ({self.nodes[ids[n.node_id]].name})"))
            ids.setdefault(n.node_id, i)
            if n.node_id == self.master_node_id:
                out.append((f"nodes[{i}].node_id", n.node_id, f"a node-id other than master_node_id (0x{self.master_node_id:02X})"))
            if n.name in names:
                out.append((f"nodes[{i}].name", n.name, f"a name not already used by nodes[{names[n.name]}]"))
            names.setdefault(n.name, i)
            for key in ("tpdos", "rpdos"):
                for j, p in enumerate(getattr(n, key)):
                    where = f"nodes[{i}].{key}[{j}]"
                    cob = n.cob_id(key[:4], p)
                    if cob in cobs:
                        out.append((f"{where}.cob_id", cob, f"a COB-ID not already used by {cobs[cob]} (0x{cob:03X})"))
                    cobs.setdefault(cob, where)
                    for k, e in enumerate(p.entries):
                        for s in ([e.signal] if e.signal else []) + [b.signal for b in e.bits]:
                            if s in sigs:
                                out.append((f"{where}.entries[{k}]", s, f"a signal not already carried by {sigs[s]}"))
                            sigs.setdefault(s, f"{where}.entries[{k}]")
        return out


@dataclass(frozen=True)
class DevicesParams:
    """The press configuration's ``devices:`` section: which device configuration the ``canopen`` backend
    (``pressctl run --backend canopen``, ``pressd --backend canopen``) sets up and runs."""

    canopen: str | None = param(None, "-", "CANopen configuration (config/canopen/*.yaml: bus and nodes), relative to "
                                "this file; used by --backend canopen (null: none)")


class CanopenConfig:
    """A validated configuration with each node's object dictionary loaded from its EDS/DCF file."""

    def __init__(self, params: CanopenParams, source: str | None, ods: dict, eds_paths: dict):
        self.params, self.source, self.ods, self.eds_paths = params, source, ods, eds_paths
        self.nodes = params.nodes

    def node(self, name_or_id):
        for n in self.nodes:
            if n.name == name_or_id or n.node_id == name_or_id:
                return n
        raise KeyError(f"no node {name_or_id!r}; nodes: {', '.join(f'{n.name} (0x{n.node_id:02X})' for n in self.nodes)}")


def _resolve_eds(text: str, base: Path | None) -> Path | None:
    p = Path(text)
    candidates = [p] if p.is_absolute() else [*(base / p for base in ([base] if base else [])), REPO_ROOT / p]
    for c in candidates:
        if os.path.isfile(c):  # (never OSError: a name too long is no file)
            return c
    return None


def mapped_variable(od, index: int, subindex: int):
    """The object dictionary variable at index:subindex, or None."""
    import canopen.objectdictionary as cod

    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, cod.ODVariable):
        return obj if subindex == 0 else None
    try:
        return obj[subindex]
    except KeyError:
        return None


def _check_against_od(params: CanopenParams, ods: dict) -> list:
    out = []
    for i, n in enumerate(params.nodes):
        od = ods.get(n.node_id)
        if od is None:
            continue
        for key, writable_by_node in (("tpdos", False), ("rpdos", True)):
            for j, p in enumerate(getattr(n, key)):
                bits = 0
                for k, e in enumerate(p.entries):
                    where = f"nodes[{i}].{key}[{j}].entries[{k}]"
                    var = mapped_variable(od, e.index, e.subindex)
                    if var is None:
                        out.append((f"{where}.index", f"0x{e.index:04X}:{e.subindex}", f"an object in {n.eds} (node {n.name})"))
                        continue
                    if not var.pdo_mappable:
                        out.append((f"{where}.index", f"0x{e.index:04X}:{e.subindex}", f"a PDO-mappable object ({var.name!r} in {n.eds} is not)"))
                    if writable_by_node and not var.writable:
                        out.append((f"{where}.index", f"0x{e.index:04X}:{e.subindex}", f"a writable object for an RPDO ({var.name!r} is read-only)"))
                    if len(var) % 8 and not e.bits:
                        out.append((f"{where}.index", f"0x{e.index:04X}:{e.subindex}", "a whole-byte object (a BOOLEAN needs bits: mapping)"))
                    for b, bp in enumerate(e.bits):
                        if bp.bit >= len(var):
                            out.append((f"{where}.bits[{b}].bit", bp.bit, f"a bit of the {len(var)}-bit object {var.name!r}"))
                    bits += len(var)
                if bits > 64:
                    out.append((f"nodes[{i}].{key}[{j}].entries", f"{bits} bits", "at most 64 bits (8 bytes) in one PDO"))
            for s, w in enumerate(n.sdo_writes):
                if mapped_variable(od, w.index, w.subindex) is None:
                    out.append((f"nodes[{i}].sdo_writes[{s}].index", f"0x{w.index:04X}:{w.subindex}", f"an object in {n.eds} (node {n.name})"))
    return out


def parse_canopen_config(data, source: str | None = None, base: Path | None = None) -> CanopenConfig:
    """Validate a mapping and load each node's EDS/DCF file; ConfigError lists every problem with its path."""
    import canopen

    try:
        params = from_mapping(CanopenParams, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=source) from None
    problems, ods, paths = [], {}, {}
    for i, n in enumerate(params.nodes):
        path = _resolve_eds(n.eds, base)
        if path is None:
            problems.append((f"nodes[{i}].eds", n.eds, f"an EDS/DCF file that exists (looked in {base or '.'} and {REPO_ROOT})"))
            continue
        try:
            ods[n.node_id] = canopen.import_od(str(path), n.node_id)
        except Exception as exc:  # noqa: BLE001 - a malformed EDS file is bad input: report it with the key
            problems.append((f"nodes[{i}].eds", n.eds, f"an EDS/DCF file canopen can read ({type(exc).__name__}: {exc})"))
            continue
        paths[n.node_id] = path
    problems += _check_against_od(params, ods)
    if problems:
        raise ConfigError(problems, source=source)
    return CanopenConfig(params, source, ods, paths)


def load_canopen_config(path) -> CanopenConfig:
    path = Path(path)
    return parse_canopen_config(read_yaml(path), source=str(path), base=path.parent)
