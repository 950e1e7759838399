"""``pressctl can``: the CANopen nodes on the bus.

    pressctl can scan  [--interface I] [--channel C] [--config FILE] [--timeout S] [--json]
    pressctl can setup --config FILE [--interface I] [--channel C] [--start] [--json]
    pressctl can simulate --config FILE [--interface I] [--channel C] [--duration S] [--scenario FILE]

``scan`` lists every node that answers (an SDO read of 0x1000 to each node-id, and any heartbeat heard) with
its device type, identity 0x1018 (vendor-ID, product code, revision, serial number), device name 0x1008 and
NMT state (from its heartbeat). With ``--config`` each configured node is compared with what answered:
a missing node or a wrong identity is an error naming the node (exit 2).

``simulate`` runs each configured node as a simulated device (:mod:`presscontrol.devices.sim`, from the
node's EDS file: valve, transducers and I/O node behave as their profiles say), prints ``READY`` once they
have booted and a JSON summary at exit. SIGUSR1 opens the I/O node's enable permissive, SIGUSR2 closes it
(e-stop chain and permissive start closed); ``--lose-node NAME --lose-at-s S`` makes that node fall off the bus
(:meth:`~presscontrol.devices.sim.SimNode.silence`: a pulled connector) at S (without ``--lose-at-s``: on
SIGHUP); SIGTERM/SIGINT stop it (exit 0). With ``--scenario FILE`` the
scenario's simulated press (:mod:`presscontrol.sim.plant`) runs behind the nodes in lock-step with the SYNC
(:class:`presscontrol.devices.sim.PressCoupling`: one plant sample per SYNC with the valve's spool actual
value and the I/O node's holding-valve output, the transducer node's TPDO carrying the plant's readings in
the configuration's scaling); the summary then has the plant's final state under ``plant``. Without it the
transducers report constant values (x1 0.1 m, p1 5 MPa, p2 1 MPa).

``setup`` configures the nodes of ``--config`` as the controller does at start-up
(:mod:`presscontrol.devices.setup`: identity check, heartbeat times, PDO mapping written and read back,
further SDO writes), prints what it wrote and leaves the nodes pre-operational (``--start``: operational,
then stopped again at exit). A missing or wrong node: exit 2 naming it.

Interface and channel: the options, else the configuration's ``interface``/``channel``, else python-can's
own configuration (``~/can.conf``, ``CAN_INTERFACE``, ``CAN_CHANNEL``), so any interface python-can supports
works. The bitrate is the interface's business (socketcan: ``ip link set can0 type can bitrate 1000000``).
"""

from __future__ import annotations

import os
import json
import math
import sys
import time


def add_parser(sub) -> None:
    p = sub.add_parser("can", help="CANopen nodes on the bus: scan, set up",
                       description="List the CANopen nodes on the bus or configure them from a configuration.")
    csub = p.add_subparsers(dest="can_command", metavar="SUBCOMMAND")
    csub.required = True
    for name, helptext in (("scan", "list the nodes on the bus with identity and NMT state"),
                           ("setup", "configure the nodes of a configuration by SDO, as at start-up"),
                           ("simulate", "run the configuration's nodes as simulated devices (HIL, commissioning drills)")):
        q = csub.add_parser(name, help=helptext, description=helptext)
        q.add_argument("--interface", default=None, help="python-can interface (default: the configuration's, else python-can's)")
        q.add_argument("--channel", default=None, help="python-can channel (default: the configuration's, else python-can's)")
        q.add_argument("--config", metavar="FILE", default=None, required=(name != "scan"),
                       help="CANopen configuration (config/canopen/*.yaml)")
        q.add_argument("--json", action="store_true", help="print JSON instead of a table")
        if name == "scan":
            q.add_argument("--timeout", default="0.5", metavar="S", help="seconds to wait for answers (default 0.5)")
        elif name == "setup":
            q.add_argument("--start", action="store_true", help="NMT start the nodes after set-up (stopped again at exit)")
        else:
            q.add_argument("--duration", default=None, metavar="S", help="stop after S seconds (default: until SIGTERM)")
            q.add_argument("--lose-node", metavar="NAME", default=None,
                           help="this node falls off the bus (no heartbeat, no PDO: a pulled connector) at --lose-at-s")
            q.add_argument("--lose-at-s", metavar="S", default=None,
                           help="when --lose-node goes: plant time with --scenario, else seconds after READY "
                                "(default: on SIGHUP)")
            q.add_argument("--scenario", metavar="FILE", default=None,
                           help="run the simulated press of this scenario behind the nodes, one sample per SYNC "
                                "(default: the transducers report constant values)")
        q.set_defaults(func={"scan": scan, "setup": setup_cmd, "simulate": simulate}[name])


def _bus(args, cfg):
    """The canopen Network on the bus the options / configuration / python-can configuration name."""
    import can

    from presscontrol.devices.network import Network
    from presscontrol.devices.setup import bus_kwargs
    from presscontrol.errors import ConfigError

    kw = bus_kwargs(cfg.params) if cfg else {}
    kw.update({k: v for k, v in (("interface", args.interface), ("channel", args.channel)) if v})
    interface, channel = kw.get("interface"), kw.get("channel")
    net = Network()
    try:
        net.connect(**kw)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
        shown = f"interface {interface or '(python-can configuration)'}, channel {channel or '(python-can configuration)'}"
        raise ConfigError([("--interface/--channel", shown, f"a CAN bus python-can can open ({type(exc).__name__}: {exc})")]) from None
    return net


def _load_cfg(args):
    if not args.config:
        return None
    from presscontrol.devices.params import load_canopen_config

    return load_canopen_config(args.config)


def scan_bus(net, timeout_s: float) -> list[dict]:
    """Every node that answered an SDO read of 0x1000 or sent a heartbeat within ``timeout_s``."""
    import canopen
    from canopen.sdo.exceptions import SdoError

    from presscontrol.devices.profiles import NMT_STATE_NAMES

    states: dict[int, int] = {}

    def on_heartbeat(can_id, data, timestamp):
        if len(data) == 1:
            states[can_id - 0x700] = data[0] & 0x7F

    for nid in range(1, 128):
        net.subscribe(0x700 + nid, on_heartbeat)
    net.scanner.search()
    time.sleep(timeout_s)
    found = sorted(set(net.scanner.nodes) | set(states))
    out = []
    for nid in found:
        node = canopen.RemoteNode(nid, canopen.ObjectDictionary())
        net.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 0.2
        entry = {"node_id": nid, "nmt_state": NMT_STATE_NAMES.get(states.get(nid), "unknown (no heartbeat)")}
        for key, index, sub in (("device_type", 0x1000, 0), ("vendor_id", 0x1018, 1), ("product_code", 0x1018, 2),
                                ("revision", 0x1018, 3), ("serial", 0x1018, 4)):
            if entry.get("device_type", 0) is None:     # no SDO server (a heartbeat-only node, a master)
                entry[key] = None
                continue
            try:
                entry[key] = int.from_bytes(node.sdo.upload(index, sub)[:4], "little")
            except SdoError as exc:
                entry[key] = None
                entry.setdefault("errors", []).append(f"0x{index:04X}:{sub}: {exc}")
        entry["name"] = ""
        if entry["device_type"] is not None:
            try:
                entry["name"] = node.sdo.upload(0x1008, 0).decode("latin-1").rstrip("\0")
            except SdoError:
                pass
        out.append(entry)
    return out


def compare(found: list[dict], cfg) -> list[tuple]:
    """Problems (path, value, expected) between the configured nodes and what answered."""
    from presscontrol.devices.setup import where

    by_id = {e["node_id"]: e for e in found}
    problems = []
    for n in cfg.nodes:
        e = by_id.get(n.node_id)
        if e is None:
            problems.append((where(n), "no answer", f"a node at node-id 0x{n.node_id:02X} (found: {', '.join(f'0x{i:02X}' for i in by_id) or 'none'})"))
            continue
        want = [("vendor_id", n.vendor_id, "0x1018:1 vendor-ID"), ("product_code", n.product_code, "0x1018:2 product code")]
        if n.revision is not None:
            want.append(("revision", n.revision, "0x1018:3 revision"))
        for key, value, what in want:
            if e.get(key) != value:
                got = "no answer" if e.get(key) is None else f"0x{e[key]:08X}"
                problems.append((f"{where(n)}: {what}", got, f"0x{value:08X} as configured"))
    return problems


def _hex(v, width=8):
    return "-" if v is None else f"0x{v:0{width}X}"


def scan(args) -> int:
    from presscontrol.errors import ConfigError

    try:
        timeout = float(args.timeout)
    except ValueError:
        timeout = math.nan
    if not (math.isfinite(timeout) and 0.01 <= timeout <= 60.0):
        raise ConfigError([("--timeout", args.timeout, "a number of seconds in [0.01, 60]")])
    cfg = _load_cfg(args)
    net = _bus(args, cfg)
    try:
        found = scan_bus(net, timeout)
    finally:
        net.disconnect()
    if args.json:
        print(json.dumps({"nodes": found}, indent=1))
    else:
        print(f"{'node':>5}  {'NMT state':<16} {'device type':>11} {'vendor':>10} {'product':>10} {'revision':>10} {'serial':>10}  name")
        for e in found:
            print(f" 0x{e['node_id']:02X}  {e['nmt_state']:<16} {_hex(e['device_type']):>11} {_hex(e['vendor_id']):>10} "
                  f"{_hex(e['product_code']):>10} {_hex(e['revision']):>10} {_hex(e['serial']):>10}  {e['name']}")
        print(f"{len(found)} node(s)")
    if cfg is not None:
        problems = compare(found, cfg)
        if problems:
            raise ConfigError(problems, source=cfg.source)
        print(f"all {len(cfg.nodes)} configured node(s) present with the expected identity", file=sys.stderr)
    return 0


def setup_cmd(args) -> int:
    from presscontrol.devices import setup

    cfg = _load_cfg(args)
    net = _bus(args, cfg)
    hb = None
    try:
        setup.add_nodes(net, cfg)
        reports = setup.set_up(net, cfg)
        if args.start:
            hb = setup.start(net, cfg)
        if args.json:
            print(json.dumps({"nodes": [{"name": r.name, "node_id": r.node_id, "identity": list(r.identity),
                                         "written": [list(w) for w in r.written]} for r in reports]}, indent=1))
        else:
            for r in reports:
                print(f"{r.name} (0x{r.node_id:02X}): vendor 0x{r.identity[0]:08X} product 0x{r.identity[1]:08X} revision 0x{r.identity[2]:08X}")
                for index, sub, value, what in r.written:
                    print(f"  0x{index:04X}:{sub:<3} <- {value:#x}  {what}")
            print(f"{len(reports)} node(s) configured" + (" and started" if args.start else " (pre-operational)"))
    finally:
        if hb is not None:
            setup.stop(net, cfg, hb)
        net.disconnect()
    return 0


def simulate(args) -> int:
    import logging
    import signal as sig

    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)   # canopen's SDO server logs what it aborts

    from presscontrol.devices import sim
    from presscontrol.errors import ConfigError

    duration = None
    if args.duration is not None:
        try:
            duration = float(args.duration)
        except ValueError:
            duration = math.nan
        if not (math.isfinite(duration) and 0.01 <= duration <= 1e7):
            raise ConfigError([("--duration", args.duration, "a number of seconds in [0.01, 1e7]")])
    cfg = _load_cfg(args)
    plant, scaling = None, {}
    if args.scenario is not None:

        from presscontrol.config import load_scenario
        from presscontrol.sim.plant import Plant

        if not os.path.isfile(args.scenario):
            raise ConfigError([("--scenario", args.scenario, "an existing scenario YAML file")])
        scaling = signal_scaling(cfg)
        missing = [name for name in ("u_v", "x1_m", "p1_pa", "p2_pa", "holding_valve_open") if name not in scaling]
        if missing:
            raise ConfigError([("--config", args.config, f"a configuration mapping {', '.join(missing)} (the press's signals)")])
        if scaling["p1_pa"][1] != scaling["p2_pa"][1]:
            raise ConfigError([("--config", args.config, "p1_pa and p2_pa in the same scaling (one pressure LSB on the simulated transducers)")])
        plant = Plant.from_scenario(load_scenario(args.scenario), dt_s=cfg.params.sync_period_s)
    net = _bus(args, cfg)
    kinds = {"valve_cia408": sim.SimValve, "transducer_cia404": sim.SimTransducers, "io_cia401": sim.SimIo}
    devices = {}
    stop = []
    coupling = None
    try:
        if plant is not None:   # subscribed to SYNC before the nodes: the plant steps before they answer it
            coupling = sim.PressCoupling(net, plant, scaling["u_v"][1], hold_bit=scaling["holding_valve_open"][2])
        for n in cfg.nodes:
            kw = {}
            if n.profile == "transducer_cia404" and plant is not None:
                kw = dict(position_lsb_m=scaling["x1_m"][1], pressure_lsb_pa=scaling["p1_pa"][1])
            devices[n.name] = kinds[n.profile](net, n.node_id, cfg.eds_paths[n.node_id], **kw)
        first = lambda kind: next((d for d in devices.values() if isinstance(d, kind)), None)  # noqa: E731
        for d in devices.values():
            if isinstance(d, sim.SimIo):
                d.set_inputs(0x03)
            if isinstance(d, sim.SimTransducers):
                d.set_values(0.1, 5.0e6, 1.0e6)
        if coupling is not None:
            coupling.attach(first(sim.SimValve), first(sim.SimTransducers), first(sim.SimIo))
        for d in devices.values():
            d.boot()

        def permissive(bits):
            for d in devices.values():
                if isinstance(d, sim.SimIo):
                    d.set_inputs(bits)

        lose = devices.get(args.lose_node) if args.lose_node else None
        if args.lose_node and lose is None:
            raise ConfigError([("--lose-node", args.lose_node, f"a configured node ({', '.join(devices)})")])
        lose_at = math.inf                      # no --lose-at-s: the node goes on SIGHUP (lose_now)
        if args.lose_at_s is not None:
            try:
                lose_at = float(args.lose_at_s)
            except ValueError:
                lose_at = math.nan
            if not (math.isfinite(lose_at) and lose_at >= 0.0):
                raise ConfigError([("--lose-at-s", args.lose_at_s, "a number of seconds >= 0")])
            if lose is None:  # a drill that would silently lose nothing
                raise ConfigError([("--lose-at-s", args.lose_at_s, "a time for --lose-node NAME (which node falls off "
                                                                   "the bus); none was given")])
            if duration is not None and lose_at >= duration:
                raise ConfigError([("--lose-at-s", args.lose_at_s, f"a time before the end of the run (--duration "
                                                                   f"{args.duration} s): the node would never go")])
        lose_now = []
        sig.signal(sig.SIGHUP, lambda *_: lose_now.append(1))
        sig.signal(sig.SIGUSR1, lambda *_: permissive(0x01))
        sig.signal(sig.SIGUSR2, lambda *_: permissive(0x03))
        sig.signal(sig.SIGTERM, lambda *_: stop.append(1))
        sig.signal(sig.SIGINT, lambda *_: stop.append(1))
        print("READY", flush=True)
        t0 = time.monotonic()
        while not stop and (duration is None or time.monotonic() - t0 < duration):
            if lose is not None and not lose.silent and (lose_now or
                                                         (plant.t_s if plant is not None else time.monotonic() - t0) >= lose_at):
                lose.silence()
                print(json.dumps({"event": "node_lost", "node": args.lose_node,
                                  "t_s": plant.t_s if plant is not None else time.monotonic() - t0}), file=sys.stderr, flush=True)
            for d in devices.values():
                d.poll()
            time.sleep(0.001)
    finally:
        for d in devices.values():
            d.stop()
        net.disconnect()
    summary = {}
    for name, d in devices.items():
        entry = {"node_id": d.node_id, "nmt_state": d.nmt_state, "tpdos_sent": d.tpdos_sent, "emcy": d.emcy_sent,
                 "silent": d.silent, "syncs": d._sync_count}
        if isinstance(d, sim.SimValve):
            entry.update(state=d.state, spool_raw=d.spool_raw, fault=d.fault_reason)
        if isinstance(d, sim.SimIo):
            entry.update(outputs=d.outputs)
        summary[name] = entry
    if coupling is not None:
        summary["plant"] = coupling.status()
    print(json.dumps(summary), flush=True)
    return 0


def signal_scaling(cfg) -> dict:
    """{signal: (node name, scale, bit)} of every mapped signal of a CANopen configuration (bit: of a bits
    entry, else -1)."""
    out = {}
    for n in cfg.nodes:
        for p in (*n.tpdos, *n.rpdos):
            for e in p.entries:
                if e.signal:
                    out[e.signal] = (n.name, e.scale, -1)
                for b in e.bits:
                    out[b.signal] = (n.name, 1.0, b.bit)
    return out
