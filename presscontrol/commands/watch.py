"""``pressctl watch``: a live view of the running axis (like LinuxCNC's halmeter), from every cycle.

    pressctl watch [--socket PATH] [--hz N] [--window S] [--scope NAME...] [--once | --frames N]

Maps the RT loop's per-cycle ring (``/dev/shm/pressd-*``, named in ``status``; the service's group may read
it) READ-ONLY, like the supervisor does, and redraws 10 times a second (``--hz``, 1..20): for each signal the
newest value and the minimum, maximum and peak-to-peak over the last ``--window`` seconds (default 1 s) of
EVERY cycle, so a limit cycle the 10 Hz status samples would hide shows as a peak-to-peak: position,
reference, error, velocity, force (A1 p1 - A2 p2), pressures (bar), valve command, then the state and the
faults (from ``status``), and the loop timing (period, lateness, compute, overruns, missed slots).
``--scope NAME...`` adds a strip chart per signal over the window (min/max per column: nothing is lost to
decimation); ``--scope`` alone shows x1_m, e_m and u_v. Ctrl-C ends it. ``--once`` prints one frame and
exits (for scripts); ``--frames N`` stops after N. It never writes to the daemon: it only reads the ring and
asks ``status``. Exit 0; 2 bad arguments (an unknown signal is named); 3 the daemon or its ring not reachable.
"""

from __future__ import annotations

import math
import shutil
import sys
import time

import numpy as np

from presscontrol.commands.operator import DEFAULT_SOCKET, EXIT_UNREACHABLE, Connection, Unreachable

#: (label, column or derived name, factor, unit, digits)
METER = (
    ("position x1", "x1_m", 1e3, "mm", 3),
    ("reference x1d", "x1d_m", 1e3, "mm", 3),
    ("error x1-x1d", "e_m", 1e6, "um", 1),
    ("velocity", "x2_est_mps", 1e3, "mm/s", 2),
    ("force A1p1-A2p2", "force_n", 1e-3, "kN", 2),
    ("pressure p1", "p1_pa", 1e-5, "bar", 2),
    ("pressure p2", "p2_pa", 1e-5, "bar", 2),
    ("valve command u", "u_v", 1.0, "V", 4),
)
TIMING = (("period", "period_us"), ("lateness", "lateness_us"), ("compute", "compute_us"))
DEFAULT_SCOPE = ("x1_m", "e_m", "u_v")
DERIVED = ("e_m", "force_n")


def column(cols, rows: np.ndarray, name: str, areas=None):
    """A column of the snapshot by name, or a derived one (e_m = x1 - x1d, force_n = A1 p1 - A2 p2)."""
    idx = {c: i for i, c in enumerate(cols)}
    if name in idx:
        return rows[:, idx[name]]
    if name == "e_m" and "x1_m" in idx and "x1d_m" in idx:
        return rows[:, idx["x1_m"]] - rows[:, idx["x1d_m"]]
    if name == "force_n" and areas and "p1_pa" in idx and "p2_pa" in idx:
        from presscontrol.hydraulics import hydraulic_force_n

        return hydraulic_force_n(rows[:, idx["p1_pa"]], rows[:, idx["p2_pa"]], areas[0], areas[1])
    return None


def _num(v, nd) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{nd}f}"


def render_meter(cols, rows: np.ndarray, status: dict, areas=None) -> list[str]:
    """The meter lines for one frame from the newest rows (oldest first) and the last status."""
    from presscontrol.rt.loop import fault_names
    from presscontrol.viz import nmt_name

    n = rows.shape[0]
    out = []
    state = status.get("state", "?")
    alive = "" if status.get("rt_alive", True) else "   RT LOOP NOT REPORTING"
    t = column(cols, rows, "t_s")
    span = f"{(t[-1] - t[0]):.2f} s, {n} cycles" if n > 1 else f"{n} cycles"
    out.append(f"pressd {state}{alive}   hold valve {'open' if status.get('holding_valve_open') else 'closed'}   "
               f"node {nmt_name(status.get('io_device_state'))}   t {_num(t[-1] if n else None, 3)} s")
    latched = status.get("faults") or []
    fb = column(cols, rows, "fault_bits")
    ring_faults = fault_names(int(fb[-1])) if n and fb is not None and math.isfinite(fb[-1]) else []
    faults = sorted(set(latched) | set(ring_faults))
    out.append("faults  " + (", ".join(faults) if faults else "none")
               + (f"   (present now: {', '.join(status['active_faults'])})" if status.get("active_faults") else ""))
    out.append(f"{'':<17}{'now':>12}{'min':>12}{'max':>12}{'p-p':>12}   (every cycle of the last {span})")
    for label, name, k, unit, nd in METER:
        y = column(cols, rows, name, areas)
        if y is None or n == 0:
            out.append(f"{label:<17}{'-':>12}")
            continue
        y = y * k
        fin = y[np.isfinite(y)]
        lo, hi = (float(fin.min()), float(fin.max())) if fin.size else (math.nan, math.nan)
        out.append(f"{label:<17}{_num(float(y[-1]), nd):>12}{_num(lo, nd):>12}{_num(hi, nd):>12}"
                   f"{_num(hi - lo, nd):>12} {unit}")
    parts = []
    for label, name in TIMING:
        y = column(cols, rows, name)
        if y is not None and n:
            parts.append(f"{label} {_num(float(y[-1]), 0)} (max {_num(float(np.nanmax(y)), 0)}) us")
    for name in ("overruns", "missed_slots"):
        y = column(cols, rows, name)
        if y is not None and n:
            parts.append(f"{name} {int(y[-1])}")
    out.append("loop    " + "   ".join(parts))
    return out


def render_scope(cols, rows: np.ndarray, names, width: int, height: int = 6, areas=None) -> list[str]:
    """A strip chart per signal: ``width`` columns over the rows, each the min..max of its bin."""
    from presscontrol.viz import display_unit

    out = []
    n = rows.shape[0]
    plot_w = max(10, width - 14)
    for name in names:
        y = column(cols, rows, name, areas)
        k, unit = display_unit(name)
        if name == "e_m":
            k, unit = 1e6, "um"
        if y is None or n == 0:
            out.append(f"{name}: no data")
            continue
        y = y * k
        fin = y[np.isfinite(y)]
        if fin.size == 0:
            out.append(f"{name}: no finite data")
            continue
        lo, hi = float(fin.min()), float(fin.max())
        if hi - lo < 1e-12:
            lo, hi = lo - 0.5, hi + 0.5
        edges = np.linspace(0, n, plot_w + 1).astype(int)
        grid = [[" "] * plot_w for _ in range(height)]
        for j in range(plot_w):
            seg = y[edges[j]:max(edges[j + 1], edges[j] + 1)]
            seg = seg[np.isfinite(seg)]
            if seg.size == 0:
                continue
            r_hi = int(round((hi - seg.max()) / (hi - lo) * (height - 1)))
            r_lo = int(round((hi - seg.min()) / (hi - lo) * (height - 1)))
            for r in range(r_hi, r_lo + 1):
                grid[r][j] = "#" if r_lo > r_hi else "-"
        out.append(f"{name} [{unit}]   last {_num(float(y[-1]), 3)}")
        for r in range(height):
            tag = f"{hi:>11.4g} |" if r == 0 else (f"{lo:>11.4g} |" if r == height - 1 else " " * 11 + " |")
            out.append(tag + "".join(grid[r]))
    return out


def render_frame(cols, rows, status, areas=None, scope=(), width=100) -> str:
    lines = render_meter(cols, rows, status, areas)
    if scope:
        lines.append("")
        lines += render_scope(cols, rows, scope, width, areas=areas)
    return "\n".join(lines)


def add_parser(sub) -> None:
    p = sub.add_parser("watch", help="live view of pressd from every cycle (position, velocity, force, pressures, "
                                     "command, state, faults, loop timing), with a small scope",
                       description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("--socket", default=DEFAULT_SOCKET, metavar="PATH", help=f"pressd's socket (default {DEFAULT_SOCKET})")
    p.add_argument("--hz", type=float, default=10.0, metavar="N", help="redraws per second, 1..20 (default 10)")
    p.add_argument("--window", type=float, default=1.0, metavar="S",
                   help="seconds of cycles for min/max/p-p and the scope (default 1; at most the ring)")
    p.add_argument("--scope", nargs="*", default=None, metavar="NAME",
                   help="strip charts of these columns (default with no names: " + " ".join(DEFAULT_SCOPE) + ")")
    p.add_argument("--once", action="store_true", help="print one frame and exit")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="stop after N frames")
    p.set_defaults(func=run)


def _check(args) -> None:
    from presscontrol.errors import ConfigError

    problems = []
    if not (1.0 <= args.hz <= 20.0):
        problems.append(("--hz", args.hz, "a refresh rate in [1, 20] per second"))
    if not (math.isfinite(args.window) and 0.01 <= args.window <= 3600):
        problems.append(("--window", args.window, "a window in [0.01, 3600] s"))
    if args.frames is not None and args.frames < 1:
        problems.append(("--frames", args.frames, "at least 1"))
    if problems:
        raise ConfigError(problems)


def run(args) -> int:
    from presscontrol.errors import ConfigError
    from presscontrol.service.capture import RingReader

    _check(args)
    try:
        conn = Connection(args.socket)
    except Unreachable as exc:
        print(f"pressctl watch: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    try:
        st = conn.request({"cmd": "status"})
        info = st.get("ring")
        if not info:
            print("pressctl watch: pressd has no per-cycle ring yet (state "
                  f"{st.get('state')}); try again once it is up", file=sys.stderr)
            return EXIT_UNREACHABLE
        try:
            reader = RingReader(info["name"], info["columns"], info["rate_hz"])
        except OSError as exc:
            print(f"pressctl watch: cannot map {info.get('path')} read-only ({exc.strerror}): are you in the "
                  "service's group (presscontrol)?", file=sys.stderr)
            return EXIT_UNREACHABLE
        cols = reader.columns
        scope = None if args.scope is None else (tuple(args.scope) or DEFAULT_SCOPE)
        for name in scope or ():
            if name not in cols and name not in DERIVED:
                raise ConfigError([("--scope", name, "a ring column (or e_m, force_n): " + ", ".join(cols))])
        window = min(args.window, reader.capacity_s)
        areas = info.get("areas_m2")
        tty = sys.stdout.isatty() and not args.once
        period = 1.0 / args.hz
        frames = 1 if args.once else args.frames
        shown = 0
        try:
            while True:
                t0 = time.monotonic()
                rows = reader.last_seconds(window)
                width = shutil.get_terminal_size((100, 40)).columns
                frame = render_frame(cols, rows, st, areas, scope or (), width=width)
                if tty:
                    sys.stdout.write("\x1b[H\x1b[2J" + frame + "\n")
                else:
                    sys.stdout.write(frame + "\n\n")
                sys.stdout.flush()
                shown += 1
                if frames is not None and shown >= frames:
                    return 0
                time.sleep(max(0.0, period - (time.monotonic() - t0)))
                st = conn.request({"cmd": "status"})
                if (st.get("ring") or {}).get("name") != reader.name:
                    print("pressctl watch: the RT loop restarted (new ring); run watch again", file=sys.stderr)
                    return EXIT_UNREACHABLE
        except KeyboardInterrupt:
            return 0
        finally:
            reader.close()
    except Unreachable as exc:
        print(f"pressctl watch: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        conn.close()
