"""The supervise stage's cost with the safety monitors in the cycle (issue 8 item 3: declared monitor inputs).

    .venv/bin/python benchmarks/bench_supervise.py [--cycles 20000] [--repeats 3]

The production cycle of ``pressctl latency`` (loopback backend on the configuration's frame map, the default
controller on the paper's trajectory I, the safety monitor) on a clock that never sleeps but advances one
nominal period per cycle (so the controller and the reference see 1 kHz; the stage timings are real). Prints
the medians of ``compute_us`` (read..write) and ``t_supervise_us`` per repeat and their median.

It builds the loop from ``RtLoop`` + ``safety_loop_kwargs`` directly, so the same file measures another
checkout too (``PYTHONPATH=/path/to/checkout python benchmarks/bench_supervise.py --root /path/to/checkout``):
that is how the figures in the report compare this branch with main. Asserts nothing (these VMs stall).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path


class PacedNoSleepClock:
    """Never sleeps: ``sleep_until(deadline)`` returns the deadline; ``now()`` runs on with the real clock from
    there (stage timings are real, the loop's time advances one period per cycle)."""

    method = "paced-nosleep"

    def __init__(self):
        self.base = 0.0
        self.wake = time.perf_counter()

    def now(self):
        return self.base + (time.perf_counter() - self.wake)

    def sleep_until(self, deadline):
        self.base = deadline
        self.wake = time.perf_counter()
        return deadline


def once(root: Path, cycles: int):
    import numpy as np

    from presscontrol.config import load_press_config
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.frames import load_frame_map
    from presscontrol.io.loopback import LoopbackIO
    from presscontrol.params import TrajectoryParams
    from presscontrol.rt.loop import RtLoop
    from presscontrol.safety.monitor import safety_loop_kwargs

    cfg = load_press_config(root / "config" / "press.yaml")
    lp = dataclasses.replace(cfg.loop, settle_cycles=5)
    pipe = make_pipeline(cfg, None, TrajectoryParams(kind="paper"))
    io = LoopbackIO("integrator", x0_m=0.125, stroke_m=cfg.press.stroke_m, period_s=1.0 / lp.rate_hz,
                    frame_map=load_frame_map(root / "config" / cfg.frame_map))
    io.open()
    loop = RtLoop(io, pipe, lp, clock=PacedNoSleepClock(), auto_enable=True, ring_capacity=cycles + 10,
                  **safety_loop_kwargs(cfg))
    loop.run(max_cycles=cycles)
    c = loop.ring.column("compute_us")[100:]
    s = loop.ring.column("t_supervise_us")[100:]
    return float(np.median(c)), float(np.median(s)), loop.fault_bits


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]), help="checkout whose config/ to use")
    a = ap.parse_args()
    comp, sup = [], []
    for k in range(a.repeats):
        c, s, faults = once(Path(a.root), a.cycles)
        comp.append(c)
        sup.append(s)
        print(f"repeat {k + 1}: compute p50 {c:.2f} us, supervise p50 {s:.2f} us, faults {faults:#x}")
    print(f"median of {a.repeats}: compute p50 {statistics.median(comp):.2f} us, supervise p50 {statistics.median(sup):.2f} us")


if __name__ == "__main__":
    main()
