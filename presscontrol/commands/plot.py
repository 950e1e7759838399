"""``pressctl plot``: a PNG of a recorded per-cycle file (a capture, ``pressctl run`` or ``pressctl sim``).

    pressctl plot FILE.csv [--out FILE.png] [--signals NAME...] [--from S] [--to S] [--config FILE]

Default panels, sharing the time axis: position (x1, the reference x1d, the true x1 of a simulation) [mm];
position error x1 - x1d [um]; the hydraulic force A1 p1 - A2 p2 (areas from ``--config``, default the
shipped press.yaml) and the external load of a simulation [kN]; chamber pressures p1, p2 [bar]; the valve
command u (and the spool of a simulation) [V]. Where a fault was latched (``fault_bits``; a simulation's
``input_fault``) every panel is shaded red and the top panel names the faults. ``--signals`` plots the named
columns instead (one panel per unit; ``force_n`` and ``e_m`` are computed when the file lacks them).
Default ``--out``: FILE with ``.png``. Exit 0; 2 for a file that is not a per-cycle file, an unknown signal
or a bad window (the message names it); 1 if matplotlib is missing (``pip install 'presscontrol[plots]'``).
"""

from __future__ import annotations

import math
from pathlib import Path

DERIVED = ("force_n", "e_m")


def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="plot a capture, run or sim CSV: position, error, force, pressures, command, faults",
                       description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("file", metavar="FILE.csv", help="per-cycle file (pressctl capture / run / sim)")
    p.add_argument("--out", default=None, metavar="FILE.png", help="where to write the PNG (default: FILE with .png)")
    p.add_argument("--signals", nargs="+", default=None, metavar="NAME",
                   help="columns to plot instead of the default panels (e.g. x1_m x2_true_mps u_v compute_us)")
    p.add_argument("--from", dest="t_from", type=float, default=None, metavar="S", help="start of the window [s of t_s]")
    p.add_argument("--to", dest="t_to", type=float, default=None, metavar="S", help="end of the window [s of t_s]")
    p.add_argument("--config", default=None, metavar="FILE", help="press configuration for the piston areas (default: the shipped press.yaml)")
    p.set_defaults(func=run)


def load(path: str):
    """(columns, data) of a per-cycle file; ConfigError naming the file when it is not one."""
    import numpy as np

    from presscontrol.errors import ConfigError
    from presscontrol.record import legacy_problem, read_csv

    p = Path(path)
    if not p.is_file():
        raise ConfigError([("FILE", path, "an existing per-cycle CSV file")])
    try:
        cols, data = read_csv(p)
    except (ValueError, StopIteration, OSError) as exc:
        raise ConfigError([("FILE", path, f"a per-cycle CSV with a header and numeric rows ({exc})")]) from None
    if "t_s" not in cols:
        raise ConfigError([("FILE", path, f"a per-cycle CSV with a t_s column (its header: {', '.join(cols[:8])}...)")])
    if data.shape[0] == 0:
        raise ConfigError([("FILE", path, "at least one row")])
    old = legacy_problem(cols)
    if old:
        raise ConfigError([("FILE", path, old)])
    return cols, np.asarray(data, dtype=float)


def series(cols, data, name: str, areas=None):
    """One column by name, or a derived one: ``force_n`` (A1 p1 - A2 p2), ``e_m`` (x1 - x1d)."""
    from presscontrol.hydraulics import hydraulic_force_n

    if name in cols:
        return data[:, cols.index(name)]
    if name == "force_n" and "p1_pa" in cols and "p2_pa" in cols and areas is not None:
        return hydraulic_force_n(data[:, cols.index("p1_pa")], data[:, cols.index("p2_pa")], *areas)
    if name == "e_m" and "x1_m" in cols and "x1d_m" in cols:
        return data[:, cols.index("x1_m")] - data[:, cols.index("x1d_m")]
    return None


def default_panels(cols) -> list[tuple[str, list[tuple[str, str, dict]]]]:
    """[(y label, [(column, legend, line style), ...]), ...] for the columns this file has."""
    thin = {"lw": 0.7}
    panels = []
    # every file records the measured x1_m; a simulated press also its true x1_true_m
    pos = [("x1_m", "x1 (measured)", {"lw": 1.0})]
    if "x1d_m" in cols:
        pos.append(("x1d_m", "x1d (reference)", {"lw": 0.9, "ls": "--"}))
    if "x1_true_m" in cols:
        pos.append(("x1_true_m", "x1 (true, simulated)", {"lw": 0.6, "alpha": 0.7}))
    panels.append(("position [mm]", pos))
    if "x1d_m" in cols or "e_m" in cols:
        panels.append(("position error x1 - x1d [um]", [("e_m", "e", thin)]))
    if "p1_pa" in cols and "p2_pa" in cols:
        force = [("force_n", "A1 p1 - A2 p2 (hydraulic)", thin)]
        if "load_n" in cols:
            force.append(("load_n", "external load (simulated)", {"lw": 0.7, "ls": "--"}))
        panels.append(("force [kN]", force))
        panels.append(("pressure [bar]", [("p1_pa", "p1 (cap side)", thin), ("p2_pa", "p2 (rod side)", thin)]))
    cmd = [("u_v", "u (valve command)", thin)]
    if "spool_v" in cols:
        cmd.append(("spool_v", "spool (simulated)", {"lw": 0.6, "alpha": 0.8}))
    panels.append(("valve command [V]", cmd))
    return panels


def signal_panels(cols, names) -> list[tuple[str, list[tuple[str, str, dict]]]]:
    """--signals: one panel per display unit, in the order the names first appear."""
    from presscontrol.viz import display_unit

    by_unit: dict[str, list] = {}
    for n in names:
        _, unit = display_unit(n)
        by_unit.setdefault(unit or "-", []).append((n, n, {"lw": 0.8}))
    return [(", ".join(n for n, _, _ in lines) + f" [{u}]", lines) for u, lines in by_unit.items()]


def make_figure(cols, data, signals=None, areas=None, title=""):
    """The matplotlib Figure (not saved); its axes carry labels with units."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from presscontrol.rt.loop import fault_names
    from presscontrol.viz import display_unit, fault_spans

    cols = tuple(cols)
    t = data[:, cols.index("t_s")]
    panels = signal_panels(cols, signals) if signals else default_panels(cols)
    fig, axes = plt.subplots(len(panels), 1, figsize=(11, 1.9 * len(panels) + 1.0), sharex=True, squeeze=False)
    axes = axes[:, 0]
    if "fault_bits" in cols:
        spans = [(a, b, ", ".join(fault_names(bits))) for a, b, bits in fault_spans(t, data[:, cols.index("fault_bits")])]
    elif "input_fault" in cols:
        spans = [(a, b, "input fault") for a, b, _ in fault_spans(t, data[:, cols.index("input_fault")])]
    else:
        spans = []
    for ax, (ylabel, lines) in zip(axes, panels):
        for name, legend, style in lines:
            y = series(cols, data, name, areas)
            if y is None:
                continue
            k, _unit = display_unit(name)
            if name == "e_m":
                k = 1e6  # um: the error is small beside the stroke
            ax.plot(t, y * k, label=legend, **style)
        for a, b, _names in spans:
            ax.axvspan(a, max(b, a + 1e-3), color="tab:red", alpha=0.15, lw=0)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        if len(lines) > 1:
            ax.legend(loc="upper right", fontsize=7)
    if spans:
        top = axes[0]
        names = sorted({n for _, _, n in spans})
        from matplotlib.patches import Patch

        handles, labels = top.get_legend_handles_labels()
        handles.append(Patch(color="tab:red", alpha=0.3))
        labels.append("fault latched: " + "; ".join(names))
        top.legend(handles, labels, loc="upper right", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def run(args) -> int:
    from presscontrol.errors import ConfigError

    cols, data = load(args.file)
    problems = []
    if args.signals:
        for n in args.signals:
            if n not in cols and n not in DERIVED:
                problems.append(("--signals", n, f"a column of {args.file} (or force_n, e_m): " + ", ".join(cols)))
    for opt, v in (("--from", args.t_from), ("--to", args.t_to)):
        if v is not None and not math.isfinite(v):
            problems.append((opt, v, "a finite time in s"))
    out = Path(args.out) if args.out else Path(args.file).with_suffix(".png")
    if out.is_dir():
        problems.append(("--out", str(out), "a file name (this is a directory)"))
    elif not out.parent.is_dir():
        problems.append(("--out", str(out), f"a file in an existing directory ({out.parent} does not exist)"))
    if problems:
        raise ConfigError(problems)
    t = data[:, cols.index("t_s")]
    lo = -math.inf if args.t_from is None else args.t_from
    hi = math.inf if args.t_to is None else args.t_to
    keep = (t >= lo) & (t <= hi)
    if not keep.any():
        raise ConfigError([("--from/--to", f"{args.t_from}..{args.t_to}", f"a window inside the file's t_s {t[0]:g}..{t[-1]:g} s")])
    data = data[keep]
    areas = None
    if "p1_pa" in cols and "p2_pa" in cols:
        from presscontrol.viz import press_areas

        areas = press_areas(args.config)
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("pressctl plot: error: matplotlib is not installed: pip install 'presscontrol[plots]'", file=__import__("sys").stderr)
        return 1
    import matplotlib.pyplot as plt

    span = f"t_s {data[0, cols.index('t_s')]:g} .. {data[-1, cols.index('t_s')]:g} s, {data.shape[0]} cycles"
    fig = make_figure(cols, data, args.signals, areas, title=f"{Path(args.file).name}  ({span})")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(out)
    return 0
