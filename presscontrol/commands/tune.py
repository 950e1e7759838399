"""``pressctl tune``: tune one controller's gains with the same optimiser, objective and budget as every other.

    pressctl tune --controller NAME --scenario FILE... [--held-out FILE...] [--budget N] [--seed S]
                  [--window S] [--plants K] [--spread-scenario FILE] [--jobs N] [--json FILE] --out FILE

Minimises J = tracking error (max|e| and RMS) + valve activity + penalties for losing the margin or
diverging on K plants drawn from the declared spread of real presses and for a command kick above 50 mV at an
enable at rest (presscontrol/tuning/tuner.py, docs/tuning.md), by bounded
Nelder-Mead over each gain on a log scale within the search ranges of presscontrol/tuning/space.py, from the
gains of the scenarios' press configuration. Every evaluation is printed. The training scenarios (--scenario)
run over their first --window seconds; the held-out scenarios (default: the other *.yaml files beside the
first training file) and K other plants are only reported, for the start and the tuned gains.

--out FILE gets a YAML patch ``control: {NAME: {...}}`` with the complete gain record (tuned keys changed,
the rest as in the press configuration) and the run's figures as comments: ``pressctl config check FILE``
accepts it and it can replace the ``control.NAME`` section of config/press.yaml. --json FILE writes the
whole log. Tunable: edo, arc, pid_ff. Exit 0; 2 on bad input.
"""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

from presscontrol.commands._args import controller_problems, output_file_problems, positive_seconds


def add_parser(sub) -> None:
    p = sub.add_parser("tune", help="tune a controller's gains (same optimiser, objective and budget for all)",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    p.add_argument("--controller", required=True, metavar="NAME", help="a registered controller with a search space (presscontrol/tuning/space.py: edo, arc, pid_ff)")
    p.add_argument("--scenario", required=True, nargs="+", metavar="FILE", help="training scenario YAML file(s)")
    p.add_argument("--held-out", nargs="*", metavar="FILE", default=None,
                   help="held-out scenarios, only reported (default: the other *.yaml beside the first training file)")
    p.add_argument("--budget", type=int, default=40, metavar="N", help="evaluations of the objective (default 40)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the perturbed plants (default 1)")
    p.add_argument("--window", type=positive_seconds, default=12.0, metavar="S",
                   help="simulated seconds per run (default 12: one period of trajectory I)")
    p.add_argument("--plants", type=int, default=4, metavar="K", help="perturbed plants per evaluation (default 4)")
    p.add_argument("--spread-scenario", metavar="FILE", default=None,
                   help="scenario the perturbed plants are drawn around (default: paper-I.yaml beside the first training file)")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="processes (1 or 2; default: 2 if there are 2 CPUs)")
    p.add_argument("--json", metavar="FILE", default=None, help="write the whole log as JSON")
    p.add_argument("--out", required=True, metavar="FILE", help="YAML gains patch to write")
    p.set_defaults(func=run)


def _collect(problems, opt, files):
    out = []
    for f in files:
        if not Path(f).is_file():
            problems.append((opt, f, "an existing scenario YAML file"))
        else:
            out.append(str(Path(f)))
    return out


def run(args) -> int:
    import yaml

    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError
    from presscontrol.params import to_mapping
    from presscontrol.tuning import space
    from presscontrol.tuning.tuner import Settings, Tuner, describe_settings

    name = args.controller
    problems = controller_problems([name])
    if not problems and name not in space.SPACES:
        why = space.NOT_TUNABLE.get(name, "no search space declared")
        problems.append(("--controller", name, f"a tunable controller ({', '.join(space.tunable())}); {name} is {why}"))
    train = _collect(problems, "--scenario", args.scenario)
    if args.held_out is not None:
        held = _collect(problems, "--held-out", args.held_out)
    else:
        d = Path(args.scenario[0]).parent
        names = {Path(t).resolve() for t in train}
        held = [str(p) for p in sorted(d.glob("*.yaml")) if p.resolve() not in names]
    if args.spread_scenario is not None:
        spread_scn = (_collect(problems, "--spread-scenario", [args.spread_scenario]) or [None])[0]
    else:
        cand = Path(args.scenario[0]).parent / "paper-I.yaml"
        spread_scn = str(cand) if cand.is_file() else (train[0] if train else None)
    if not 1 <= args.budget <= 100000:
        problems.append(("--budget", args.budget, "an integer in [1, 100000] (evaluations)"))
    if not 0 <= args.plants <= 1000:
        problems.append(("--plants", args.plants, "an integer in [0, 1000]"))
    if args.jobs is not None and args.jobs not in (1, 2):
        problems.append(("--jobs", args.jobs, "1 or 2 (the machine is shared)"))
    if args.seed < 0:
        problems.append(("--seed", args.seed, "an integer >= 0"))
    problems += output_file_problems("--out", args.out) + output_file_problems("--json", args.json)
    if problems:
        raise ConfigError(problems)
    loaded = [load_scenario(p) for p in train + held + ([spread_scn] if spread_scn else [])]
    press_paths = {ls.press_path for ls in loaded}
    if len(press_paths) != 1:
        raise ConfigError([("--scenario/--held-out", ", ".join(sorted(str(p) for p in press_paths)),
                            "scenarios that all name the same press configuration (its gains are the start)")])
    cfg = loaded[0].config
    base = getattr(cfg.control, name)
    for k in space.knobs(name):
        v = getattr(base, k.key)
        if v is None or not math.isfinite(float(v)):
            raise ConfigError([(f"control.{name}.{k.key}", v, "a number to start from (the tuner moves this key)")],
                              source=str(loaded[0].press_path))
    s = Settings(controller=name, train=tuple(train), held_out=tuple(held), spread_scenario=spread_scn,
                 budget=args.budget, seed=args.seed, window_s=args.window, plants=args.plants, jobs=args.jobs)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"pressctl tune {name}: {stamp}; budget {s.budget}, seed {s.seed}, window {s.window_s:g} s, "
          f"{s.plants} perturbed plants around {Path(spread_scn).stem}")
    print(f"  training: {', '.join(Path(p).stem for p in train)}")
    print(f"  held out: {', '.join(Path(p).stem for p in held) or '(none)'}")
    print("  start:    " + " ".join(f"{k.key}={getattr(base, k.key):.4g}" for k in space.knobs(name)))
    tuner = Tuner(s, base, log=lambda line: print(line, flush=True))
    start, best, heldrep = tuner.run()
    report = _report(name, start, best, heldrep)
    print(report)
    # the patch: the complete record, tuned keys changed
    import dataclasses

    rec = dataclasses.replace(base, **best.gains)
    section = to_mapping(rec)
    import os

    base_cfg = Path(loaded[0].press_path)
    patch = {"patch_of": os.path.relpath(base_cfg, Path(args.out).resolve().parent), "control": {name: section}}
    header = [f"# pressctl tune --controller {name}: {stamp}",
              f"# settings: budget {s.budget}, seed {s.seed}, window {s.window_s:g} s, {s.plants} perturbed plants "
              f"around {Path(spread_scn).stem} (docs/tuning.md)",
              f"# training: {', '.join(Path(p).stem for p in train)}; held out: {', '.join(Path(p).stem for p in held) or '-'}",
              f"# objective J: start {start.J:.3f} -> tuned {best.J:.3f} (evaluation {best.index} of {len(tuner.evals)})",
              "# tuned keys: " + ", ".join(f"{k} {best.gains[k]:.4g} (was {getattr(base, k):.4g})" for k in best.gains),
              f"# A patch of {base_cfg.name} (pressctl config check accepts it; pressd --config may use it), or replace",
              f"# the control.{name} section of {base_cfg.name} with the one below."]
    header += ["# " + line for line in report.splitlines()]
    Path(args.out).write_text("\n".join(header) + "\n" + yaml.safe_dump(patch, sort_keys=False))
    from presscontrol.config import load_press_config

    try:
        load_press_config(args.out)  # what `pressctl config check` does: a patch that were invalid is not left
    except ConfigError:
        Path(args.out).unlink(missing_ok=True)
        raise
    print(f"gains patch: {args.out}")
    if args.json:
        out = {"settings": describe_settings(s), "date": stamp,
               "evaluations": [{"index": e.index, "gains": e.gains, "J": e.J, "parts": e.parts, "runs": e.runs}
                               for e in tuner.evals],
               "start": start.index, "best": best.index, "held_out": heldrep, "patch": patch}
        Path(args.json).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


def _report(name, start, best, held) -> str:
    lines = [f"{name}: J start {start.J:.3f}, tuned {best.J:.3f} (evaluation {best.index})"]
    hdr = (f"  {'set':<9}{'run':<24}{'start max|e| um':>16}{'tuned':>9}{'start RMS um':>14}{'tuned':>8}"
           f"{'start du mV':>13}{'tuned':>8}")
    lines.append(hdr)

    def rows(label, a_runs, b_runs):
        for a, b in zip(a_runs, b_runs):
            if a["tag"].endswith(":enable"):
                # the bumpless-enable check: the largest |u| [mV] after an enable at rest, start and tuned
                lines.append(f"  {label:<9}{'enable at rest, |u| mV':<24}{_mv(a, 'enable_kick_v'):>16}"
                             f"{_mv(b, 'enable_kick_v'):>9}")
                continue
            what = a["scenario"] if a["tag"].endswith(":scenario") else f"{a['scenario']} {a['tag'].split(':')[1]}"
            flag = "  DIVERGED" if b["diverged"] else ""
            lines.append(f"  {label:<9}{what:<24}{_um(a):>16}{_um(b):>9}{_um(a, 'rms_error_true_m'):>14}"
                         f"{_um(b, 'rms_error_true_m'):>8}{_mv(a):>13}{_mv(b):>8}{flag}")

    rows("train", start.runs, best.runs)
    if held:
        rows("held-out", held["start"]["runs"], held["tuned"]["runs"])
        lines.append(f"  held-out J: start {held['start']['J']:.3f}, tuned {held['tuned']['J']:.3f}")
    return "\n".join(lines)


def _um(r, key=None) -> str:
    if key is None:
        e = r.get("max_abs_error_outside_steps_true_m")
        e = r.get("max_abs_error_true_m") if e is None else e
    else:
        e = r.get(key)
    return "inf" if e is None or not math.isfinite(e) else f"{e * 1e6:.1f}" if e >= 1e-5 else f"{e * 1e6:.2f}"


def _mv(r, key="rms_du_v") -> str:
    v = r.get(key)
    return "-" if v is None or not math.isfinite(v) else f"{v * 1e3:.1f}"
