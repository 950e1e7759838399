"""The comparison of issues 3 and 7: every controller on every shipped scenario, and the EDO's targets.

    .venv/bin/python benchmarks/compare_table.py [--controller NAME...] [--json FILE] [--quick]

Runs every config/scenarios/*.yaml (paper-I/II, mismatch-I/II, hardware-I/II, moves, workpiece; 1 kHz, the
scenarios' realistic sensors, each over its whole duration) on both cores, prints the table (the same as
``pressctl compare``, with rms du per cycle) and each target with PASS/FAIL (issue 7, "what it must show"):

* EDO max|e| <= 2 um nominal (paper-I, paper-II);
* <= 3 um with mismatch, outside the 0.3 s after each load step (mismatch-I, mismatch-II);
* <= 20 um hardware-like trajectory I (hardware-I), <= 40 um on moves;
* and on each of these the EDO at or below every other controller run (same metric).

``--quick`` runs trajectory I for 24 s only (it still contains the load step and two velocity reversals).
Exit 1 if a target fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from presscontrol.commands.compare import DEFAULT_CONTROLLERS, format_table, run_all  # noqa: E402

SCENARIOS = tuple(p.stem for p in sorted((ROOT / "config" / "scenarios").glob("*.yaml")))
# (scenario, metric key, bound [m], text)
FLOORS = (
    ("paper-I", "max_abs_error_true_m", 2e-6, "EDO max|e|, trajectory I nominal"),
    ("paper-II", "max_abs_error_true_m", 2e-6, "EDO max|e|, trajectory II nominal"),
    ("mismatch-I", "max_abs_error_outside_steps_true_m", 3e-6, "EDO max|e| outside steps, trajectory I mismatch"),
    ("mismatch-II", "max_abs_error_outside_steps_true_m", 3e-6, "EDO max|e| outside steps, trajectory II mismatch"),
    ("hardware-I", "max_abs_error_true_m", 20e-6, "EDO max|e|, trajectory I hardware-like"),
    ("moves", "max_abs_error_true_m", 40e-6, "EDO max|e|, fast moves"),
)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", nargs="+", default=list(DEFAULT_CONTROLLERS))
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    if "edo" not in args.controller:
        args.controller.insert(0, "edo")
    jobs = []
    for scn in SCENARIOS:
        dur = 24.0 if (args.quick and scn.endswith("-I")) else None
        for c in args.controller:
            jobs.append((str(ROOT / "config" / "scenarios" / f"{scn}.yaml"), c, dur, False))
    t0 = time.perf_counter()
    results = [s for s, _ in run_all(jobs, 2)]
    wall = time.perf_counter() - t0
    print(format_table(results), end="")
    print(f"({len(jobs)} runs in {wall:.0f} s wall)\n")
    edo = {s["scenario"]: s for s in results if s["controller"] == "edo"}
    ok = True
    for scn, key, bound, text in FLOORS:
        v = edo[scn][key]
        good = v is not None and v <= bound
        ok &= good
        print(f"{'PASS' if good else 'FAIL'}  {text:<50} {v * 1e6:7.1f} um <= {bound * 1e6:g} um  ({scn})")
        others = [s for s in results if s["scenario"] == scn and s["controller"] != "edo" and s[key] is not None]
        best = min(others, key=lambda s: s[key], default=None)
        if best is not None:
            good = v is not None and v <= best[key]
            ok &= good
            print(f"{'PASS' if good else 'FAIL'}  {'EDO at or below every other controller':<50} {v * 1e6:7.1f} um vs "
                  f"{best['controller']} {best[key] * 1e6:.1f} um  ({scn})")
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results}, indent=2, default=str) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
