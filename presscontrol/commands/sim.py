"""``pressctl sim``: run a scenario offline on the simulated press and record every signal of every cycle.

    pressctl sim --scenario FILE [--controller NAME] [--valve-file CSV] [--duration S] --out FILE [--json]

Closed loop with a registered controller (``pressctl config controllers``; default: the scenario's press
configuration's ``control.default_controller``) or ``p`` (the plain proportional stand-in), or open loop
with ``--valve-file`` (a recorded ``t_s,u_v`` command file; with a measured ``x1_m`` column the errors are the
model minus the recording). The per-cycle CSV's columns carry their units: the simulator's TRUE state ``t_s,
x1_true_m, x2_true_mps, p1_true_pa, p2_true_pa``, the command ``u_v``, the measurement ``x1_m, p1_pa, p2_pa``
(the names the RT loop and the captures give it), ``load_n``, ``spool_v``, then the pipeline's columns. Bad input
exits 2 and writes nothing.
A scenario with a ``recipe:`` runs that press cycle; the summary then has a ``cycle`` object (docs/cycle.md).
"""

from __future__ import annotations

from presscontrol.commands._args import CONTROLLER_HELP, positive_seconds

import json
import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="run a scenario offline on the simulated press, write every signal as CSV",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML (config/scenarios/*.yaml)")
    p.add_argument("--controller", metavar="NAME", default=None,
                   help=CONTROLLER_HELP + ", or p (the proportional stand-in); default: control.default_controller")
    p.add_argument("--valve-file", metavar="CSV", default=None,
                   help="drive the plant open loop from a recorded command file (columns t_s,u_v)")
    p.add_argument("--duration", metavar="S", type=positive_seconds, default=None,
                   help="simulated time in s (default: the scenario's duration_s)")
    p.add_argument("--out", required=True, metavar="FILE", help="per-cycle CSV to write")
    p.add_argument("--json", action="store_true", help="print the summary as a JSON object instead of text")
    p.add_argument("--results", metavar="DB", default=None,
                   help="with a recipe: store the part (curve, key values, ok/nok) in this results database (docs/cycle.md)")
    p.add_argument("--part-id", metavar="TEXT", default=None, help="with --results: the part's serial number, stored with it")
    p.set_defaults(func=run)

def run(args) -> int:
    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError
    from presscontrol.sim import runner

    from presscontrol.commands._args import output_file, write_replacing

    out = output_file("--out", args.out, not_same_as=(args.scenario, args.valve_file))
    if args.results is not None and Path(args.results).is_symlink():
        raise ConfigError([("--results", args.results, "a database file that is not a symbolic link")])
    if not Path(args.scenario).is_file():
        raise ConfigError([("--scenario", args.scenario, "an existing scenario YAML file")])
    if args.valve_file is not None and args.controller is not None:
        raise ConfigError([("--controller", args.controller, "no controller with --valve-file (the recorded command drives the plant open loop)")])
    if args.results is not None and (Path(args.results).is_dir() or not Path(args.results).parent.exists()):
        raise ConfigError([("--results", args.results, "a database file in an existing directory")])
    loaded = load_scenario(args.scenario)
    if args.part_id is not None and (args.results is None or not args.part_id.strip() or len(args.part_id) > 200):
        raise ConfigError([("--part-id", args.part_id, "a non-empty serial of at most 200 characters, with --results")])
    if args.results is not None and loaded.scenario.recipe is None:
        raise ConfigError([("--results", args.results, "a scenario with a recipe (this one has none)")])
    pipeline = None  # the closed-loop pipeline (a press cycle's carries its sequencer: seq)
    if args.valve_file is not None:
        result = runner.open_loop(loaded, args.valve_file, duration_s=args.duration)
    elif loaded.scenario.identify is not None:
        if args.controller is not None:
            raise ConfigError([("--controller", args.controller, "no controller: the scenario runs the identification "
                                f"stroke {loaded.scenario.identify} (identify:)")])
        from presscontrol.ident.stroke import StrokeGenerator, load_stroke

        stroke = load_stroke(loaded.resolve(loaded.scenario.identify), loaded.config)
        result = runner.simulate(loaded, StrokeGenerator(stroke), duration_s=args.duration, controller="identify")
    else:
        name = args.controller or runner.default_controller(loaded)
        pipeline = runner.make_controller(loaded, name)  # a name not registered: ConfigError naming --controller
        result = runner.simulate(loaded, pipeline, duration_s=args.duration, controller=name)
    write_replacing(out, result.write_csv)
    summary = result.summary()
    if getattr(pipeline, "seq", None) is not None:
        from presscontrol.cycle.result import sim_cycle_report

        summary["cycle"] = sim_cycle_report(result, pipeline.seq, loaded)
        if args.results is not None:
            from presscontrol.cycle.result import part_result
            from presscontrol.cycle.store import ResultStore, StoreError

            try:
                with ResultStore(args.results) as st:
                    summary["cycle"]["stored_cycle"] = st.add(part_result(pipeline.seq), source=f"sim:{loaded.name}",
                                                                 part_id=args.part_id)
            except StoreError as exc:  # reported; the run itself is complete
                summary["cycle"]["stored_cycle"] = None
                print(f"pressctl sim: {exc}", file=sys.stderr)
    summary["description"] = loaded.scenario.description
    summary["out"] = str(out)
    finite = bool(_all_finite(result.data))
    summary["finite"] = finite
    if args.json:
        print(json.dumps(summary, indent=2, default=_plain))
    else:
        print(format_summary(summary))
    if not finite:
        print(f"pressctl sim: the run produced non-finite signals (see {out})", file=sys.stderr)
        return 1
    return 0


def _all_finite(data) -> bool:
    import numpy as np

    return bool(np.isfinite(data[:, :11]).all())


def _plain(v):
    return float(v) if hasattr(v, "__float__") else str(v)


def _um(v) -> str:
    return "n/a" if v is None else f"{v * 1e6:.2f} um"


def _kn(v) -> str:
    return "n/a" if v is None else f"{v / 1e3:.3f} kN"


def format_summary(s: dict) -> str:
    lines = [f"scenario {s['scenario']} ({s.get('description') or ''}), controller {s['controller']}"]
    ref = "recorded x1" if s.get("open_loop_file") else "x1d"
    lines.append(f"  true error vs {ref}, t >= {s['metric_start_s']:g} s:  max |e| {_um(s['max_abs_error_true_m'])}   "
                 f"RMS e {_um(s['rms_error_true_m'])}   "
                 f"max |e| outside load steps {_um(s['max_abs_error_outside_steps_true_m'])}")
    lines.append(f"  measured error e_m (x1_m - {ref}):  max |e| {_um(s.get('max_abs_error_m'))}   "
                 f"RMS e {_um(s.get('rms_error_m'))}")
    if s.get("cycle"):
        lines.append("    (a press cycle: in force mode the reference leads the ram by up to 0.5 mm; not a tracking figure)")
    lines.append(f"  valve: peak |u| {s['peak_abs_u_v']:.3f} V   RMS du {s['rms_du_v'] * 1e3:.2f} mV per cycle")
    rtf = s.get("realtime_factor")
    lines.append(f"  {s['duration_s']:g} s simulated ({s['samples']} cycles) in {s['wall_s']:.2f} s wall"
                 + (f", {rtf:.1f}x real time" if rtf else ""))
    c = s.get("cycle")
    if c:
        lines.append(f"  cycle {c['recipe']}: {c['result']}" + (f" ({c['nok_reason']})" if c["nok_reason"] else "")
                     + f", peak force {_kn(c['peak_force_n'])}, overshoot {_kn(c['force_overshoot_n'])}, "
                     f"hold error max {_kn(c['hold_force_error_max_n'])}, relief open {c['relief_open_s']:g} s, "
                     f"cycle time {c['cycle_time_s'] if c['cycle_time_s'] is not None else 'n/a'} s")
        lines.append("    steps: " + ", ".join(f"{st['name']} {st['t_start_s']:.3f}-" + (f"{st['t_end_s']:.3f}" if st["t_end_s"] is not None else "...")
                                          for st in c["steps"]))
    lines.append(f"  signals: {s['out']}")
    return "\n".join(lines)
