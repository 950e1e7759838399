"""The cycle's frame map from the nodes' PDO configuration, so that the two cannot disagree.

:func:`derive_frames` turns the configured PDOs (and each node's heartbeat and EMCY) into
:class:`presscontrol.frames.FrameParams`: a node's TPDO is an ``rx`` frame of the controller, an RPDO a
``tx`` frame; signal positions follow the mapping order, wire types come from the EDS data types, scaling
from the configuration. :func:`derive_frame_map` compiles them into a :class:`~presscontrol.frames.FrameMap`
with the same struct codecs the 1 kHz path uses. :func:`check_frame_map` validates an existing frame map
file (``config/frames/*.yaml``) against the nodes: every PDO frame of the map must be a configured PDO with
the same COB-ID, DLC and signal layout, and every configured PDO carrying a signal must be in the map.
"""

from __future__ import annotations

import canopen.objectdictionary as cod

from presscontrol.errors import ConfigError
from presscontrol.frames import MAX_BUS_LOAD, FrameMap, FrameMapParams, FrameParams, SignalParams, bus_load

from .params import CanopenConfig, mapped_variable

#: EDS data type -> frame-map wire type
WIRE_TYPES = {
    cod.BOOLEAN: "uint8", cod.INTEGER8: "int8", cod.UNSIGNED8: "uint8", cod.INTEGER16: "int16",
    cod.UNSIGNED16: "uint16", cod.INTEGER32: "int32", cod.UNSIGNED32: "uint32", cod.REAL32: "float32",
}


def _pdo_frames(cfg: CanopenConfig) -> list[tuple[FrameParams, str]]:
    out, problems = [], []
    sync = cfg.params.sync_period_s
    for i, n in enumerate(cfg.nodes):
        od = cfg.ods[n.node_id]
        for key, direction in (("tpdos", "rx"), ("rpdos", "tx")):
            for j, p in enumerate(getattr(n, key)):
                where = f"nodes[{i}].{key}[{j}]"
                signals, pos = [], 0
                for k, e in enumerate(p.entries):
                    var = mapped_variable(od, e.index, e.subindex)
                    nbytes = len(var) // 8
                    wire = WIRE_TYPES.get(var.data_type)
                    if wire is None and (e.signal or e.bits):
                        problems.append((f"{where}.entries[{k}].index", f"0x{e.index:04X}:{e.subindex}",
                                         f"an object of a type the frame map carries (integer or REAL32; {var.name!r} is type 0x{var.data_type:X})"))
                    if e.signal:
                        signals.append(SignalParams(name=e.signal, start_byte=pos, type=wire or "uint8", scale=e.scale,
                                                    offset=e.offset, unit=e.unit, min=e.min, max=e.max,
                                                    doc=e.doc or f"{n.name} 0x{e.index:04X}:{e.subindex} {var.name}"))
                    for b in e.bits:
                        signals.append(SignalParams(name=b.signal, start_byte=pos + b.bit // 8, bit=b.bit % 8, type="bool",
                                                    doc=f"{n.name} 0x{e.index:04X}:{e.subindex} bit {b.bit}"))
                    pos += nbytes
                tt = p.transmission_type
                period = p.period_s if tt >= 254 else sync * tt
                prefix = "tpdo" if key == "tpdos" else "rpdo"
                out.append((FrameParams(name=f"{n.name}_{prefix}{p.number}", id=n.cob_id(key[:4], p), direction=direction,
                                        kind="pdo", dlc=pos, period_s=period, timeout_s=max(p.timeout_s, period),
                                        signals=tuple(signals), doc=p.doc or f"{n.name} {prefix.upper()}{p.number}"), where))
    if problems:
        raise ConfigError(problems, source=cfg.source)
    return out


def derive_frames(cfg: CanopenConfig) -> list[FrameParams]:
    """Every frame of the cycle: NMT, SYNC, the PDOs, and each node's EMCY and heartbeat."""
    frames = [
        FrameParams(name="nmt", id=0x000, direction="tx", kind="nmt", dlc=2, doc="NMT node control", signals=(
            SignalParams(name="nmt_command", start_byte=0, type="uint8"), SignalParams(name="nmt_node", start_byte=1, type="uint8"))),
        FrameParams(name="sync", id=0x080, direction="tx", kind="sync", dlc=0, period_s=cfg.params.sync_period_s, doc="SYNC: the control cycle"),
    ]
    frames += [f for f, _ in _pdo_frames(cfg)]
    for n in cfg.nodes:
        frames.append(FrameParams(name=f"{n.name}_emcy", id=0x80 + n.node_id, direction="rx", kind="emcy", dlc=8,
                                  doc=f"EMCY of {n.name}", signals=(
                                      SignalParams(name=f"{n.name}_emcy_code", start_byte=0, type="uint16"),
                                      SignalParams(name=f"{n.name}_emcy_register", start_byte=2, type="uint8"))))
        frames.append(FrameParams(name=f"{n.name}_heartbeat", id=0x700 + n.node_id, direction="rx", kind="heartbeat", dlc=1,
                                  period_s=n.heartbeat_producer_s, timeout_s=n.heartbeat_consumer_s,
                                  doc=f"heartbeat of {n.name}", signals=(SignalParams(name=f"{n.name}_nmt_state", start_byte=0, type="uint8"),)))
    return frames


def derive_frame_map(cfg: CanopenConfig) -> FrameMap:
    """The compiled frame map of the configured nodes (same codecs as a map file). Each frame is checked as
    frames.py checks a file's frames (signals inside the payload, no overlaps, names, unique IDs); the
    one-node rules of a map file (one heartbeat, one command frame) do not apply to several nodes."""
    frames = derive_frames(cfg)
    problems, ids = [], {}
    for _i, f in enumerate(frames):
        for sub, value, expected in f.check():
            problems.append((f"{f.name}.{sub}", value, expected))
        if f.id in ids:
            problems.append((f"{f.name}.id", f"0x{f.id:03X}", f"an identifier not already used by {ids[f.id]}"))
        ids.setdefault(f.id, f.name)
    load = bus_load(FrameMapParams(bitrate_bps=cfg.params.bitrate_bps, frames=tuple(frames)))
    if load > MAX_BUS_LOAD:
        problems.append(("bitrate_bps", cfg.params.bitrate_bps, f"a bitrate at which the nodes' PDOs take at most {MAX_BUS_LOAD:.0%} of the bus (they take {load:.1%}); pack signals, lengthen periods or raise the bitrate"))
    if problems:
        raise ConfigError(problems, source=cfg.source)
    node = cfg.nodes[0].node_id
    spec = FrameMapParams(description=f"derived from {cfg.source or 'the CANopen configuration'}: "
                          + ", ".join(f"{n.name} 0x{n.node_id:02X}" for n in cfg.nodes),
                          bitrate_bps=cfg.params.bitrate_bps, node_id=node, frames=tuple(frames))
    return FrameMap(spec, source=cfg.source)


def _layout(frame) -> list[tuple]:
    return sorted((s.name, s.start_byte, s.bit, s.type, round(s.scale, 15), round(s.offset, 12)) for s in frame.signals)


def check_frame_map(frame_map: FrameMap, cfg: CanopenConfig) -> list:
    """Problems (path, value, expected) between a frame map and the nodes' PDO configuration; [] when they agree."""
    problems = []
    derived = {f.id: (f, where) for f, where in _pdo_frames(cfg)}
    for f in frame_map.frames:
        if f.kind != "pdo":
            continue
        src = frame_map.source or "frame map"
        if f.id not in derived:
            problems.append((f"{src}: frames[{f.index}] ({f.name})", f"0x{f.id:03X}",
                             f"the COB-ID of a configured PDO ({', '.join(f'0x{i:03X}' for i in sorted(derived))})"))
            continue
        d, where = derived[f.id]
        want_dir = d.direction
        if f.direction != want_dir:
            problems.append((f"{src}: frames[{f.index}] ({f.name}).direction", f.direction, f"{want_dir} as {where} is"))
        if f.dlc != d.dlc:
            problems.append((f"{src}: frames[{f.index}] ({f.name}).dlc", f.dlc, f"{d.dlc}: the length of the mapping {where}"))
        got = _layout(f)
        want = sorted((s.name, s.start_byte, s.bit, s.type, round(s.scale, 15), round(s.offset, 12)) for s in d.signals)
        if got != want:
            problems.append((f"{src}: frames[{f.index}] ({f.name}).signals", got, f"{want}, as mapped by {where}"))
    have = {f.id for f in frame_map.frames}
    for cob, (d, where) in derived.items():
        if d.signals and cob not in have:
            problems.append((where, f"0x{cob:03X}", f"a frame in {frame_map.source or 'the frame map'} for this PDO (it carries {', '.join(s.name for s in d.signals)})"))
    return problems
