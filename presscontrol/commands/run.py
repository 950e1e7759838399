"""``pressctl run``: the real-time loop used directly (before the daemon exists), against a backend.

    pressctl run --config FILE --backend inprocess|can|loopback (--scenario FILE | --trajectory paper-I|paper-II|hold)
                 [--controller NAME] [--duration S] [--channel vcan0] [--interface socketcan|virtual]
                 [--pacing timer|bus] [--no-rt] --out FILE [--json]

The loop comes up disabled (valve null, holding valve closed), reads feedback for ``loop.settle_cycles``
cycles, then enables itself: the pipeline starts from the measured sample (bumpless), the holding valve
opens and the reference starts. It runs ``--duration`` seconds of closed loop (default: the scenario's
``duration_s``, 12 s for paper-I, 6 s for paper-II, 5 s for hold), then writes safe outputs and stops.
SIGINT/SIGTERM stop it early the same way. Any latched fault forces safe outputs for the rest of the run and
makes the exit status 1.

Backends: ``inprocess`` steps the simulated press once per command (the scenario's plant, or the nominal
press with default plant parameters for ``--trajectory``); with the real clock it also catches up with the
clock after a stall, holding the last command, as a real press keeps moving (``--clock fake``: pure
lock-step, no sleeping, results independent of the machine); ``can`` talks to the press (or ``pressctl plant``) over
python-can; ``loopback`` echoes the command (timing tests only).

The per-cycle file starts with ``t_s, x1_m, p1_pa, p2_pa, u_v`` (``x1_m, p1_pa, p2_pa`` are the MEASURED
values, what the controller saw, as in every per-cycle file), then the pipeline's ``x1d_m, ..., e_m, ...``
(``e_m`` = x1_m - x1d_m); the velocity estimate is ``x2_est_mps``. ``t_s`` is 0 at the enable; the settle
cycles before it have t_s < 0 (``enabled`` = 0). With ``--backend inprocess`` the plant's true state follows
as ``x1_true_m, x2_true_mps, p1_true_pa, p2_true_pa, load_n, spool_v``. Then the loop's timing (``period_us``,
``lateness_us``, ``compute_us``, ``t_<stage>_us``), counters (``overruns``, ``missed_slots``), the feedback age,
the fault bits and one ``fault_<name>`` column per fault, and the backend's health as ``io_*`` columns.

Summary (text or ``--json``): max |e| and RMS e (measured x1 minus x1d, from the scenario's ``metric_start_s``
after the enable; with inprocess also the true error, as ``pressctl sim`` computes it), peak |u|, overruns,
lateness p50/p99, compute p99, faults, and which real-time settings took effect.
"""

from __future__ import annotations

import os
import dataclasses
import json
import math
from pathlib import Path

from presscontrol.commands._args import CONTROLLER_HELP, controller_problems, output_file_problems
from presscontrol.errors import ConfigError

TRAJECTORIES = ("paper-I", "paper-II", "hold")


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the real-time loop against a backend and record every cycle",
                       description=__doc__.split("\n\n", 1)[1].strip())
    p.add_argument("--config", required=True, metavar="FILE", help="press configuration (config/press.yaml)")
    from presscontrol.rt.backends import BACKENDS

    p.add_argument("--backend", choices=tuple(BACKENDS), default="inprocess",
                   help="plant I/O (default inprocess): " + "; ".join(f"{n}: {d}" for n, (_, d) in BACKENDS.items()))
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", metavar="FILE", default=None, help="scenario YAML: reference (and, inprocess, the plant)")
    src.add_argument("--trajectory", choices=TRAJECTORIES, default=None, help="a built-in reference instead of a scenario")
    p.add_argument("--controller", metavar="NAME", default=None, help=CONTROLLER_HELP + " (default: control.default_controller)")
    p.add_argument("--duration", metavar="S", type=float, default=None, help="closed-loop time after the enable [s]")
    p.add_argument("--channel", default=None, help="CAN channel, e.g. vcan0 (--backend can; default: can.channel of the config)")
    p.add_argument("--interface", choices=("socketcan", "virtual"), default=None, help="python-can interface (default: can.interface of the config)")
    p.add_argument("--pacing", choices=("timer", "bus"), default=None, help="override loop.pacing")
    p.add_argument("--no-rt", action="store_true", help="request no real-time settings (SCHED_FIFO, mlockall, ...)")
    p.add_argument("--clock", choices=("real", "fake"), default="real",
                   help="fake: no sleeping, each cycle one nominal period (inprocess/loopback only: offline tests)")
    p.add_argument("--out", required=True, metavar="FILE", help="per-cycle CSV to write")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def _trajectory_params(name: str):
    from presscontrol.params import TrajectoryParams

    if name in ("paper-I", "paper-II"):
        return TrajectoryParams(kind="paper"), (12.0 if name == "paper-I" else 6.0)
    return TrajectoryParams(kind="hold"), 5.0


def _check_args(args) -> None:
    problems = []
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        problems.append(("--duration", args.duration, "a positive, finite number of seconds"))
    if args.scenario is None and args.trajectory is None:
        problems.append(("--scenario", None, "a scenario file or --trajectory paper-I|paper-II|hold"))
    if args.scenario is not None and not os.path.isfile(args.scenario):
        problems.append(("--scenario", args.scenario, "an existing scenario YAML file"))
    if not os.path.isfile(args.config):
        problems.append(("--config", args.config, "an existing press configuration file"))
    out = Path(args.out)
    if os.path.isdir(out) or not os.path.exists(out.parent):
        problems.append(("--out", args.out, "a file in an existing directory"))
    else:  # a name too long, a symlink, a device: refused before the run, not after it
        problems += output_file_problems("--out", args.out)
    if args.clock == "fake" and args.backend in ("can", "canopen"):
        problems.append(("--clock", "fake", f"'real' with --backend {args.backend} (the bus runs in real time)"))
    if args.controller is not None:
        problems += controller_problems([args.controller])
    if problems:
        raise ConfigError(problems)


def run(args) -> int:
    _check_args(args)

    from presscontrol.config import load_press_config, load_scenario
    from presscontrol.record import write_csv
    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.loop import install_stop_handlers
    from presscontrol.rt.params import LoopParams
    from presscontrol.rt.setup import apply_rt, restore_rt

    cfg_path = Path(args.config)
    cfg = load_press_config(cfg_path)
    loaded = load_scenario(args.scenario) if args.scenario else None
    if loaded is not None:
        tp = loaded.scenario.trajectory
        duration = loaded.scenario.duration_s
        metric_start = loaded.scenario.metric_start_s
    else:
        tp, duration = _trajectory_params(args.trajectory)
        metric_start = 0.5 if duration > 0.5 else 0.0
    if args.duration is not None:
        duration = args.duration
    lp = getattr(cfg, "loop", None) or LoopParams()
    if args.pacing is not None:
        lp = dataclasses.replace(lp, pacing=args.pacing)

    # the pipeline, the backend (from the registry), the loop (rt/assemble.py: the same as pressd's)
    from presscontrol.rt import assemble

    if loaded is not None and loaded.scenario.recipe is not None and args.controller is not None:
        bad = controller_problems([args.controller], force=True)
        if bad:
            raise ConfigError(bad)
    pipe = assemble.make_pipeline(cfg, args.controller, tp, scenario=loaded)
    controller = pipe.controller.name

    ctx = assemble.context(cfg, cfg_path, lp, scenario=loaded, trajectory=tp, channel=args.channel,
                           interface=args.interface, plant_clock="wall" if args.clock == "real" else "lockstep")
    backend, lp = assemble.make_backend(args.backend, ctx)
    backend.open()  # IOSetupError (a PressControlError): exit 2 with its message

    n_cycles = int(math.ceil((duration + lp.startup_timeout_s) * lp.rate_hz)) + lp.settle_cycles + 10
    hold = (lambda loop: loop.pipeline.hold()) if (loaded is None and args.trajectory == "hold") else None
    clock = FakeClock() if args.clock == "fake" else None
    loop = assemble.assemble_loop(cfg, backend, pipe, lp, clock=clock, auto_enable=True,
                                  ring_capacity=max(n_cycles, 1000), on_enable=hold)
    report = apply_rt(lp, enabled=not args.no_rt and args.clock == "real")
    restore_handlers = install_stop_handlers(loop)
    try:
        res = loop.run(duration_s=duration)
    finally:
        restore_handlers()
        restore_rt(report)

    # ---- the per-cycle file: t_s = 0 at the enable
    rows = loop.ring.rows()
    cols = loop.columns
    t0 = res["enabled_at_s"] if res["enabled_at_s"] is not None else 0.0
    if rows.size:
        rows[:, cols.index("t_s")] -= t0
    write_csv(args.out, cols, rows)

    summary = summarize(rows, cols, res, metric_start)
    summary.update({
        "backend": args.backend if args.backend != "can" else f"can ({backend.params.interface} {backend.params.channel})",
        **({"nodes": backend.nodes_status(), "device_fault": backend.fault} if args.backend == "canopen" else {}),
        "controller": controller,
        "pacing": lp.pacing,
        "duration_s": duration,
        "out": str(args.out),
        "rt": report.lines(),
        "rt_degraded": report.degraded,
    })
    if hasattr(backend, "catch_up_steps"):
        summary["plant_catch_up_steps"] = backend.catch_up_steps
    if args.json:
        print(json.dumps(summary, indent=2, default=_plain))
    else:
        print(format_summary(summary))
    if res["error"] is not None or res["fault_bits"] or res["enabled_at_s"] is None:
        return 1
    return 0


def summarize(rows, cols, res, metric_start_s: float) -> dict:
    import numpy as np

    out = {}
    if rows.size:
        t = rows[:, cols.index("t_s")]
        en = rows[:, cols.index("enabled")] > 0
        m = en & (t >= metric_start_s - 1e-9)
        u = rows[:, cols.index("u_v")]
        if "x1d_m" in cols and m.any():
            e = rows[:, cols.index("x1_m")] - rows[:, cols.index("x1d_m")]
            out["max_abs_error_m"] = float(np.max(np.abs(e[m])))
            out["rms_error_m"] = float(np.sqrt(np.mean(e[m] ** 2)))
            if "x1_true_m" in cols:
                et = rows[:, cols.index("x1_true_m")] - rows[:, cols.index("x1d_m")]
                out["max_abs_error_true_m"] = float(np.max(np.abs(et[m])))
                out["rms_error_true_m"] = float(np.sqrt(np.mean(et[m] ** 2)))
        else:
            out["max_abs_error_m"] = out["rms_error_m"] = None
        out["peak_abs_u_v"] = float(np.max(np.abs(u[m]))) if m.any() else (float(np.max(np.abs(u))) if len(u) else 0.0)
        out["closed_loop_s"] = float(np.count_nonzero(en)) * (float(np.median(np.diff(t))) if len(t) > 1 else 0.0)
    out["metric_start_s"] = metric_start_s
    out["cycles"] = res["cycles"]
    out["enable_cycle"] = res["enable_cycle"]
    out["overruns"] = res["overruns"]
    out["missed_slots"] = res["missed_slots"]
    out["bus_timeouts"] = res["bus_timeouts"]
    out["lateness_us"] = {k: res["lateness_us"][k] for k in ("p50", "p99", "p999", "max")}
    out["compute_us"] = {k: res["compute_us"][k] for k in ("p50", "p99", "p999", "max")}
    out["faults"] = res["faults"]
    t0 = res["enabled_at_s"] or 0.0
    out["first_fault_t_s"] = None if res["first_fault_t_s"] is None else res["first_fault_t_s"] - t0  # file time
    out["error"] = res["error"]
    out["ring_dropped"] = res["ring_dropped"]
    if res["enabled_at_s"] is None and not res["faults"]:
        out["error"] = out["error"] or "the loop never enabled (no valid, fresh feedback to settle on)"
    return out


def _plain(o):
    if hasattr(o, "item"):
        return o.item()
    return str(o)


def _um(v) -> str:
    return "n/a" if v is None else f"{v * 1e6:.2f} um"


def format_summary(s: dict) -> str:
    lines = [f"pressctl run: {s['backend']}, controller {s['controller']}, {s['pacing']} pacing, "
             f"{s['cycles']} cycles, {s.get('closed_loop_s', 0.0):.3f} s closed loop -> {s['out']}"]
    lines.append(f"  max |e| {_um(s.get('max_abs_error_m'))}   RMS e {_um(s.get('rms_error_m'))}   (measured x1 - x1d, t >= {s['metric_start_s']:g} s)")
    if "max_abs_error_true_m" in s:
        lines.append(f"  true: max |e| {_um(s['max_abs_error_true_m'])}   RMS e {_um(s['rms_error_true_m'])}")
    lines.append(f"  peak |u| {s.get('peak_abs_u_v', 0.0):.3f} V")
    lw, cw = s["lateness_us"], s["compute_us"]
    lines.append(f"  lateness p50 {lw['p50']:.1f} us, p99 {lw['p99']:.1f} us, max {lw['max']:.1f} us; compute p99 {cw['p99']:.1f} us")
    if "plant_catch_up_steps" in s:
        lines.append(f"  plant samples stepped to catch up with the clock after stalls: {s['plant_catch_up_steps']}")
    lines.append(f"  overruns {s['overruns']} (slots skipped {s['missed_slots']}), bus timeouts {s['bus_timeouts']}")
    lines.append(f"  faults: {', '.join(s['faults']) if s['faults'] else 'none'}"
                 + (f" (first at t = {s['first_fault_t_s']:.4f} s)" if s["faults"] and s["first_fault_t_s"] is not None else ""))
    if s.get("error"):
        lines.append(f"  error: {s['error']}")
    lines.append("  real-time: " + "; ".join(s["rt"]))
    return "\n".join(lines)
