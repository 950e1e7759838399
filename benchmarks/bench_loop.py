"""Timing of the RT loop: wake-up lateness against the loopback backend, and the cost of one cycle.

    .venv/bin/python benchmarks/bench_loop.py [--seconds 10] [--no-rt] [--cycles 20000]

1. Latency (real clock, RT settings requested as ``pressctl latency`` does): lateness p50/p99/p99.9/max,
   compute p50/p99 per stage, overruns. Same figures as ``pressctl latency --seconds N``.
2. Cost of one cycle with the in-process backend (the simulated press stepped in write) and with the
   loopback backend, on a clock that never sleeps: us per cycle and per stage.
3. Net allocation of the cycle: ``sys.getallocatedblocks()`` before/after N cycles (0 = nothing kept).

Prints figures; asserts nothing (these VMs stall 5-100 ms, so only medians are trustworthy here).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_press_config, load_scenario  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.io.loopback import LoopbackIO  # noqa: E402
from presscontrol.params import TrajectoryParams  # noqa: E402
from presscontrol.rt.clock import NoSleepClock  # noqa: E402
from presscontrol.rt.loop import RtLoop  # noqa: E402
from presscontrol.rt.setup import apply_rt, restore_rt  # noqa: E402


def _fmt(s):
    return f"p50 {s['p50']:7.1f}  p99 {s['p99']:7.1f}  p99.9 {s['p999']:8.1f}  max {s['max']:8.1f}"


def latency(seconds, rt):
    cfg = load_press_config(ROOT / "config" / "press.yaml")
    lp = cfg.loop
    pipe = make_pipeline(cfg, None, TrajectoryParams(kind="paper"))
    io = LoopbackIO("integrator", x0_m=0.125, period_s=1.0 / lp.rate_hz)
    io.open()
    loop = RtLoop(io, pipe, lp, auto_enable=True, ring_capacity=int(seconds * lp.rate_hz) + 200)
    rep = apply_rt(lp, enabled=rt)
    try:
        res = loop.run(duration_s=seconds)
    finally:
        restore_rt(rep)
    print(f"== latency: {res['cycles']} cycles at {lp.rate_hz:g} Hz, loopback, {pipe.controller.name}, {loop.clock.method}")
    for line in rep.lines():
        print(f"   {line}")
    print(f"   lateness [us]  {_fmt(res['lateness_us'])}")
    print(f"   compute  [us]  {_fmt(res['compute_us'])}")
    for s, st in res["stages"].items():
        print(f"     {s:<10}    {_fmt(st)}")
    print(f"   overruns {res['overruns']}, slots skipped {res['missed_slots']}")


def cycle_cost(backend_name, cycles):
    from presscontrol.sim.inprocess import InProcessIO
    from presscontrol.sim.plant import Plant

    loaded = load_scenario(ROOT / "config" / "scenarios" / "paper-II.yaml")
    cfg = loaded.config
    pipe = make_pipeline(cfg, None, loaded.scenario.trajectory)
    if backend_name == "inprocess":
        io = InProcessIO(Plant.from_scenario(loaded))
    else:
        io = LoopbackIO("integrator", x0_m=0.125)
    io.open()
    loop = RtLoop(io, pipe, cfg.loop, clock=NoSleepClock(), auto_enable=True, ring_capacity=cycles + 100)
    t0 = time.perf_counter()
    res = loop.run(max_cycles=cycles)
    wall = time.perf_counter() - t0
    print(f"== one cycle, {backend_name} backend: {wall / res['cycles'] * 1e6:.1f} us per cycle over {res['cycles']} cycles"
          f" (faults: {res['faults'] or 'none'})")
    print(f"   compute read..write [us]  {_fmt(res['compute_us'])}")
    for s, st in res["stages"].items():
        print(f"     {s:<10}    {_fmt(st)}")
    return loop


def net_allocation(loop, cycles):
    import gc

    loop._reset_state()
    loop.enable()
    for k in range(200):
        loop.step_cycle(k * 1e-3, time.monotonic(), 1e-3, 0.0)
    gc.collect()
    gc.disable()
    b0 = sys.getallocatedblocks()
    for k in range(200, 200 + cycles):
        loop.step_cycle(k * 1e-3, time.monotonic(), 1e-3, 0.0)
    b1 = sys.getallocatedblocks()
    gc.enable()
    print(f"== net allocated blocks after {cycles} cycles: {b1 - b0} ({(b1 - b0) / cycles:.4f} per cycle)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--no-rt", action="store_true")
    a = ap.parse_args()
    latency(a.seconds, not a.no_rt)
    loop = cycle_cost("inprocess", a.cycles)
    net_allocation(loop, 5000)
    loop = cycle_cost("loopback", a.cycles)
    net_allocation(loop, 5000)


if __name__ == "__main__":
    main()
