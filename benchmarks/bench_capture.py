"""Cost of recording into the shared-memory ring (pressd's capture) against the private ring.

    .venv/bin/python benchmarks/bench_capture.py [--cycles 20000] [--repeats 7] [--ring-s 30]

1. ``RingBuffer.push`` alone, private vs shared buffer, a row of the loop's width: ns per push (median of
   repeats) and net allocated blocks per push.
2. The whole cycle as pressd's RT child builds it (in-process paper-II press, EDO, the loop's columns) on a
   clock that never sleeps, recorder private vs shared, alternated: us per cycle, the record stage and
   compute (median over repeats of each run's median).
3. The same with a reader in another process (spawn) taking whole-ring snapshots back to back, as the
   supervisor does when it writes a capture (the worst case for the writer: cache lines shared).

Prints figures; asserts nothing (these VMs stall, so only medians are worth reading).
"""

from __future__ import annotations

import argparse
import gc
import multiprocessing as mp
import statistics
import sys
import time
from multiprocessing import shared_memory
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_scenario  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.record import RingBuffer, SharedRingView, shared_nbytes  # noqa: E402
from presscontrol.rt.clock import NoSleepClock  # noqa: E402
from presscontrol.rt.loop import RtLoop  # noqa: E402

SCENARIO = ROOT / "config" / "scenarios" / "paper-II.yaml"


def build(recorder_kind: str, capacity: int):
    from presscontrol.sim.inprocess import InProcessIO
    from presscontrol.sim.plant import Plant

    loaded = load_scenario(SCENARIO)
    cfg = loaded.config
    pipe = make_pipeline(cfg, None, loaded.scenario.trajectory)
    io = InProcessIO(Plant.from_scenario(loaded))
    io.open()
    cols = RtLoop(io, pipe, cfg.loop, ring_capacity=1, close_backend=False).columns
    shm = None
    if recorder_kind == "shared":
        shm = shared_memory.SharedMemory(create=True, size=shared_nbytes(len(cols), capacity))
        rec = RingBuffer(cols, capacity, buffer=shm.buf)
    else:
        rec = RingBuffer(cols, capacity)
    loop = RtLoop(io, pipe, cfg.loop, clock=NoSleepClock(), auto_enable=True, recorder=rec)
    return loop, shm


def run_once(kind: str, cycles: int, capacity: int, reader: bool = False) -> dict:
    loop, shm = build(kind, capacity)
    proc = stop = None
    try:
        if reader and shm is not None:
            ctx = mp.get_context("spawn")
            stop = ctx.Event()
            started = ctx.Event()
            proc = ctx.Process(target=_reader, args=(shm.name, loop.columns, stop, started))
            proc.start()
            started.wait(30)
        gc.collect()
        t0 = time.perf_counter()
        res = loop.run(max_cycles=cycles)
        wall = time.perf_counter() - t0
        return {"us_per_cycle": wall / res["cycles"] * 1e6, "compute_p50": res["compute_us"]["p50"],
                "record_p50": res["stages"]["record"]["p50"], "faults": res["faults"]}
    finally:
        if proc is not None:
            stop.set()
            proc.join(30)
        loop.ring.release() if shm is not None else None
        if shm is not None:
            shm.close()
            shm.unlink()


def _reader(name, columns, stop, started):
    shm = shared_memory.SharedMemory(name=name)
    view = SharedRingView(columns, shm.buf)
    started.set()
    n = rows = 0
    while not stop.is_set():
        _, r = view.snapshot()
        n += 1
        rows += r.shape[0]
    view.release()
    shm.close()


def push_cost(ncols: int, capacity: int, n: int, repeats: int) -> None:
    row = [float(j) for j in range(ncols)]
    shm = shared_memory.SharedMemory(create=True, size=shared_nbytes(ncols, capacity))
    try:
        rings = {"private": RingBuffer([f"c{j}" for j in range(ncols)], capacity),
                 "shared": RingBuffer([f"c{j}" for j in range(ncols)], capacity, buffer=shm.buf)}
        res = {k: [] for k in rings}
        alloc = {}
        for _ in range(repeats):
            for k, r in rings.items():
                push = r.push
                t0 = time.perf_counter()
                for _ in range(n):
                    push(row)
                res[k].append((time.perf_counter() - t0) / n * 1e9)
        for k, r in rings.items():
            push = r.push
            gc.collect()
            gc.disable()
            b0 = sys.getallocatedblocks()
            for _ in range(n):
                push(row)
            alloc[k] = (sys.getallocatedblocks() - b0) / n
            gc.enable()
        print(f"== RingBuffer.push, {ncols} columns, capacity {capacity}, {n} pushes x {repeats}")
        for k in rings:
            print(f"   {k:<8} median {statistics.median(res[k]):7.0f} ns/push   (runs: "
                  + " ".join(f"{v:.0f}" for v in res[k]) + f")   net blocks/push {alloc[k]:.4f}")
        rings["shared"].release()
    finally:
        shm.close()
        shm.unlink()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--ring-s", type=float, default=30.0, help="ring length [s] at 1 kHz (pressd's capture_ring_s)")
    a = ap.parse_args()
    capacity = int(a.ring_s * 1000)
    loop, _ = build("private", 10)
    ncols = len(loop.columns)
    push_cost(ncols, capacity, 100000, a.repeats)
    for reader in (False, True):
        out = {"private": [], "shared": []}
        for _ in range(a.repeats):
            for kind in ("private", "shared"):
                out[kind].append(run_once(kind, a.cycles, capacity, reader=reader and kind == "shared"))
        what = "with a snapshot reader in another process on the shared ring" if reader else "no reader"
        print(f"== one cycle (in-process paper-II, {ncols} columns, ring {capacity} rows), {a.cycles} cycles x {a.repeats}, {what}")
        for kind, runs in out.items():
            med = {k: statistics.median(r[k] for r in runs) for k in ("us_per_cycle", "compute_p50", "record_p50")}
            print(f"   {kind:<8} {med['us_per_cycle']:7.1f} us/cycle   compute p50 {med['compute_p50']:6.1f} us   "
                  f"record stage p50 {med['record_p50']:5.2f} us   (us/cycle runs: "
                  + " ".join(f"{r['us_per_cycle']:.1f}" for r in runs) + ")")


if __name__ == "__main__":
    main()
