"""Identification over the spread of real presses: how close `pressctl identify` gets, and its cost.

    .venv/bin/python benchmarks/bench_identify.py [--presses N] [--seed S] [--max-steps K]

Draws N seeded presses from presscontrol.ident.spread.SPREAD (flow gain per edge +-30 %, overlap 0-0.1 V, bulk
modulus x0.6-1.3, viscous and Coulomb friction x0.5-2, mass x0.8-1.5, Stribeck ratio 1-1.5, leakage x0.5-3),
runs the identification stroke (config/scenarios/identify.yaml: 16.8 s, hardware-like sensor noise) on each,
fits the model from the shipped config/press.yaml and prints, per parameter, the median and worst relative
error (overlap: absolute, in mV), the replay error before/after and the wall time. Run it with nice: each fit
is 60-120 replays of the stroke (about 0.5 s each).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_press_config, load_scenario  # noqa: E402
from presscontrol.ident import spread  # noqa: E402
from presscontrol.ident.fit import NAMES, BaseModel, identify  # noqa: E402

REPORTED = ("flow_gain_a", "flow_gain_b", "overlap", "null_leakage", "bulk_modulus", "viscous_damping",
            "coulomb_friction", "stribeck_ratio", "mass")


def errors(theta, truth) -> dict:
    out = {}
    for i, n in enumerate(NAMES):
        if n not in REPORTED:
            continue
        if n == "overlap":
            out[n] = (theta[i] - truth[i]) * 1e3  # mV
        else:
            out[n] = 100.0 * (theta[i] / truth[i] - 1.0)  # %
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presses", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--max-steps", type=int, default=30)
    a = ap.parse_args(argv)
    loaded = load_scenario(ROOT / "config" / "scenarios" / "identify.yaml")
    base = BaseModel.from_config(load_press_config(ROOT / "config" / "press.yaml"))
    rng = np.random.default_rng(a.seed)
    rows = []
    for i in range(a.presses):
        press = spread.draw(rng)
        rec = spread.simulate_stroke(loaded, press, seed=a.seed + i)
        t0 = time.perf_counter()
        res = identify(rec, base, max_nfev=a.max_steps)
        wall = time.perf_counter() - t0
        e = errors(res.theta, spread.truth_theta(press))
        rows.append((e, res, wall))
        print(f"press {i}: " + "  ".join(f"{k} {v:+.2f}" for k, v in e.items())
              + f"  | x1 RMS {res.before['rms_x1_m'] * 1e6:.0f} -> {res.after['rms_x1_m'] * 1e6:.2f} um, "
              f"{res.evaluations} replays, {wall:.0f} s", flush=True)
    print(f"\n{a.presses} presses, seed {a.seed}: error of the identified value (overlap in mV, the rest in %)")
    print(f"{'parameter':<18} {'median |e|':>10} {'worst |e|':>10}")
    for n in REPORTED:
        v = np.abs([r[0][n] for r in rows])
        print(f"{n:<18} {np.median(v):>10.2f} {np.max(v):>10.2f}")
    walls = [r[2] for r in rows]
    before = [r[1].before["rms_x1_m"] * 1e6 for r in rows]
    after = [r[1].after["rms_x1_m"] * 1e6 for r in rows]
    print(f"replay x1 RMS: model median {np.median(before):.0f} um -> identified median {np.median(after):.2f} um "
          f"(worst {np.max(after):.2f} um)")
    print(f"fit wall time: median {np.median(walls):.0f} s, worst {np.max(walls):.0f} s; "
          f"replays median {np.median([r[1].evaluations for r in rows]):.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
