"""Cost of reading hostile configuration files (issue 9): how long and how much memory a refusal takes.

    .venv/bin/python benchmarks/bench_config.py [--repeat N] [--json]

Printed for each file: the median wall time of ``load_any`` (what ``pressctl config check`` runs) over N
repeats and the peak Python allocation of one call (tracemalloc). Files: the billion-laughs alias bomb
(9 levels of 9 aliases: 387 million values if expanded; main took 77 s and 2.4 GB), 900-deep nesting, a
5000-digit integer, a duplicated ``safety:`` section, and the shipped press configuration (accepted;
it includes loading and compiling the frame map it names).

Medians only: these VMs stall 5-100 ms every few hundred ms, so tails mean nothing here.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from presscontrol.config import load_any  # noqa: E402
from presscontrol.errors import ConfigError  # noqa: E402

BOMB = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{n}: &{n} [{', '.join(['*' + p] * 9)}]\n" for p, n in zip("abcdefgh", "bcdefghi"))


def cases() -> dict[str, str]:
    press = (ROOT / "config" / "press.yaml").read_text().replace(
        "frame_map: frames/", f"frame_map: {ROOT / 'config' / 'frames'}/")
    return {
        "alias bomb (9^9)": BOMB,
        "nesting 900 deep": "a: " + "[" * 900 + "]" * 900 + "\n",
        "5000-digit integer": press.replace("mass_kg: 175.0 ", "mass_kg: " + "1" * 5000 + " "),
        "duplicate safety:": press + "\nsafety:\n  enabled: false\n",
        "press.yaml (accepted)": press,
    }


def run_once(path: Path) -> str:
    try:
        load_any(path)
    except ConfigError:
        return "refused"
    return "accepted"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    out = []
    with tempfile.TemporaryDirectory() as d:
        for name, text in cases().items():
            p = Path(d) / "c.yaml"
            p.write_text(text)
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                verdict = run_once(p)
                times.append(time.perf_counter() - t0)
            tracemalloc.start()
            run_once(p)
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            out.append({"file": name, "verdict": verdict, "median_ms": statistics.median(times) * 1e3,
                        "peak_alloc_mb": peak / 1e6})
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for r in out:
            print(f"{r['file']:24s} {r['verdict']:9s} median {r['median_ms']:8.2f} ms   peak alloc {r['peak_alloc_mb']:6.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
