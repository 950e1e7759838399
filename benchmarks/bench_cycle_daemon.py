#!/usr/bin/env python3
"""What a press cycle costs the RT child of pressd outside the steady 1 kHz path: the one cycle in which the
``C_CYCLE`` record is compiled and started (unpickle the validated Recipe, build the sequencer with the
daemon's small curve buffer, start it from the measurement), and the one in which the result record is
packed at the cycle's end (key values, step times, JSON).

    .venv/bin/python benchmarks/bench_cycle_daemon.py [--repeat N]

Prints medians and the 99th percentile (the VM's stalls show in the maximum, which is printed but means
little here).
"""

from __future__ import annotations

import argparse
import json
import pickle
import statistics
import time
from pathlib import Path

from presscontrol.config import load_press_config
from presscontrol.cycle.pipeline import CyclePipeline
from presscontrol.cycle.recipe import load_recipe
from presscontrol.hydraulics import HydraulicModel
from presscontrol.service.rtchild import DAEMON_CURVE_POINTS

REPO = Path(__file__).resolve().parents[1]


def _q(ts, q):
    s = sorted(ts)
    return s[min(len(s) - 1, int(q * len(s)))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=500)
    a = ap.parse_args(argv)
    cfg = load_press_config(REPO / "config" / "press.yaml")
    recipe = load_recipe(REPO / "config" / "recipes" / "press-50kN.yaml", cfg)
    body = pickle.dumps(recipe, protocol=pickle.HIGHEST_PROTOCOL)
    pipe = CyclePipeline(HydraulicModel(cfg.press), cfg.control, cfg.control.default_controller, None, 0.02,
                         auto_start=False)
    start, end = [], []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        pipe.load(pickle.loads(body), DAEMON_CURVE_POINTS)
        pipe.start_cycle(0.0)
        t1 = time.perf_counter()
        pipe.end_cycle("bench")
        seq = pipe.seq
        t2 = time.perf_counter()
        rec = {"n": 1, "recipe": seq.recipe.name, "done": seq.done, "nok_reason": seq.nok_reason,
               "values": seq.key_values(), "steps": seq.step_times(), "t_start_s": seq.t_cycle0,
               "t_end_s": seq.t_cycle1, "fault_bits": 0}
        bytes([5]) + json.dumps(rec, default=str).encode()
        t3 = time.perf_counter()
        start.append((t1 - t0) * 1e6)
        end.append((t3 - t2) * 1e6)
    print(f"recipe record {len(body)} bytes (limit 60000)")
    for name, ts in (("compile + start (C_CYCLE)", start), ("result record (M_RESULT)", end)):
        print(f"{name:28s} median {statistics.median(ts):7.1f} us   p99 {_q(ts, 0.99):7.1f} us   max {max(ts):7.1f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
