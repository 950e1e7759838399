#!/usr/bin/env python3
"""Cost of the simulated press: one 1 ms plant step (median, p99) and real-time factors of trajectory I.

    .venv/bin/python benchmarks/bench_plant.py [--scenario FILE] [--duration S] [--strict]

1. A closed-loop run of the scenario (default paper-I, 120 s, the realistic sensors) with the EDO pipeline if
   presscontrol.control.pipeline exists, else the P stand-in (printed): real-time factor of plant + controller
   + recording.
2. The plant alone replays that run's command sequence: per-step cost (step + sensor reading) median/p99 and the
   plant-alone real-time factor. Floor: >= 20x real time on one core. Prints PASS/FAIL; exits 1 on FAIL only
   with --strict. Timing is wall-clock on a shared VM: read medians, not maxima.
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_scenario  # noqa: E402
from presscontrol.sim import runner  # noqa: E402
from presscontrol.sim.plant import Plant  # noqa: E402

FLOOR_RTF = 20.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "config" / "scenarios" / "paper-I.yaml"))
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--strict", action="store_true", help="exit 1 if the floor is missed")
    args = ap.parse_args()
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        pinned = "pinned to one core"
    except (AttributeError, OSError):
        pinned = "not pinned"
    ls = load_scenario(args.scenario)
    T = args.duration or ls.scenario.duration_s
    name = runner.default_controller()
    pipe = runner.make_controller(ls, name)
    kind = f"{name} pipeline (presscontrol.control.pipeline)" if name != "p" else "P stand-in (no control package)"
    plant = Plant.from_scenario(ls)
    print(f"scenario {ls.name}: {T:g} s, sub-step {plant.h * 1e6:g} us ({plant.n_sub} RK4 steps per 1 ms), "
          f"{len(ls.scenario.loads)} load(s), delay {ls.scenario.computation_delay_samples} sample(s); {pinned}")
    gc.collect()
    res = runner.simulate(ls, pipe, duration_s=T, controller=name)
    s = res.summary()
    print(f"closed loop, plant + {kind} + recording: {s['wall_s']:.2f} s wall for {s['duration_s']:g} s, "
          f"real-time factor {s['realtime_factor']:.1f}x  (max|e| {s['max_abs_error_true_m'] * 1e6:.2f} um)")

    u_seq = res.column("u_v").tolist()
    plant = Plant.from_scenario(ls)
    step, measure = plant.step, plant.measure
    clock = time.perf_counter_ns
    costs = [0] * len(u_seq)
    gc.collect()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for k, u in enumerate(u_seq):
            a = clock()
            measure()
            step(u)
            costs[k] = clock() - a
        wall = time.perf_counter() - t0
    finally:
        gc.enable()
    costs_us = sorted(c / 1e3 for c in costs)
    n = len(costs_us)
    med = statistics.median(costs_us)
    p99 = costs_us[int(0.99 * (n - 1))]
    rtf = len(u_seq) * plant.dt_s / wall
    print(f"plant step (measure + step, 1 ms): median {med:.1f} us, p99 {p99:.1f} us, mean {sum(costs_us) / n:.1f} us, "
          f"max {costs_us[-1]:.0f} us over {n} steps")
    print(f"plant alone: real-time factor {rtf:.1f}x (median-based {1e3 / med:.1f}x)")
    ok = rtf >= FLOOR_RTF
    print(f"{'PASS' if ok else 'FAIL'}: plant alone {rtf:.1f}x real time, floor {FLOOR_RTF:g}x")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    sys.exit(main())
