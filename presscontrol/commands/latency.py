"""``pressctl latency``: how well this machine runs the 1 kHz loop (in the spirit of LinuxCNC's latency-test).

Runs the real loop (:class:`~presscontrol.rt.loop.RtLoop`, the same RT set-up as ``pressctl run``) against
the loopback backend (:class:`~presscontrol.io.loopback.LoopbackIO`: the frame map's codecs, no bus) with a
real controller pipeline, and reports the wake-up lateness (histogram, p50, p99, p99.9, max), the compute
time of read..write and of each stage (p50/p99), overruns and skipped slots, and which real-time settings
took effect. Exit 1 when a floor is missed (defaults: compute p99 <= 100 us, lateness p50 <= 20 us).

Run it on the press PC before commissioning, with the service's privileges (as root or with
``LimitRTPRIO=``/``LimitMEMLOCK=``), for minutes, while the machine does its usual work.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from presscontrol.data import data_path
from presscontrol.errors import ConfigError

DEFAULT_CONFIG = data_path("config/press.yaml")  # the checkout's, or the installed wheel's copy


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "latency",
        help="measure the loop's wake-up lateness and compute time on this machine",
        description=__doc__.split("\n\n")[0] + " " + __doc__.split("\n\n")[1],
    )
    p.add_argument("--seconds", type=float, default=10.0, metavar="N", help="how long to run [s] (default 10)")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="cycle rate [Hz] (default: loop.rate_hz of the config)")
    p.add_argument("--no-rt", action="store_true", help="request no real-time settings (SCHED_FIFO, mlockall, ...)")
    p.add_argument("--config", default=None, metavar="FILE", help=f"press configuration (default {DEFAULT_CONFIG})")
    p.add_argument("--controller", default=None, metavar="NAME", help="controller of the pipeline: a registered controller (pressctl config controllers lists them; default: the config's default)")
    p.add_argument("--spin-us", type=float, default=None, metavar="US", help="override loop.spin_us")
    p.add_argument("--max-compute-p99-us", type=float, default=100.0, metavar="US", help="floor: compute p99 (default 100)")
    p.add_argument("--max-lateness-p50-us", type=float, default=20.0, metavar="US", help="floor: lateness p50 (default 20)")
    p.set_defaults(func=run)


#: the shortest --seconds: ten cycles of the default 1 kHz loop
MIN_SECONDS = 0.01


def _check(args):
    problems = []
    if not (MIN_SECONDS <= args.seconds <= 86400.0):  # (1e-300 s ran a handful of cycles and judged the floors on them)
        problems.append(("--seconds", args.seconds, f"a duration in [{MIN_SECONDS:g}, 86400] s"))
    for flag in ("max_compute_p99_us", "max_lateness_p50_us"):  # a NaN floor was 'MISSED' whatever was measured
        v = getattr(args, flag)
        if not (0.0 <= v <= 1e9):
            problems.append(("--" + flag.replace("_", "-"), v, "a floor in [0, 1e9] us"))
    if args.rate is not None and not (1.0 <= args.rate <= 10000.0):
        problems.append(("--rate", args.rate, "a rate in [1, 10000] Hz"))
    if args.spin_us is not None and not (0.0 <= args.spin_us <= 10000.0):
        problems.append(("--spin-us", args.spin_us, "a spin time in [0, 10000] us"))
    if args.controller is not None:
        from presscontrol.commands._args import controller_problems

        problems += controller_problems([args.controller])
    if problems:
        raise ConfigError(problems)


def run(args) -> int:
    _check(args)
    from presscontrol.config import load_press_config
    from presscontrol.params import TrajectoryParams
    from presscontrol.rt import assemble
    from presscontrol.rt.loop import install_stop_handlers
    from presscontrol.rt.params import LoopParams
    from presscontrol.rt.setup import apply_rt, restore_rt

    cfg_path = Path(args.config or DEFAULT_CONFIG)
    cfg = load_press_config(cfg_path)
    lp = getattr(cfg, "loop", None) or LoopParams()
    changes = {"pacing": "timer"}
    if args.rate is not None:
        changes["rate_hz"] = float(args.rate)
    if args.spin_us is not None:
        changes["spin_us"] = float(args.spin_us)
    lp = dataclasses.replace(lp, **changes)
    # the production cycle (rt/assemble.py, as pressd and pressctl run build it): a real controller on the
    # paper's trajectory I, the safety monitors in the supervise stage, the validity ranges of the sensors; the
    # loopback backend speaks the configuration's frame map (a frame map that does not load is an error)
    pipe = assemble.make_pipeline(cfg, args.controller, TrajectoryParams(kind="paper"))
    pipe_name = f"{pipe.controller.name} (presscontrol.control.pipeline)"
    backend, lp = assemble.make_backend("loopback", assemble.context(cfg, cfg_path, lp))
    backend.open()
    n = int(args.seconds * lp.rate_hz) + lp.settle_cycles + 10
    loop = assemble.assemble_loop(cfg, backend, pipe, lp, auto_enable=True,
                                  ring_capacity=min(n, lp.ring_capacity_cycles))
    report = apply_rt(lp, enabled=not args.no_rt)
    restore_handlers = install_stop_handlers(loop)
    try:
        summary = loop.run(duration_s=args.seconds)
    finally:
        restore_handlers()
        restore_rt(report)

    late = loop.lateness.summary()
    comp = loop.compute.summary()
    keys = ("p50", "p99", "p999", "max")
    floors = {
        "compute_p99_us": {"limit": args.max_compute_p99_us, "value": comp["p99"], "ok": comp["p99"] <= args.max_compute_p99_us},
        "lateness_p50_us": {"limit": args.max_lateness_p50_us, "value": late["p50"], "ok": late["p50"] <= args.max_lateness_p50_us},
    }
    out = {
        "lateness_us": {k: late[k] for k in keys},
        "compute_us": {k: comp[k] for k in keys},
        "overruns": summary["overruns"],
        "missed_slots": summary["missed_slots"],
        "max_missed_in_one": summary["max_missed_in_one"],
        "rt": report.as_json(),
        "stages": {s: {k: st[k] for k in keys} for s, st in summary["stages"].items()},
        "period_us": {k: summary["period_us"][k] for k in keys},
        "cycles": summary["cycles"],
        "seconds": args.seconds,
        "rate_hz": lp.rate_hz,
        "clock": loop.clock.method,
        "pipeline": pipe_name,
        "backend": f"loopback ({backend.codec_kind})",
        "faults": summary["faults"],
        "error": summary["error"],
        "lateness_histogram": loop.lateness.histogram(),
        "floors": floors,
    }
    ok = all(f["ok"] for f in floors.values()) and summary["error"] is None
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(format_text(out, report))
    return 0 if ok else 1


def format_text(out: dict, report) -> str:
    lines = []
    lines.append(f"pressctl latency: {out['cycles']} cycles at {out['rate_hz']:g} Hz ({out['seconds']:g} s), "
                 f"{out['backend']}, controller {out['pipeline']}")
    lines.append(f"clock: {out['clock']}")
    lines.append("")
    lines.append("real-time settings:")
    for line in report.lines():
        lines.append(f"  {line}")
    lines.append("")
    lw = out["lateness_us"]
    lines.append(f"wake-up lateness [us]:  p50 {lw['p50']:.1f}   p99 {lw['p99']:.1f}   p99.9 {lw['p999']:.1f}   max {lw['max']:.1f}")
    hist = out["lateness_histogram"]
    total = max(1, sum(c for _, c in hist))
    top = max(1, max(c for _, c in hist))
    for label, c in hist:
        bar = "#" * (0 if c == 0 else max(1, int(40 * c / top)))
        lines.append(f"  {label:>12} us {c:>9} {100.0 * c / total:6.2f} % {bar}")
    cw = out["compute_us"]
    lines.append(f"compute read..write [us]: p50 {cw['p50']:.1f}   p99 {cw['p99']:.1f}   p99.9 {cw['p999']:.1f}   max {cw['max']:.1f}")
    lines.append("per stage [us]:            p50      p99      max")
    for s, st in out["stages"].items():
        lines.append(f"  {s:<12} {st['p50']:>12.1f} {st['p99']:>8.1f} {st['max']:>8.1f}")
    pw = out["period_us"]
    lines.append(f"measured period [us]:     p50 {pw['p50']:.1f}   p99 {pw['p99']:.1f}   max {pw['max']:.1f}")
    lines.append(f"overruns: {out['overruns']} (slots skipped: {out['missed_slots']}, most in one: {out['max_missed_in_one']})")
    if out["faults"]:
        lines.append(f"faults latched: {', '.join(out['faults'])}")
    if out["error"]:
        lines.append(f"error: {out['error']}")
    lines.append("")
    for name, f in out["floors"].items():
        lines.append(f"floor {name} <= {f['limit']:g}: {f['value']:.1f} {'OK' if f['ok'] else 'MISSED'}")
    return "\n".join(lines)
