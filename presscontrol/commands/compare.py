"""``pressctl compare``: run each controller on each scenario and print the paper's comparison table.

    pressctl compare --scenario FILE... [--controller NAME...] [--json FILE] [--plots DIR] [--duration S]

For every scenario x controller: max |e| after the scenario's metric_start_s, max |e| outside the
step_window_s after each load step, RMS e, peak |u| and rms(du) per sample (e = true position - reference, at
the sample instants). Default controllers: edo arc pid pid_ff edo_paper. Runs use both CPU cores (``--jobs``).
``--json FILE`` writes {"results": [{"scenario": stem, "controller": name, "max_abs_error_true_m": ...,
"max_abs_error_outside_steps_true_m": ..., "rms_error_true_m": ..., "peak_abs_u_v": ..., "rms_du_v": ... (rms of the
per-cycle command change, V), ...}, ...]}. ``--plots DIR``
writes per scenario the PNGs of the paper's figures 4-11: tracking errors of all controllers on one axis,
valve commands, chamber pressures, the EDO's parameter estimates. Exit 0, 1 if a run produced a non-finite
signal or a command the plant rejected, 2 on bad input.
"""

from __future__ import annotations

from presscontrol.commands._args import controller_problems, positive_seconds

import json
import math
import os
from pathlib import Path

DEFAULT_CONTROLLERS = ("edo", "arc", "pid", "pid_ff", "edo_paper")
#: signals kept for the plots (decimated), by column name
PLOT_COLUMNS = ("t_s", "x1_true_m", "x1d_m", "u_v", "p1_true_pa", "p2_true_pa", "b_hat_nspm", "d_hat_n")
PLOT_DECIMATE = 5


def add_parser(sub) -> None:
    p = sub.add_parser("compare", help="run controllers on scenarios and print the paper's comparison table",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    p.add_argument("--scenario", required=True, nargs="+", metavar="FILE", help="scenario YAML file(s)")
    p.add_argument("--controller", nargs="+", metavar="NAME", default=None,
                   help="registered controller(s) (pressctl config controllers lists them; default: " + " ".join(DEFAULT_CONTROLLERS) + ")")
    p.add_argument("--json", metavar="FILE", default=None, help="write the results as JSON to FILE")
    p.add_argument("--plots", metavar="DIR", default=None, help="write PNG plots into DIR (created if missing)")
    p.add_argument("--duration", metavar="S", type=positive_seconds, default=None,
                   help="simulated time in s (default: each scenario's duration_s)")
    p.add_argument("--jobs", metavar="N", type=int, default=None, help="parallel runs (default: the CPU count, at most 2)")
    p.set_defaults(func=run)

# ------------------------------------------------------------------------------------------------ runs
def run_one(job):
    """One scenario x controller in this process: (summary dict, plot data dict or None)."""
    import numpy as np

    from presscontrol.config import load_scenario
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.sim.runner import simulate

    path, controller, duration, want_plot = job
    loaded = load_scenario(path)
    pipe = make_pipeline(loaded.config, controller, loaded.scenario.trajectory)
    res = simulate(loaded, pipe, duration_s=duration, controller=controller)
    s = res.summary()
    s["scenario"] = loaded.name
    s["controller"] = controller
    s["finite"] = bool(np.isfinite(res.data[:, [res.columns.index(c) for c in ("x1_true_m", "u_v")]]).all())
    s["sat_samples"] = int(np.count_nonzero(res.column("sat"))) if "sat" in res.columns else 0
    s["input_fault_samples"] = int(np.count_nonzero(res.column("input_fault"))) if "input_fault" in res.columns else 0
    plot = None
    if want_plot:
        plot = {c: res.column(c)[::PLOT_DECIMATE].copy() for c in PLOT_COLUMNS if c in res.columns}
        e = res.error()  # the TRUE error x1_true_m - x1d_m, the one the summary reports
        # keep the error's peaks: per decimation bin, the sample of largest magnitude
        n = len(e) // PLOT_DECIMATE * PLOT_DECIMATE
        if n:
            blk = e[:n].reshape(-1, PLOT_DECIMATE)
            plot["e_true_m"] = blk[np.arange(blk.shape[0]), np.argmax(np.abs(blk), axis=1)]
            for c in plot:
                plot[c] = plot[c][: blk.shape[0]]
        plot["step_edges"] = tuple(res.step_edges)
        plot["metric_start_s"] = res.metric_start_s
    return s, plot


def run_all(jobs, n_jobs: int):
    """Run the jobs, in parallel over ``n_jobs`` processes when more than one; results in job order."""
    if n_jobs <= 1 or len(jobs) <= 1:
        return [run_one(j) for j in jobs]
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    # the longest runs first so that the two cores finish together
    order = sorted(range(len(jobs)), key=lambda i: -(jobs[i][2] or _scenario_duration(jobs[i][0])))
    with ctx.Pool(n_jobs) as pool:
        out = pool.map(run_one, [jobs[i] for i in order], chunksize=1)
    result = [None] * len(jobs)
    for i, r in zip(order, out):
        result[i] = r
    return result


_durations: dict = {}


def _scenario_duration(path) -> float:
    if path not in _durations:
        from presscontrol.config import load_scenario

        _durations[path] = load_scenario(path).scenario.duration_s
    return _durations[path]


# ------------------------------------------------------------------------------------------------ table
def _um(v) -> str:
    return f"{v * 1e6:9.1f}" if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else "        -"


def format_table(summaries) -> str:
    lines = []
    by_scn: dict = {}
    for s in summaries:
        by_scn.setdefault(s["scenario"], []).append(s)
    hdr = f"{'controller':<11}{'max|e| um':>10}{'outside um':>11}{'RMS e um':>10}{'peak|u| V':>10}{'rms du mV':>10}"
    for scn, rows in by_scn.items():
        r0 = rows[0]
        lines.append(f"{scn}  (t >= {r0.get('metric_start_s', 0.5):g} s, {r0.get('duration_s', 0):g} s simulated)")
        lines.append(hdr)
        for s in rows:
            du = s.get("rms_du_v")
            flag = "" if s.get("finite", True) and not s.get("bad_commands") else "  NON-FINITE/BAD COMMAND"
            lines.append(f"{s['controller']:<11}{_um(s.get('max_abs_error_true_m'))} {_um(s.get('max_abs_error_outside_steps_true_m'))}"
                         f"{_um(s.get('rms_error_true_m'))}{s.get('peak_abs_u_v', math.nan):10.2f}"
                         f"{(du * 1e3 if du is not None else math.nan):10.1f}{flag}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


# ------------------------------------------------------------------------------------------------ plots
#: controllers whose command chatters (the paper's literal sgn(s) at 1 kHz): drawn so they hide no other
CHATTERING = ("edo_paper",)


def _drawing_order(runs):
    """The chattering controllers first (underneath), the others in their order on top."""
    return [r for r in runs if r[0] in CHATTERING] + [r for r in runs if r[0] not in CHATTERING]


def _line_style(name: str, base_lw: float = 0.8) -> dict:
    if name in CHATTERING:
        return {"lw": 0.4, "alpha": 0.45, "color": "0.55", "zorder": 1}
    return {"lw": base_lw, "zorder": 3}


def write_plots(plot_dir: Path, results) -> list[Path]:
    """PNGs per scenario: tracking errors (figs 4/5), commands (6/7), pressures (8/9), estimates (10/11)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    written = []
    by_scn: dict = {}
    for s, d in results:
        if d is not None:
            by_scn.setdefault(s["scenario"], []).append((s["controller"], d))

    def save(fig, name):
        p = plot_dir / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    for scn, runs in by_scn.items():
        # errors (fig 4/5), clipped to the metric window: the first samples are the enable. The chattering
        # controllers (the paper's own gains) are drawn first, thin, pale and underneath, so they hide none
        # of the others
        fig, ax = plt.subplots(figsize=(10, 4.5))
        for name, d in _drawing_order(runs):
            t = d["t_s"]
            m = t >= d["metric_start_s"]
            ax.plot(t[m], d["e_true_m"][m] * 1e6, label=name, **_line_style(name))
        for edge in runs[0][1]["step_edges"]:
            ax.axvline(edge, color="0.6", lw=0.6, ls=":")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("position error x1 - x1d [um]")
        ax.set_title(f"{scn}: tracking error")
        ax.set_yscale("symlog", linthresh=10.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
        save(fig, f"{scn}-error.png")
        # commands (fig 6/7): a chattering controller's +-9 V would set the scale and cover the others' 2 V,
        # so it gets its own axis below them
        loud = [(n, d) for n, d in runs if n in CHATTERING]
        quiet = [(n, d) for n, d in runs if n not in CHATTERING]
        groups = [g for g in (quiet, loud) if g]
        fig, axes = plt.subplots(len(groups), 1, figsize=(10, 4.5 if len(groups) == 1 else 6.5), sharex=True,
                                 squeeze=False, gridspec_kw={"height_ratios": [2, 1][: len(groups)]})
        for ax, group in zip(axes[:, 0], groups):
            for name, d in group:
                ax.plot(d["t_s"], d["u_v"], label=name, **_line_style(name, base_lw=0.7))
            ax.set_ylabel("valve command u [V]")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        axes[0, 0].set_title(f"{scn}: valve command" + ("" if len(groups) == 1 else " (the paper's gains chatter: own axis below)"))
        save(fig, f"{scn}-command.png")
        # pressures (fig 8/9): one panel per controller
        fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.2 * len(runs) + 0.6), sharex=True, squeeze=False)
        for ax, (name, d) in zip(axes[:, 0], runs):
            ax.plot(d["t_s"], d["p1_true_pa"] * 1e-6, lw=0.8, label="p1 (cap)")
            ax.plot(d["t_s"], d["p2_true_pa"] * 1e-6, lw=0.8, label="p2 (rod)")
            ax.set_ylabel(f"{name}\n[MPa]")
            ax.grid(True, alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize=8)
        axes[0, 0].set_title(f"{scn}: chamber pressures (true)")
        axes[-1, 0].set_xlabel("t [s]")
        save(fig, f"{scn}-pressures.png")
        # parameter estimates (fig 10/11): the EDO sets (and the ARC's, same names)
        est = [(n, d) for n, d in runs if "d_hat_n" in d and "b_hat_nspm" in d and n.startswith(("edo", "arc"))]
        if est:
            fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
            for name, d in _drawing_order(est):
                a1.plot(d["t_s"], d["b_hat_nspm"] * 1e-3, label=name, **_line_style(name))
                a2.plot(d["t_s"], d["d_hat_n"] * 1e-3, label=name, **_line_style(name))
            a1.set_ylabel("b_hat [kN s/m]")
            a2.set_ylabel("d_hat [kN]")
            a2.set_xlabel("t [s]")
            a1.set_title(f"{scn}: parameter estimates")
            for a in (a1, a2):
                a.grid(True, alpha=0.3)
                a.legend(loc="upper right", fontsize=8)
            save(fig, f"{scn}-estimates.png")
    return written


# ------------------------------------------------------------------------------------------------ command
def run(args) -> int:
    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError

    names = list(args.controller or DEFAULT_CONTROLLERS)
    problems = controller_problems(names)
    paths = []
    for f in args.scenario:
        if not Path(f).is_file():
            problems.append(("--scenario", f, "an existing scenario YAML file"))
        else:
            paths.append(str(Path(f)))
    for opt, val in (("--json", args.json), ("--plots", args.plots)):
        if val is None:
            continue
        p = Path(val)
        parent = p.parent if opt == "--json" else p.parent
        if opt == "--json" and p.is_dir():
            problems.append((opt, val, "a file name (this is a directory)"))
        elif _blocked(parent):
            problems.append((opt, val, f"a path whose directory can be created ({_blocked(parent)} is a file)"))
        elif opt == "--plots" and p.exists() and not p.is_dir():
            problems.append((opt, val, "a directory (this is a file)"))
    if args.jobs is not None and args.jobs < 1:
        problems.append(("--jobs", args.jobs, "at least 1"))
    if problems:
        raise ConfigError(problems)
    for p in paths:  # every file must load before anything runs (errors name the file and key)
        _durations[p] = load_scenario(p).scenario.duration_s
    if len(set(Path(p).stem for p in paths)) != len(paths):
        raise ConfigError([("--scenario", " ".join(paths), "files with distinct names (results are keyed by the file stem)")])
    want_plot = args.plots is not None
    jobs = [(p, n, args.duration, want_plot) for p in paths for n in names]
    n_jobs = args.jobs or min(2, os.cpu_count() or 1)
    results = run_all(jobs, n_jobs)
    summaries = [s for s, _ in results]
    print(format_table(summaries), end="")
    if args.json:
        keys = ("scenario", "controller", "max_abs_error_true_m", "max_abs_error_outside_steps_true_m", "rms_error_true_m",
                "peak_abs_u_v", "rms_du_v", "duration_s", "metric_start_s", "finite", "bad_commands",
                "sat_samples", "input_fault_samples", "wall_s")
        out = {"results": [{k: s.get(k) for k in keys} for s in summaries]}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    if want_plot:
        files = write_plots(Path(args.plots), results)
        print(f"plots: {len(files)} PNG files in {args.plots}")
    bad = [s for s in summaries if not s.get("finite", True) or s.get("bad_commands")]
    return 1 if bad else 0


def _blocked(directory: Path):
    """The first existing non-directory on the way to ``directory`` (None: it exists or can be made)."""
    for d in (directory, *directory.parents):
        if d.exists():
            return None if d.is_dir() else d
    return None
