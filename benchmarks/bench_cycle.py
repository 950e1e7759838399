"""Per-cycle cost of the press-cycle pipeline (force-capable EDO + the step sequencer) against the plain
position pipeline, pure Python, on the recorded closed loop of config/scenarios/press-cycle.yaml.

    .venv/bin/python benchmarks/bench_cycle.py [--controller edo]

Runs the cycle once on the simulated press and records the measurements (x1, p1, p2) the pipeline saw, then
replays them through a fresh pipeline of each kind, timing every ``step`` with perf_counter_ns (gc frozen and
disabled as in the RT loop). Prints the median and p99 in us per recipe step, and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_scenario  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.params import TrajectoryParams  # noqa: E402
from presscontrol.sim import runner  # noqa: E402

SCENARIO = ROOT / "config" / "scenarios" / "press-cycle.yaml"


def _pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="edo")
    args = ap.parse_args(argv)
    ld = load_scenario(SCENARIO)
    pipe = runner.make_controller(ld, args.controller)
    res = runner.simulate(ld, pipe, controller=args.controller)
    xs, p1s, p2s = (res.column(c).tolist() for c in ("x1_m", "p1_pa", "p2_pa"))
    steps = res.column("cycle_step").tolist()
    names = [s.name for s in pipe.seq.steps]
    plain = make_pipeline(ld.config, args.controller, TrajectoryParams(kind="hold", start_m=xs[0]))
    cyc = runner.make_controller(ld, args.controller)
    out = {}
    for label, p in (("position pipeline", plain), ("cycle pipeline", cyc)):
        p.reset(0.0, xs[0], p1s[0], p2s[0])
        gc.collect()
        gc.freeze()
        gc.disable()
        ns = []
        step = p.step
        clock = time.perf_counter_ns
        for k in range(len(xs)):
            t0 = clock()
            step(k * 1e-3, 1e-3, xs[k], p1s[k], p2s[k])
            ns.append(clock() - t0)
        gc.enable()
        gc.unfreeze()
        out[label] = ns
    print(f"{args.controller}: per-cycle step cost [us], {len(xs)} cycles of {SCENARIO.name} replayed")
    print(f"{'recipe step':<14}{'position median':>17}{'cycle median':>14}{'cycle p99':>11}{'ratio':>8}")
    for i, name in enumerate(names):
        idx = [k for k, s in enumerate(steps) if int(s) == i]
        if not idx:
            continue
        a = [out["position pipeline"][k] / 1e3 for k in idx]
        b = [out["cycle pipeline"][k] / 1e3 for k in idx]
        ma, mb = statistics.median(a), statistics.median(b)
        print(f"{name:<14}{ma:>17.1f}{mb:>14.1f}{_pct(b, 0.99):>11.1f}{mb / ma:>8.2f}")
    a = [v / 1e3 for v in out["position pipeline"]]
    b = [v / 1e3 for v in out["cycle pipeline"]]
    print(f"{'whole cycle':<14}{statistics.median(a):>17.1f}{statistics.median(b):>14.1f}{_pct(b, 0.99):>11.1f}"
          f"{statistics.median(b) / statistics.median(a):>8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
