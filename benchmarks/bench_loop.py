"""Timing of the RT loop: wake-up lateness against the loopback backend, and the cost of one cycle.

    .venv/bin/python benchmarks/bench_loop.py [--seconds 10] [--no-rt] [--cycles 20000]

1. Latency (real clock, RT settings requested as ``pressctl latency`` does, the safety monitors in the
   supervise stage): lateness p50/p99/p99.9/max, compute p50/p99 per stage, overruns. Same figures as
   ``pressctl latency --seconds N``.
2. The rehearsal (``loop.rehearse``) A/B in ONE run: it is switched off and on every 250 cycles, and the
   recorded compute_us / t_<stage>_us of the two halves are compared (p50, p99, ratio). Paired in time, so
   the load of a shared machine falls on both alike (separate runs here differ by +-20 % from run to run).
3. Cost of one cycle with the in-process backend (the simulated press stepped in write) and with the
   loopback backend, on a clock that never sleeps: us per cycle and per stage (hot caches).
4. Net allocation of the cycle: ``sys.getallocatedblocks()`` before/after N cycles (0 = nothing kept).

Prints figures; asserts nothing (these VMs stall 5-100 ms, so only medians are trustworthy here).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_press_config, load_scenario  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.io.loopback import LoopbackIO  # noqa: E402
from presscontrol.params import TrajectoryParams  # noqa: E402
from presscontrol.rt.clock import NoSleepClock  # noqa: E402
from presscontrol.rt.loop import STAGES, RtLoop  # noqa: E402
from presscontrol.rt.setup import apply_rt, restore_rt  # noqa: E402
from presscontrol.safety.monitor import safety_loop_kwargs  # noqa: E402


def _fmt(s):
    return f"p50 {s['p50']:7.1f}  p99 {s['p99']:7.1f}  p99.9 {s['p999']:8.1f}  max {s['max']:8.1f}"


def _latency_loop(seconds, monitors=()):
    cfg = load_press_config(ROOT / "config" / "press.yaml")
    lp = cfg.loop
    pipe = make_pipeline(cfg, None, TrajectoryParams(kind="paper"))
    io = LoopbackIO("integrator", x0_m=0.125, stroke_m=cfg.press.stroke_m, period_s=1.0 / lp.rate_hz)
    io.open()
    kw = safety_loop_kwargs(cfg, monitors)
    loop = RtLoop(io, pipe, lp, auto_enable=True, ring_capacity=int(seconds * lp.rate_hz) + 200, **kw)
    return lp, pipe, loop


def latency(seconds, rt):
    lp, pipe, loop = _latency_loop(seconds)
    rep = apply_rt(lp, enabled=rt)
    try:
        res = loop.run(duration_s=seconds)
    finally:
        restore_rt(rep)
    print(f"== latency: {res['cycles']} cycles at {lp.rate_hz:g} Hz, loopback + safety monitors, {pipe.controller.name}, "
          f"{loop.clock.method}, rehearsals {res['rehearsals']}")
    for line in rep.lines():
        print(f"   {line}")
    print(f"   lateness [us]  {_fmt(res['lateness_us'])}")
    print(f"   compute  [us]  {_fmt(res['compute_us'])}")
    for s, st in res["stages"].items():
        print(f"     {s:<10}    {_fmt(st)}")
    print(f"   overruns {res['overruns']}, slots skipped {res['missed_slots']}")


def rehearsal_ab(seconds, rt, block=250):
    """The rehearsal off and on in alternate blocks of ``block`` cycles of one run (see the docstring)."""
    holder = {}

    def toggle(loop):  # a monitor: decides whether the rehearsal before the NEXT cycle runs
        loop._shadow = holder["shadow"] if (loop.cycle // block) % 2 else None
        return 0

    lp, pipe, loop = _latency_loop(seconds, monitors=(toggle,))
    holder["shadow"] = loop._shadow
    if loop._shadow is None:
        print("== rehearsal A/B: the rehearsal is off (loop.rehearse false, bus pacing or spin_us 0)")
        return
    rep = apply_rt(lp, enabled=rt)
    try:
        res = loop.run(duration_s=seconds)
    finally:
        restore_rt(rep)
    rows = loop.ring.rows()
    cols = loop.columns
    cyc = np.arange(len(rows)) + (res["cycles"] - len(rows))
    on = ((cyc - 1) // block) % 2 == 1
    closed = rows[:, cols.index("enabled")] == 1.0
    print(f"== rehearsal A/B in one run: {res['cycles']} cycles, off/on every {block}, {res['rehearsals']} rehearsals"
          f" (the spin window left >= 30 us in {100.0 * res['rehearsals'] / max(1, on[closed].sum()):.0f} % of the 'on' cycles)")
    print(f"   {'[us]':<16}{'off p50':>9}{'off p99':>9}{'on p50':>9}{'on p99':>9}{'on/off p50':>12}")
    for name in ("compute_us",) + tuple(f"t_{s}_us" for s in STAGES):
        v = rows[:, cols.index(name)]
        a, b = v[closed & ~on], v[closed & on]
        print(f"   {name:<16}{np.median(a):9.1f}{np.percentile(a, 99):9.1f}{np.median(b):9.1f}{np.percentile(b, 99):9.1f}"
              f"{np.median(b) / np.median(a):12.2f}")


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
    rehearsal_ab(a.seconds, not a.no_rt)
    loop = cycle_cost("inprocess", a.cycles)
    net_allocation(loop, 5000)
    loop = cycle_cost("loopback", a.cycles)
    net_allocation(loop, 5000)


if __name__ == "__main__":
    main()
