"""Per-call cost of the frame-map codecs against cantools, and of one CanIO cycle on a virtual bus.

    .venv/bin/python benchmarks/bench_codecs.py [--repeat N] [--json]

Printed (median of N repeats of a timed batch, in microseconds per call):

* decode of the sensor TPDO (3 signals) and encode of the command RPDO (3 signals), ours vs cantools
  (``decode`` and ``encode(strict=True)`` of the DBC that ``pressctl dbc`` exports);
* one CanIO cycle on python-can's in-process ``virtual`` bus: ``read()`` draining 3 waiting frames (sensor
  TPDO, status TPDO, heartbeat) + ``write()`` (command + SYNC, timer pacing). The frames are put into the
  receive queue outside the timed section, so the figure is the controller's cost, not the sender's.

Medians only: these VMs stall 5-100 ms every few hundred ms, so tails mean nothing here.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def per_call_us(fn, n: int, repeat: int) -> float:
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    import can
    import cantools

    from presscontrol.commands.dbc import frame_map_to_dbc
    from presscontrol.frames import load_frame_map
    from presscontrol.io.base import Feedback
    from presscontrol.io.can import CanIO, CanParams

    fm = load_frame_map()
    sens = fm.by_name["tpdo1_sensors"]
    cmd = fm.command_frame
    db = cantools.database.load_string(frame_map_to_dbc(fm), database_format="dbc")
    c_sens = db.get_message_by_name(sens.name)
    c_cmd = db.get_message_by_name(cmd.name)
    payload = sens.codec.encode({"x1_m": 0.1234567, "p1_pa": 1.2e7, "p2_pa": 4.4e6})
    out = [0.0, 0.0, 0.0]
    buf = cmd.codec.new_buffer()
    vals = [3.21, True, 17]
    cmd_dict = {"u_v": 3.21, "holding_valve_open": 1, "alive": 17}
    n = 20000
    res = {
        "decode_us": per_call_us(lambda: sens.codec.decode_into(payload, out), n, args.repeat),
        "encode_us": per_call_us(lambda: cmd.codec.encode_into(buf, vals), n, args.repeat),
        "cantools_decode_us": per_call_us(lambda: c_sens.decode(payload), n // 4, args.repeat),
        "cantools_encode_us": per_call_us(lambda: c_cmd.encode(cmd_dict, strict=True), n // 4, args.repeat),
    }

    # one CanIO cycle on a virtual bus, 3 frames waiting
    channel = "bench_codecs"
    dev = can.Bus(interface="virtual", channel=channel)
    io = CanIO(fm, CanParams(interface="virtual", channel=channel), pacing="timer")
    io.open()
    status = fm.by_name["tpdo2_status"]
    hb = fm.service("heartbeat")
    frames = [can.Message(arbitration_id=sens.id, is_extended_id=False, data=payload),
              can.Message(arbitration_id=status.id, is_extended_id=False, data=status.codec.encode({"dev_alive": 0})),
              can.Message(arbitration_id=hb.id, is_extended_id=False, data=bytes([5]))]
    fb = Feedback()
    q = io.bus.queue
    def cycle_batch(k: int) -> tuple[float, float]:
        t_read = t_write = 0.0
        for i in range(k):
            frames[1].data = status.codec.encode([i & 0xFF, 0, 1])   # dev_alive, dev_status, permissive closed
            for m in frames:
                m.timestamp = time.time()
                q.put_nowait(m)
            t0 = time.perf_counter()
            io.read(t0, fb)
            t1 = time.perf_counter()
            io.write(1.0, True)
            t2 = time.perf_counter()
            t_read += t1 - t0
            t_write += t2 - t1
        while dev.recv(timeout=0) is not None:  # what write() sent
            pass
        return t_read / k * 1e6, t_write / k * 1e6

    batches = [cycle_batch(500) for _ in range(args.repeat)]
    res["read3_us"] = statistics.median(b[0] for b in batches)
    res["write_us"] = statistics.median(b[1] for b in batches)
    res["read3_write_us"] = statistics.median(b[0] + b[1] for b in batches)

    def empty_read():
        io.read(0.0, fb)

    res["read_empty_us"] = per_call_us(empty_read, 5000, args.repeat)
    io.close()
    dev.shutdown()

    res["ratio_decode"] = res["cantools_decode_us"] / res["decode_us"]
    res["ratio_encode"] = res["cantools_encode_us"] / res["encode_us"]
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in res.items()}))
    else:
        print(f"sensor TPDO decode (3 signals): ours {res['decode_us']:.2f} us, cantools {res['cantools_decode_us']:.2f} us "
              f"({res['ratio_decode']:.0f}x)")
        print(f"command RPDO encode (3 signals): ours {res['encode_us']:.2f} us, cantools strict {res['cantools_encode_us']:.2f} us "
              f"({res['ratio_encode']:.0f}x)")
        print(f"CanIO on virtual: read() draining 3 frames {res['read3_us']:.1f} us + write() (command + SYNC) "
              f"{res['write_us']:.1f} us = {res['read3_write_us']:.1f} us; "
              f"read() of an empty queue: {res['read_empty_us']:.2f} us")
        print("(medians; virtual's send deep-copies the message for each receiver)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
