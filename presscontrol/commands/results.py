"""``pressctl results``: the per-part results of the press cycles (the SQLite database of docs/cycle.md).

    pressctl results [--db FILE | --record-dir DIR] [--last N] [--json] [--csv FILE] [--plot FILE.png]

Shows the newest N parts (default 20): cycle number, time, recipe, ok/nok (and the first failing element),
the key values, and below them the mean and standard deviation of each key value over the parts shown (and
Cpk where the recipe declares limits for it), so a drifting process shows before it makes scrap. ``--csv`` writes those rows, ``--plot`` the force-displacement
curves with the recipe's evaluation windows. Bad input exits 2; a database that cannot be read exits 1.
The database is opened read-only: nothing in it is changed. Names and reasons are shown with control
characters escaped; ``--json`` is strict JSON (a non-finite number is null). ``--csv`` and ``--plot`` replace
their file whole (never through a symbolic link, never the database itself).
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

DEFAULT_RECORD_DIR = "/var/lib/presscontrol"
#: --plot draws the curves of at most this many (the newest) of the parts shown: each curve is up to 10^6 points
PLOT_MAX_CURVES = 200
_SHOW = (("peak_force_n", 1e-3, "peak kN"), ("peak_position_m", 1e3, "at mm"), ("contact_position_m", 1e3, "contact mm"),
         ("hold_force_mean_n", 1e-3, "hold kN"), ("hold_force_min_n", 1e-3, "min kN"), ("hold_force_max_n", 1e-3, "max kN"),
         ("dwell_s", 1.0, "dwell s"), ("cycle_time_s", 1.0, "cycle s"))


def add_parser(sub) -> None:
    p = sub.add_parser("results", help="per-part results of the press cycles (force-displacement curves, ok/nok)",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--db", metavar="FILE", default=None, help="the results database (default: results.sqlite in --record-dir)")
    g.add_argument("--record-dir", metavar="DIR", default=DEFAULT_RECORD_DIR,
                   help=f"pressd's record directory (default {DEFAULT_RECORD_DIR})")
    p.add_argument("--last", metavar="N", type=_positive_int, default=20, help="the newest N parts (default 20, at most 100000)")
    p.add_argument("--json", action="store_true", help="print the parts as JSON")
    p.add_argument("--csv", metavar="FILE", default=None, help="write the parts' key values as CSV")
    p.add_argument("--plot", metavar="FILE.png", default=None, help=f"plot the force-displacement curves (of the newest {PLOT_MAX_CURVES} parts shown at most) with the evaluation windows")
    p.set_defaults(func=run)


def _positive_int(text):
    import argparse

    from presscontrol.cycle.store import MAX_READ

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a whole number >= 1") from None
    if not 1 <= n <= MAX_READ:
        shown = str(n) if len(str(n)) <= 20 else f"{str(n)[:12]}...({len(str(n))} digits)"
        raise argparse.ArgumentTypeError(f"got {shown}, expected a whole number in [1, {MAX_READ}]")
    return n


def run(args) -> int:
    from presscontrol.cycle.store import DB_NAME, ResultStore, StoreError
    from presscontrol.errors import ConfigError

    from presscontrol.commands._args import output_file, write_replacing

    path = Path(args.db) if args.db else Path(args.record_dir) / DB_NAME
    if not path.is_file():
        flag = "--db" if args.db else "--record-dir"
        why = f"{path} does not exist" if not os.path.lexists(path) else f"{path} is not a regular file"
        raise ConfigError([(flag, args.db or args.record_dir, f"an existing results database ({why})")])
    csv_path = output_file("--csv", args.csv, not_same_as=(path,)) if args.csv else None
    plot_path = output_file("--plot", args.plot, ".png", not_same_as=(path,)) if args.plot else None
    try:
        with ResultStore(path, readonly=True) as st:
            parts = st.parts(args.last)
            curves = {p["cycle"]: st.curve(p["cycle"]) for p in parts[-PLOT_MAX_CURVES:]} if plot_path else {}
    except StoreError as exc:
        print(f"pressctl results: {exc}", file=sys.stderr)
        return 1
    try:
        if args.json:
            print(json.dumps(_finite({"db": str(path), "parts": parts, "stats": stats(parts)}), indent=2, allow_nan=False))
        else:
            print(format_table(parts, path))
        sys.stdout.flush()
    except BrokenPipeError:  # pressctl results | head: the reader has what it wanted
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    try:
        if csv_path:
            write_replacing(csv_path, lambda tmp: write_csv(tmp, parts))
        if plot_path:
            write_replacing(plot_path, lambda tmp: plot(tmp, parts, curves))
    except OSError as exc:
        print(f"pressctl results: cannot write {exc.filename or csv_path or plot_path}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    return 0


def _finite(v):
    """``v`` with every non-finite float as None (strict JSON)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _text(v) -> str:
    """A stored text for the terminal: control characters escaped (a name or reason cannot move the cursor,
    clear the screen or break the table's rows)."""
    if v is None:
        return ""
    s = str(v)
    if any(ord(c) < 32 or 127 <= ord(c) < 160 for c in s):
        s = s.encode("unicode_escape").decode("ascii")
    return s


def _limits(parts, key):
    """(min, max) of a key value as the newest part's recipe declares them (evaluation.values), else None."""
    for p in reversed(parts):
        for d in p["evaluation"]:
            if d.get("element") == f"value {key}":
                num = [v if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None
                       for v in (d.get("min"), d.get("max"))]
                return tuple(num)
    return None


def stats(parts) -> dict:
    """Per key value over ``parts``: n, mean, std (sample) and, where the recipe declares limits for it,
    Cpk = min(max - mean, mean - min) / (3 std) (one-sided with one limit)."""
    from presscontrol.cycle.store import VALUE_COLUMNS

    out = {}
    for k in VALUE_COLUMNS:
        vals = [p[k] for p in parts if p.get(k) is not None and math.isfinite(p[k])]
        if vals:
            m = sum(vals) / len(vals)
            sd = math.sqrt(sum((v - m) * (v - m) for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
            out[k] = {"n": len(vals), "mean": m, "std": sd}
            lim = _limits(parts, k)
            if lim is not None and 0.0 < sd < math.inf and len(vals) > 1:
                lo, hi = lim
                sides = [x for x in ((hi - m) if hi is not None else None, (m - lo) if lo is not None else None) if x is not None]
                if sides:
                    out[k]["cpk"] = min(sides) / (3.0 * sd)
    out["ok"] = sum(1 for p in parts if p["result"] == "ok")
    out["nok"] = len(parts) - out["ok"]
    return out


def _f(v, scale):
    if v is None or not math.isfinite(v * scale):
        return "-" if v is None else str(v * scale)
    return f"{v * scale:.3f}" if abs(v * scale) < 1e9 else f"{v * scale:.4g}"


def format_table(parts, path) -> str:
    if not parts:
        return f"{path}: no parts yet"
    head = ["cycle", "time (UTC)", "recipe", "result"] + [h for _, _, h in _SHOW]
    rows = [[str(p["cycle"]), _text(p["wall_time"]), f"{_text(p['recipe'])} v{p['recipe_version']}", _text(p["result"])]
            + [_f(p.get(k), s) for k, s, _ in _SHOW] for p in parts]
    w = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w[i]) for i, c in enumerate(head))]
    for p, r in zip(parts, rows):
        lines.append("  ".join(c.rjust(w[i]) for i, c in enumerate(r)) + (f"  {_text(p['nok_reason'])}" if p["nok_reason"] else ""))
    st = stats(parts)
    lines.append(f"{len(parts)} parts: {st['ok']} ok, {st['nok']} nok")
    for k, s, h in _SHOW:
        if k in st:
            cpk = f"   Cpk {st[k]['cpk']:.2f}" if "cpk" in st[k] else ""
            lines.append(f"  {h:<11} mean {st[k]['mean'] * s:10.3f}   std {st[k]['std'] * s:8.3f}   (n {st[k]['n']}){cpk}")
    return "\n".join(lines)


def write_csv(path, parts) -> None:
    import csv

    from presscontrol.cycle.store import VALUE_COLUMNS

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("cycle", "wall_time", "part_id", "source", "recipe", "recipe_version", "result", "nok_reason") + VALUE_COLUMNS)
        for p in parts:
            w.writerow([p["cycle"], p["wall_time"], p["part_id"] or "", p["source"] or "", p["recipe"], p["recipe_version"],
                        p["result"], p["nok_reason"]] + ["" if p[k] is None else repr(p[k]) for k in VALUE_COLUMNS])


def plot(path, parts, curves) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(8, 5))
    boxes = {}
    for p in parts:
        c = curves.get(p["cycle"])
        if not c:
            continue
        ax.plot([x * 1e3 for x in c["x_m"]], [f * 1e-3 for f in c["force_n"]], lw=0.8,
                color="tab:blue" if p["result"] == "ok" else "tab:red", alpha=0.7)
        for d in p["evaluation"]:
            if "box" in d:
                boxes[d["element"]] = (d["box"], d["kind"])
    for name, (b, kind) in boxes.items():
        x0, x1, f0, f1 = b
        if kind == "threshold":
            ax.hlines(f0 * 1e-3, x0 * 1e3, x1 * 1e3, colors="tab:green", linestyles="--", label=name)
        else:
            ax.add_patch(Rectangle((x0 * 1e3, f0 * 1e-3), (x1 - x0) * 1e3, (f1 - f0) * 1e-3, fill=False,
                                   ec="tab:green" if kind == "pass" else "tab:red", lw=1.2, label=name))
    ax.set_xlabel("position x1 [mm]")
    ax.set_ylabel("force A1 p1 - A2 p2 [kN]")
    drawn = sum(1 for p in parts if curves.get(p["cycle"]))
    ax.set_title(f"{drawn} of {len(parts)} parts (blue ok, red nok)" + (f", the newest {PLOT_MAX_CURVES}" if len(parts) > PLOT_MAX_CURVES else ""))
    if boxes:
        ax.legend(loc="upper left", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
