"""Start-up configuration of the CANopen nodes through ``canopen`` (python-canopen), outside the 1 kHz path.

:func:`open_network` connects a :class:`canopen.Network` (python-can conventions: interface and channel from
the configuration when given, otherwise python-can's own configuration). :func:`set_up` then, for every
configured node, in order:

1. waits for the node to answer an SDO read of 0x1000 (device type), up to ``boot_timeout_s``;
2. reads the identity 0x1018 (vendor-ID, product code, revision) and compares it with the configuration;
3. puts the node in NMT pre-operational;
4. writes its heartbeat producer time 0x1017 and, when configured, its consumer time of the controller's
   heartbeat 0x1016:1;
5. writes every configured PDO (COB-ID, transmission type, event timer, mapping) with the PDO disabled while
   it is changed, disables the node's other PDOs, and reads each one back over SDO;
6. writes the further ``sdo_writes`` (device mode, fault reaction, ...) and reads each back.

Problems are collected over all nodes and raised together as one :class:`DeviceSetupError` (a
:class:`~presscontrol.errors.ConfigError`, so ``pressctl`` exits 2), each naming the node, its node-id and what
was expected. :func:`start` then starts the controller's heartbeat and puts the nodes in NMT operational.

Nothing here runs in the cycle: the cycle uses the compiled struct codecs of the frame map derived from the
same PDO configuration (:mod:`presscontrol.devices.framemap`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from presscontrol.errors import ConfigError

from .params import CanopenConfig, NodeParams

PDO_NOT_VALID = 0x80000000
NMT_PRE_OPERATIONAL, NMT_START, NMT_STOP = 0x80, 0x01, 0x02


class DeviceSetupError(ConfigError):
    """A node missing, of the wrong identity or refusing its configuration at start-up."""


@dataclass
class NodeReport:
    """What set-up found and wrote for one node."""

    name: str
    node_id: int
    identity: tuple[int, int, int] = (0, 0, 0)
    device_type: int = 0
    written: list = field(default_factory=list)   # (index, subindex, raw value, what)


def where(n: NodeParams) -> str:
    return f"node {n.name} (node-id 0x{n.node_id:02X}, {n.profile})"


def bus_kwargs(params) -> dict:
    """python-can ``Bus`` arguments from the configuration: only what it gives, so that python-can fills in
    the rest from its own configuration (can.conf, CAN_INTERFACE/CAN_CHANNEL)."""
    kw = {}
    if params.interface is not None:
        kw["interface"] = params.interface
    if params.channel is not None:
        kw["channel"] = params.channel
    kw["bitrate"] = params.bitrate_bps
    return kw


def open_network(cfg: CanopenConfig, bus=None, **overrides):
    """A connected :class:`canopen.Network` with a RemoteNode per configured node (object dictionary from its
    EDS/DCF). ``bus``: an already open python-can bus (tests); ``overrides``: interface/channel from the CLI."""
    from .network import Network

    net = Network(bus)
    kw = bus_kwargs(cfg.params)
    kw.update({k: v for k, v in overrides.items() if v is not None})
    net.connect(**kw)
    return add_nodes(net, cfg)


def add_nodes(net, cfg: CanopenConfig):
    """Add a RemoteNode per configured node (object dictionary from its EDS/DCF) to a connected Network."""
    import canopen

    for n in cfg.nodes:
        node = canopen.RemoteNode(n.node_id, cfg.ods[n.node_id])
        node.sdo.RESPONSE_TIMEOUT = cfg.params.sdo_timeout_s
        node.sdo.MAX_RETRIES = 1     # one attempt (canopen counts attempts; 0 would retry for ever)
        net.add_node(node)
    return net


def _upload_int(node, index, subindex):
    import canopen.objectdictionary as cod

    raw = node.sdo.upload(index, subindex)
    var = node.object_dictionary.get_variable(index, subindex)
    if var is not None and var.data_type in cod.NUMBER_TYPES:
        return var.decode_raw(raw)
    return int.from_bytes(raw, "little")


def _download_int(node, index, subindex, value):
    var = node.object_dictionary.get_variable(index, subindex)
    node.sdo.download(index, subindex, var.encode_raw(value))


def _wait_present(node, n: NodeParams, timeout_s: float) -> int:
    from canopen.sdo.exceptions import SdoError

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return _upload_int(node, 0x1000, 0)
        except SdoError as exc:
            if time.monotonic() >= deadline:
                raise DeviceSetupError([(where(n), f"no answer ({exc})",
                                         f"the node to answer an SDO read of 0x1000 within {timeout_s:g} s "
                                         f"(is it powered, wired and set to node-id 0x{n.node_id:02X} at the bus bitrate?)")]) from None
            time.sleep(0.05)


def check_identity(node, n: NodeParams) -> tuple[tuple[int, int, int], list]:
    vendor = _upload_int(node, 0x1018, 1)
    product = _upload_int(node, 0x1018, 2)
    revision = _upload_int(node, 0x1018, 3)
    problems = []
    want = [("vendor-ID 0x1018:1", vendor, n.vendor_id), ("product code 0x1018:2", product, n.product_code)]
    if n.revision is not None:
        want.append(("revision 0x1018:3", revision, n.revision))
    for what, got, expected in want:
        if got != expected:
            problems.append((f"{where(n)}: {what}", f"0x{got:08X}", f"0x{expected:08X} as configured (a different device "
                             f"at this node-id, or a configuration for another device)"))
    return (vendor, product, revision), problems


def pdo_layout(pdo_map) -> list[tuple[int, int, int]]:
    """(index, subindex, bits) of each mapped object of a canopen PdoMap."""
    return [(v.index, v.subindex, v.length) for v in pdo_map.map]


def _write_pdos(node, n: NodeParams, report: NodeReport) -> list:
    problems = []
    for direction, pdos, maps in (("tpdo", n.tpdos, node.tpdo), ("rpdo", n.rpdos, node.rpdo)):
        configured = {p.number: p for p in pdos}
        for number, m in maps.map.items():
            if number > 4 and number not in configured:
                continue
            p = configured.get(number)
            m.clear()
            if p is None:                       # not used: disabled, so a default mapping cannot surprise anyone
                m.cob_id = m.predefined_cob_id or (0x180 if direction == "tpdo" else 0x200) + 0x100 * (number - 1) + n.node_id
                m.enabled = False
                m.trans_type = None
                m.com_record[1].raw = m.cob_id | PDO_NOT_VALID
                report.written.append((m.com_record.od.index, 1, m.cob_id | PDO_NOT_VALID, f"{direction.upper()}{number} disabled"))
                continue
            for e in p.entries:
                m.add_variable(e.index, e.subindex)
            m.cob_id = n.cob_id(direction, p)
            m.trans_type = p.transmission_type
            m.enabled = True
            if direction == "tpdo" and p.transmission_type >= 254 and p.period_s:
                m.event_timer = int(round(p.period_s * 1000))
            m.save()
            want = pdo_layout(m)
            report.written.append((m.com_record.od.index, 1, m.cob_id, f"{direction.upper()}{number} COB-ID"))
            report.written.append((m.map_array.od.index, 0, len(want), f"{direction.upper()}{number} mapping {want}"))
            # read back over SDO into a fresh view of the same objects
            m.read()
            got = pdo_layout(m)
            path = f"{where(n)}: {direction.upper()}{number}"
            if got != want:
                problems.append((f"{path} mapping", got, f"{want} (written, read back different: the node refused or rounded the mapping)"))
            if m.cob_id != n.cob_id(direction, p) or not m.enabled:
                problems.append((f"{path} COB-ID", f"0x{m.cob_id:X} enabled={m.enabled}", f"0x{n.cob_id(direction, p):03X} enabled"))
            if m.trans_type != p.transmission_type:
                problems.append((f"{path} transmission type", m.trans_type, f"{p.transmission_type}"))
    return problems


def configure_node(node, n: NodeParams, cfg: CanopenConfig) -> NodeReport:
    """Check and configure one node (steps 1-6 of the module docstring); raises DeviceSetupError."""
    from canopen.sdo.exceptions import SdoError

    report = NodeReport(n.name, n.node_id)
    report.device_type = _wait_present(node, n, cfg.params.boot_timeout_s)
    try:
        report.identity, problems = check_identity(node, n)
        if problems:
            raise DeviceSetupError(problems)
        node.nmt.send_command(NMT_PRE_OPERATIONAL)
        writes = [(0x1017, 0, int(round(n.heartbeat_producer_s * 1000)), "heartbeat producer time (ms)")]
        if n.master_heartbeat_timeout_s:
            ms = int(round(n.master_heartbeat_timeout_s * 1000))
            writes.append((0x1016, 1, (cfg.params.master_node_id << 16) | ms, f"consumer of node 0x{cfg.params.master_node_id:02X}'s heartbeat, {ms} ms"))
        problems = []
        for index, sub, value, what in writes:
            _download_int(node, index, sub, value)
            report.written.append((index, sub, value, what))
        problems += _write_pdos(node, n, report)
        for w in n.sdo_writes:
            _download_int(node, w.index, w.subindex, w.value)
            report.written.append((w.index, w.subindex, w.value, w.doc))
        for index, sub, value, what in writes + [(w.index, w.subindex, w.value, w.doc) for w in n.sdo_writes]:
            got = _upload_int(node, index, sub)
            if got != value:
                problems.append((f"{where(n)}: 0x{index:04X}:{sub} ({what})", got, f"{value} (written, read back different)"))
    except SdoError as exc:
        raise DeviceSetupError([(where(n), f"SDO failure: {exc}", "the node to accept its configuration (check the EDS file matches the device's firmware)")]) from None
    if problems:
        raise DeviceSetupError(problems)
    return report


def set_up(net, cfg: CanopenConfig) -> list[NodeReport]:
    """Configure every node; one DeviceSetupError listing every node's problems."""
    reports, problems = [], []
    for n in cfg.nodes:
        try:
            reports.append(configure_node(net[n.node_id], n, cfg))
        except DeviceSetupError as exc:
            problems += exc.problems
    if problems:
        raise DeviceSetupError(problems, source=cfg.source)
    return reports


def start(net, cfg: CanopenConfig):
    """Start the controller's heartbeat (so the nodes' consumers see it) and put every node in operational.
    Returns the periodic heartbeat task (stop it on shutdown)."""
    task = net.send_periodic(0x700 + cfg.params.master_node_id, bytes([5]), cfg.params.master_heartbeat_s)
    for n in cfg.nodes:
        net[n.node_id].nmt.send_command(NMT_START)
    return task


def stop(net, cfg: CanopenConfig, heartbeat_task=None) -> None:
    """NMT stop every node (their outputs go to their configured safe values) and stop our heartbeat."""
    for n in cfg.nodes:
        try:
            net[n.node_id].nmt.send_command(NMT_STOP)
        except Exception:  # noqa: BLE001 - shutting down: a dead bus must not hide the other nodes' stop
            pass
    if heartbeat_task is not None:
        heartbeat_task.stop()


def configure(bus, cfg: CanopenConfig) -> list[NodeReport]:
    """Set every node up (:func:`set_up`) through a ``canopen`` Network on an already open python-can ``bus``,
    then stop that Network's Notifier thread and leave the bus open for the cycle (one handle on the
    interface: some adapters allow only one). The nodes stay pre-operational; the cycle starts them."""
    from .network import Network

    net = Network(bus)
    net.connect()
    add_nodes(net, cfg)
    try:
        return set_up(net, cfg)
    finally:
        release(net)


def release(net) -> None:
    """Stop a Network's Notifier without shutting its bus down (the bus is the caller's)."""
    if net.notifier is not None:
        net.notifier.stop(net.NOTIFIER_SHUTDOWN_TIMEOUT)
        net.notifier = None
    net.bus = None
