#!/usr/bin/env python3
"""Integration accuracy of the plant's fixed-step RK4 against scipy Radau (rtol 1e-10), and its cost.

    .venv/bin/python benchmarks/bench_accuracy.py [--seconds S] [--synthetic-only]

Two command sequences, each replayed sample by sample with ZOH from rest at 0.1 m / 0.125 m:
* synthetic: reversal_command() of presscontrol.sim.verify (1.5 s: 0.8 Hz + 7 Hz sines and a 0.5 V step);
* closed loop: the command of an EDO (or P stand-in) run of paper-I, 0..S s (default 7 s, through the velocity
  reversal at 6 s).
For each sub-step h: max |x1 - x1_ref|, max |p - p_ref| and the cost of one 1 ms step. Radau takes ~7 s of wall
time per simulated second here.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_scenario  # noqa: E402
from presscontrol.params import SensorParams  # noqa: E402
from presscontrol.sim import runner, verify  # noqa: E402
from presscontrol.sim.plant import Plant  # noqa: E402

H = (1e-4, 2e-4, 2.5e-4, 1e-3 / 3, 5e-4, 1e-3)


def table(title, ls, u, x0):
    def mk(h):
        pp = dataclasses.replace(ls.scenario.plant, substep_s=h)
        p = Plant(ls.config.press, pp, SensorParams(), ls.scenario.loads, base_dir=ls.path.parent)
        p.reset(x0)
        return p

    t0 = time.perf_counter()
    ref = verify.radau_states(mk(2e-4), u)
    print(f"\n{title}: {len(u)} samples, Radau reference in {time.perf_counter() - t0:.1f} s; "
          f"velocity {ref[:, 2].min() * 1e3:.1f}..{ref[:, 2].max() * 1e3:.1f} mm/s")
    print("| h | sub-steps per 1 ms | max abs dx1 | max abs dp | cost per 1 ms step |")
    print("|---|---|---|---|---|")
    for h in H:
        p = mk(h)
        t0 = time.perf_counter()
        rk = verify.rk4_states(p, u)
        cost = (time.perf_counter() - t0) / len(u)
        e = verify.compare(rk, ref)
        print(f"| {h * 1e6:.0f} us | {p.n_sub} | {e['x1_m']:.2e} m | {e['p_pa']:.3g} Pa | {cost * 1e6:.1f} us |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=7.0, help="length of the closed-loop sequence")
    ap.add_argument("--synthetic-only", action="store_true")
    args = ap.parse_args()
    ls = load_scenario(ROOT / "config" / "scenarios" / "paper-I.yaml")
    table("synthetic reversal command (nominal plant)", ls, verify.reversal_command(1500), 0.1)
    if not args.synthetic_only:
        name = runner.default_controller()
        res = runner.simulate(ls, runner.make_controller(ls, name), duration_s=args.seconds)
        table(f"closed-loop command of {name} on paper-I, 0-{args.seconds:g} s", ls, res.column("u_v").tolist(),
              float(res.column("x1_m")[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
