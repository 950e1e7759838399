"""Per-cycle cost of the three-node CANopen backend (presscontrol/devices/backend.py) on python-can's virtual
bus, next to the single-node CanIO cycle of bench_codecs.py.

    .venv/bin/python benchmarks/bench_canopen_cycle.py [--repeat N] [--json]

One cycle = ``read()`` draining the 3 TPDOs a 1 ms SYNC brings (valve status, transducers, I/O inputs) +
``write()`` (valve RPDO, I/O RPDO, SYNC; the controller's heartbeat every 50th cycle). The frames are queued
outside the timed section; each node's heartbeat is queued every 50th cycle so no node is declared lost.
Medians of N repeats of 500 cycles, in microseconds; these VMs stall, tails mean nothing here.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import can

    from presscontrol.devices import profiles as P
    from presscontrol.devices.backend import CanopenIO
    from presscontrol.devices.params import load_canopen_config
    from presscontrol.io.base import Feedback

    root = Path(__file__).resolve().parent.parent
    cfg = load_canopen_config(root / "config" / "canopen" / "press-3nodes.yaml")
    channel = "bench_canopen_cycle"
    dev = can.Bus(interface="virtual", channel=channel)
    io = CanopenIO(cfg, bus=can.Bus(interface="virtual", channel=channel))
    io.open()
    fm = io.fm

    def msg(name, values):
        f = fm.by_name[name]
        return can.Message(arbitration_id=f.id, is_extended_id=False, data=f.codec.encode(values))

    pdos = [msg("valve_tpdo1", {"valve_statusword": P.valve_statusword(P.VALVE_ACTIVE, False), "valve_spool_v": 1.0}),
            msg("transducers_tpdo1", {"x1_m": 0.1234567, "p1_pa": 1.2e7, "p2_pa": 4.4e6}),
            msg("io_tpdo1", {"estop_ok": 1, "enable_permissive": 1})]
    hbs = [can.Message(arbitration_id=0x700 + n.node_id, is_extended_id=False, data=bytes([5])) for n in cfg.nodes]
    q = io.bus.queue
    fb = Feedback()
    for m in hbs + pdos:
        q.put_nowait(m)
    io.read(0.0, fb)
    assert io.enable() == "", io.enable()

    def batch(k):
        t_read = t_write = 0.0
        for i in range(k):
            for m in pdos:
                q.put_nowait(m)
            if i % 50 == 0:
                for m in hbs:
                    q.put_nowait(m)
            t0 = time.perf_counter()
            io.read(t0, fb)
            t1 = time.perf_counter()
            io.write(1.0, True)
            t2 = time.perf_counter()
            t_read += t1 - t0
            t_write += t2 - t1
        while dev.recv(timeout=0) is not None:
            pass
        return t_read / k * 1e6, t_write / k * 1e6

    batches = [batch(500) for _ in range(args.repeat)]
    assert not io.fault, io.fault
    res = {"read3_us": statistics.median(b[0] for b in batches), "write3_us": statistics.median(b[1] for b in batches),
           "cycle_us": statistics.median(b[0] + b[1] for b in batches)}
    io.close()
    dev.shutdown()
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in res.items()}))
    else:
        print(f"CanopenIO (3 nodes) on virtual: read() draining 3 TPDOs {res['read3_us']:.1f} us + write() "
              f"(2 RPDOs + SYNC) {res['write3_us']:.1f} us = {res['cycle_us']:.1f} us per cycle (medians)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
