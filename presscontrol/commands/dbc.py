"""``pressctl dbc [--frame-map FILE] [--out FILE]``: export a frame map as a DBC file (for candump, SavvyCAN,
cantools users). cantools is imported here only; the 1 kHz path uses the struct codecs of
:mod:`presscontrol.frames`.

Nodes: ``PressCtl`` (the controller: sends the tx frames) and ``IoNode`` (the CANopen node: sends the rx frames).
Signals keep their names, SI units, scale/offset and min/max; cycle times go into ``GenMsgCycleTime`` [ms].
"""

from __future__ import annotations

import sys

CONTROLLER_NODE = "PressCtl"
DEVICE_NODE = "IoNode"


def add_parser(sub) -> None:
    p = sub.add_parser("dbc", help="export the CAN frame map as a DBC file (cantools)",
                       description="Export a frame map (config/frames/*.yaml) as a DBC file.")
    p.add_argument("--frame-map", metavar="FILE", default=None,
                   help="frame map YAML (default: config/frames/canopen-aio.yaml)")
    p.add_argument("--out", metavar="FILE", default=None, help="write the DBC here (default: stdout)")
    p.set_defaults(func=run)


def _signal_start(sig) -> int:
    """DBC start bit: the LSB for little endian (Intel), the MSB in DBC numbering for big endian (Motorola)."""
    if sig.type == "bool":
        return 8 * sig.start_byte + sig.bit
    if sig.byte_order == "little" or sig.nbytes == 1:
        return 8 * sig.start_byte
    return 8 * sig.start_byte + 7


def build_database(fm):
    """A ``cantools.database.can.Database`` equivalent to the frame map."""
    import cantools
    from cantools.database.conversion import BaseConversion

    messages = []
    for f in fm.frames:
        signals = []
        for s in f.signals:
            big = s.byte_order == "big" and s.nbytes > 1 and s.type != "bool"
            lo, hi = (s.min, s.max)
            signals.append(cantools.database.can.Signal(
                name=s.name,
                start=_signal_start(s),
                length=s.length_bits,
                byte_order="big_endian" if big else "little_endian",
                is_signed=s.is_signed,
                conversion=BaseConversion.factory(scale=s.scale, offset=s.offset, is_float=s.is_float),
                minimum=lo,
                maximum=hi,
                unit=None if s.unit in ("", "-") else s.unit,
                comment=s.doc or None,
                receivers=[DEVICE_NODE if f.direction == "tx" else CONTROLLER_NODE],
            ))
        messages.append(cantools.database.can.Message(
            frame_id=f.id,
            name=f.name,
            length=f.dlc,
            signals=signals,
            senders=[CONTROLLER_NODE if f.direction == "tx" else DEVICE_NODE],
            cycle_time=int(round(f.period_s * 1000)) if f.period_s else None,
            comment=f.doc or None,
            is_extended_frame=False,
            strict=True,
        ))
    nodes = [cantools.database.can.Node(CONTROLLER_NODE, comment="presscontrol (the press controller)"),
             cantools.database.can.Node(DEVICE_NODE, comment=f"CANopen I/O node 0x{fm.node_id:02X}")]
    return cantools.database.can.Database(messages=messages, nodes=nodes, strict=True)


def frame_map_to_dbc(fm) -> str:
    """The DBC text of a compiled frame map."""
    return build_database(fm).as_dbc_string()


def run(args) -> int:
    from presscontrol.errors import ConfigError
    from presscontrol.frames import load_frame_map

    try:
        import cantools  # noqa: F401
    except ImportError:
        raise ConfigError([("--out", args.out, "cantools installed (pip install 'presscontrol[dbc]') to write DBC files")]) from None
    fm = load_frame_map(args.frame_map)
    text = frame_map_to_dbc(fm)
    if args.out:
        try:
            with open(args.out, "w") as fh:
                fh.write(text)
        except OSError as exc:
            raise ConfigError([("--out", args.out, f"a writable file ({exc.strerror})")]) from None
        print(f"wrote {args.out}: {len(fm.frames)} frames from {fm.source}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
