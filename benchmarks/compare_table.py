"""The comparison of issue 3: every controller on the paper's experiments, and the EDO's floors.

    .venv/bin/python benchmarks/compare_table.py [--controller NAME...] [--json FILE] [--quick]

Runs paper-I, paper-II, mismatch-I, hardware-I, mismatch-II and hardware-II (config/scenarios, 1 kHz, the
scenarios' realistic sensors; trajectory I 0.5-120 s, hardware-I 0.5-48 s, trajectory II 0.5-6 s) on both
cores, prints the table (the same as ``pressctl compare``) and each floor with PASS/FAIL:

* EDO max|e| <= 5 um nominal (paper-I, paper-II);
* <= 10 um with mismatch, outside the 0.3 s after each load step (mismatch-I, mismatch-II);
* <= 60 um hardware-like (hardware-I, hardware-II).

``--quick`` runs trajectory I for 24 s only (it still contains the load step and two velocity reversals).
Exit 1 if a floor fails.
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

SCENARIOS = ("paper-I", "paper-II", "mismatch-I", "hardware-I", "mismatch-II", "hardware-II")
# (scenario, metric key, bound [m], text)
FLOORS = (
    ("paper-I", "max_abs_error_m", 5e-6, "EDO max|e|, trajectory I nominal"),
    ("paper-II", "max_abs_error_m", 5e-6, "EDO max|e|, trajectory II nominal"),
    ("mismatch-I", "max_abs_error_outside_steps_m", 10e-6, "EDO max|e| outside steps, trajectory I mismatch"),
    ("mismatch-II", "max_abs_error_outside_steps_m", 10e-6, "EDO max|e| outside steps, trajectory II mismatch"),
    ("hardware-I", "max_abs_error_m", 60e-6, "EDO max|e|, trajectory I hardware-like"),
    ("hardware-II", "max_abs_error_m", 60e-6, "EDO max|e|, trajectory II hardware-like"),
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
    if args.json:
        Path(args.json).write_text(json.dumps({"results": results}, indent=2, default=str) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
