"""Per-sample cost of the controllers' update (and the whole pipeline step), pure Python.

    .venv/bin/python benchmarks/bench_controllers.py [--samples N]

Feeds a recorded-like closed-loop signal (trajectory I on the nominal plant) and times each update with
perf_counter_ns; prints median and p99 in us. Floor: EDO update p99 <= 20 us (exit 1 if missed).
"""

from __future__ import annotations

import argparse
import gc
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_press_config  # noqa: E402
from presscontrol.control import make_controller  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.hydraulics import HydraulicModel  # noqa: E402
from presscontrol.params import TrajectoryParams  # noqa: E402
from presscontrol.trajectory import make_trajectory  # noqa: E402

FLOOR_EDO_P99_US = 20.0


def signals(n):
    tr = make_trajectory(TrajectoryParams(kind="paper"))
    out = []
    for k in range(n):
        t = k * 1e-3
        x, v, a, j = tr.eval(t)
        p2 = 8e6 + 4e6 * math.sin(0.5 * t)
        p1 = 4e6 + 2e6 * math.cos(0.5 * t)
        out.append((x + 1e-6 * math.sin(7 * t), v + 1e-4 * math.sin(40 * t), p1, p2, x, v, a, j, 1e-3))
    return out


def bench(fn, rows):
    pc = time.perf_counter_ns
    times = []
    app = times.append
    gc.disable()
    try:
        for r in rows:
            t0 = pc()
            fn(*r)
            app(pc() - t0)
    finally:
        gc.enable()
    times.sort()
    n = len(times)
    return statistics.median(times) / 1e3, times[int(0.99 * (n - 1))] / 1e3, times[-1] / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=60000)
    args = ap.parse_args(argv)
    cfg = load_press_config(ROOT / "config" / "press.yaml")
    model = HydraulicModel(cfg.press)
    rows = signals(args.samples)
    print(f"{'update of':<12}{'median us':>10}{'p99 us':>10}{'max us':>10}   ({args.samples} samples, Python {sys.version.split()[0]})")
    res = {}
    for name in ("edo", "edo_paper", "arc", "pid", "pid_ff"):
        c = make_controller(name, model, cfg.control)
        c.reset(*rows[0][:8])
        bench(c.update, rows[:2000])  # warm-up
        c.reset(*rows[0][:8])
        med, p99, mx = bench(c.update, rows)
        res[name] = p99
        print(f"{name:<12}{med:10.2f}{p99:10.2f}{mx:10.1f}")
    pipe = make_pipeline(cfg, "edo", TrajectoryParams(kind="paper"))
    prow = [(k * 1e-3, 1e-3, r[0], r[2], r[3]) for k, r in enumerate(rows)]
    pipe.reset(0.0, prow[0][2], prow[0][3], prow[0][4])
    med, p99, mx = bench(pipe.step, prow)
    print(f"{'pipeline':<12}{med:10.2f}{p99:10.2f}{mx:10.1f}   (estimate + reference + EDO + limit + columns)")
    ok = res["edo"] <= FLOOR_EDO_P99_US
    print(f"floor: EDO update p99 <= {FLOOR_EDO_P99_US:g} us: {res['edo']:.2f} us  {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
