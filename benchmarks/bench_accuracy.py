#!/usr/bin/env python3
"""Integration accuracy of the plant's fixed-step RK4 against scipy Radau (rtol 1e-10) on every shipped
scenario, and its cost.

    .venv/bin/python benchmarks/bench_accuracy.py [--scenario NAME...] [--seconds S] [--steps US...]
                                                  [--cache DIR] [--no-synthetic] [--strict]

Command sequences, each replayed sample by sample with ZOH on the scenario's simulated plant (its deviations,
valve, overlap, friction extras, relief, loads; no computation delay: the commands are replayed as they reached
the valve), from rest at the scenario's start:
* synthetic: reversal_command() of presscontrol.sim.verify on the nominal plant (1.5 s: 0.8 Hz + 7 Hz sines and
  a 0.5 V step), and step_command(): +-2 V steps (0.6 s);
* closed loop, for every config/scenarios/*.yaml: the command of the EDO (``runner.default_controller()``)
  on that scenario, replayed over the window of WINDOWS that holds its stiff events (the first velocity
  reversal at 6 s on trajectory I/II, the load steps of the mismatch scenarios, the first fast move and stop,
  the workpiece contact, hold and release), from the state the replay reaches at the window's start
  (``--seconds S``: over 0..S s from rest instead).
For each sub-step h: max |x1 - x1_ref|, max |p - p_ref|, the cost of one 1 ms step and how many samples had an
event that the plant integrated again with finer sub-steps (plant.EVENT_REFINE); then PASS/FAIL of the
floor 1e-8 m / 10 Pa at each scenario's own ``plant.substep_s``. Radau takes ~7 s of wall time per simulated
second here; ``--cache DIR`` keeps the references (keyed by scenario, command and plant) between runs.
Exit 1 with --strict if a floor fails.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_scenario  # noqa: E402
from presscontrol.params import SensorParams  # noqa: E402
from presscontrol.sim import runner, verify  # noqa: E402
from presscontrol.sim.plant import Plant  # noqa: E402

H_US = (25.0, 50.0, 100.0, 200.0, 250.0, 1e3 / 3, 500.0)
FLOOR_X_M = 1e-8
FLOOR_P_PA = 10.0


#: per scenario, the window [t_a, t_b] in s that holds its stiff events (Radau costs ~1 min per simulated second
#: on a loaded VM, so not the whole scenario): trajectory I/II's first reversal at 6 s, mismatch's load steps,
#: the first fast move and its stop, the workpiece contact, hold and release
WINDOWS = {"paper-I": (5.0, 7.0), "mismatch-I": (8.5, 10.0), "hardware-I": (5.0, 7.0), "paper-II": (4.5, 6.0),
           "mismatch-II": (1.5, 3.0), "hardware-II": (4.5, 6.0), "moves": (0.4, 2.6), "workpiece": (2.4, 5.2),
           "valve-gain-high": (5.0, 7.0), "valve-gain-low": (5.0, 7.0)}


def make_plant(ls, x0, h=None, nominal=False, state=None):
    pp = ls.scenario.plant if not nominal else dataclasses.replace(
        ls.scenario.plant, valve=type(ls.scenario.plant.valve)(), deviations=type(ls.scenario.plant.deviations)(),
        friction=type(ls.scenario.plant.friction)())
    if h is not None:
        pp = dataclasses.replace(pp, substep_s=h)
    loads = () if nominal else ls.scenario.loads
    p = Plant(ls.config.press, pp, SensorParams(), loads, base_dir=ls.path.parent)
    p.reset(x0)
    if state is not None:  # (t, x1, x2, p1, p2, spool, spool rate): start inside a run
        p.t_s, p.x1_m, p.x2_mps, p.p1_pa, p.p2_pa, p.spool_v, p.spool_vps = state
    return p


def reference(ls, u, x0, nominal, cache: Path | None, state=None):
    key = hashlib.sha1(np.asarray(u).tobytes() + repr((str(ls.path), x0, nominal, state, ls.scenario.plant.valve,
                                                        ls.scenario.plant.deviations, ls.scenario.plant.friction,
                                                        ls.scenario.loads)).encode()).hexdigest()[:16]
    f = cache / f"radau-{ls.name}-{key}.npy" if cache else None
    if f is not None and f.is_file():
        return np.load(f), 0.0
    t0 = time.perf_counter()
    ref = verify.radau_states(make_plant(ls, x0, nominal=nominal, state=state), u)
    wall = time.perf_counter() - t0
    if f is not None:
        cache.mkdir(parents=True, exist_ok=True)
        np.save(f, ref)
    return ref, wall


def table(title, ls, u, x0, steps, cache, nominal=False, state=None):
    ref, wall = reference(ls, u, x0, nominal, cache, state)
    print(f"\n{title}: {len(u)} samples, Radau reference in {wall:.1f} s{' (cached)' if not wall else ''}; "
          f"velocity {ref[:, 2].min() * 1e3:.1f}..{ref[:, 2].max() * 1e3:.1f} mm/s, "
          f"p {min(ref[:, 3].min(), ref[:, 4].min()) * 1e-6:.2f}..{max(ref[:, 3].max(), ref[:, 4].max()) * 1e-6:.2f} MPa")
    print("| h | sub-steps per 1 ms | max abs dx1 | max abs dp | cost per 1 ms step | samples refined |")
    print("|---|---|---|---|---|---|")
    out = {}
    for h in steps:
        p = make_plant(ls, x0, h, nominal, state)
        t0 = time.perf_counter()
        rk = verify.rk4_states(p, u)
        cost = (time.perf_counter() - t0) / len(u)
        e = verify.compare(rk, ref)
        out[h] = e
        print(f"| {h * 1e6:.0f} us | {p.n_sub} | {e['x1_m']:.2e} m | {e['p_pa']:.3g} Pa | {cost * 1e6:.1f} us "
              f"| {p.refined_samples} |")
    return out


def _steps(us, h0):
    """The sub-steps to try [s] (rounded to the ns, so that 200 us and 2e-4 s are one), h0 included."""
    return sorted({round(h * 1e-6, 9) for h in (us or H_US)} | {round(h0, 9)})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", nargs="*", default=None, help="scenario names (default: every config/scenarios/*.yaml)")
    ap.add_argument("--seconds", type=float, default=None,
                    help="replay each closed-loop sequence over 0..S s instead of the scenario's window (WINDOWS)")
    ap.add_argument("--steps", type=float, nargs="+", default=None, help="sub-steps to try, in us")
    ap.add_argument("--cache", default=None, help="directory for the Radau references")
    ap.add_argument("--no-synthetic", action="store_true")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a floor fails")
    args = ap.parse_args()
    cache = Path(args.cache) if args.cache else None
    files = sorted((ROOT / "config" / "scenarios").glob("*.yaml"))
    if args.scenario:
        files = [f for f in files if f.stem in args.scenario]
    results = []
    nominal = load_scenario(ROOT / "config" / "scenarios" / "paper-I.yaml")
    default_h = nominal.scenario.plant.substep_s
    if not args.no_synthetic:
        steps = _steps(args.steps, default_h)
        e = table("synthetic reversal command (nominal plant)", nominal, verify.reversal_command(1500), 0.1, steps, cache, True)
        results.append(("synthetic reversal", default_h, e[default_h]))
        e = table("+-2 V steps (nominal plant)", nominal, verify.step_command(600), 0.1, steps, cache, True)
        results.append(("+-2 V steps", default_h, e[default_h]))
    name = runner.default_controller()
    for f in files:
        ls = load_scenario(f)
        h0 = ls.scenario.plant.substep_s
        steps = _steps(args.steps, h0)
        ta, tb = WINDOWS.get(ls.name, (0.0, 7.0)) if args.seconds is None else (0.0, args.seconds)
        tb = min(tb, ls.scenario.duration_s)
        res = runner.simulate(ls, runner.make_controller(ls, name), duration_s=tb)
        u = res.column("u_v").tolist()
        x0 = float(res.column("x1_true_m")[0])
        ka = int(round(ta / 1e-3))
        # the state at t_a: the recorded commands replayed up to there (any accurate start will do)
        p = make_plant(ls, x0)
        for uk in u[:ka]:
            p.step(uk)
        state = (p.t_s, p.x1_m, p.x2_mps, p.p1_pa, p.p2_pa, p.spool_v, p.spool_vps)
        e = table(f"{ls.name}: closed-loop command of {name}, {ta:g}-{tb:g} s", ls, u[ka:], x0, steps, cache,
                  state=state)
        results.append((ls.name, h0, e[h0]))
    print("\nfloor 1e-8 m / 10 Pa at each sequence's own sub-step:")
    ok = True
    for what, h, e in results:
        good = e["x1_m"] <= FLOOR_X_M and e["p_pa"] <= FLOOR_P_PA
        ok &= good
        print(f"{'PASS' if good else 'FAIL'}  {what:<22} h {h * 1e6:.0f} us  max|dx1| {e['x1_m']:.2e} m  max|dp| {e['p_pa']:.3g} Pa")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    sys.exit(main())
