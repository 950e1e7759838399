"""``pressctl robustness``: every controller on the same seeded random presses from the declared spread.

    pressctl robustness --controller NAME... [--plants N] [--seed S] [--scenario FILE] [--duration S]
                        [--jobs N] [--json FILE]

Draws N plants (default 50) from the spread of presscontrol/tuning/spread.py (flow gain 0.6-1.5 per edge,
bulk modulus 0.5-1.5, mass 0.7-1.6, viscous and Coulomb friction 0.5-2, valve 40-150 Hz, null leakage 0-3x,
a one-sample delay on or off) with the seed S, applied to the simulated plant of the base scenario (default
config/scenarios/paper-I.yaml: trajectory I, realistic sensors) while every controller keeps the nominal
model and its configured gains; runs each controller on each plant for --duration s (default 12: one period)
and prints per controller the median and the worst max|e| (after the scenario's metric_start_s) and the number
of divergences (max|e| > 1 mm or a non-finite signal), with the worst plant. --json FILE writes the spread,
the plants and every run (a non-finite max|e| as null). Exit 0 (also when a controller diverges: that is a
result); 2 on bad input.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from presscontrol.commands._args import controller_problems, output_file_problems, positive_seconds

DEFAULT_CONTROLLERS = ("edo", "arc", "pid_ff")


def default_scenario() -> Path:
    return Path(__file__).resolve().parents[2] / "config" / "scenarios" / "paper-I.yaml"


def add_parser(sub) -> None:
    p = sub.add_parser("robustness", help="run controllers on seeded random presses from the declared spread",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    p.add_argument("--controller", nargs="+", metavar="NAME", default=None,
                   help="registered controller(s) (pressctl config controllers lists them; default: " + " ".join(DEFAULT_CONTROLLERS) + ")")
    p.add_argument("--plants", type=int, default=50, metavar="N", help="number of random plants (default 50)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the plant sampler (default 1)")
    p.add_argument("--scenario", metavar="FILE", default=None, help="base scenario (default config/scenarios/paper-I.yaml)")
    p.add_argument("--duration", type=positive_seconds, default=12.0, metavar="S",
                   help="simulated seconds per run (default 12: one period of trajectory I)")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="processes (1 or 2)")
    p.add_argument("--json", metavar="FILE", default=None, help="write the results as JSON")
    p.set_defaults(func=run)


def summarise(runs) -> dict:
    """Median and worst max|e| [m] (inf for a non-finite run), divergences, index of the worst plant."""
    errs = [r["max_abs_error_true_m"] if r["finite"] and r["max_abs_error_true_m"] is not None else math.inf for r in runs]
    srt = sorted(errs)
    n = len(srt)
    med = (srt[(n - 1) // 2] + srt[n // 2]) / 2.0 if n else math.nan
    worst_i = max(range(n), key=lambda i: errs[i]) if n else None
    return {"median_max_abs_error_true_m": med, "worst_max_abs_error_true_m": srt[-1] if n else math.nan,
            "divergences": sum(1 for r in runs if r["diverged"]), "worst_plant": worst_i,
            "max_abs_error_true_m": errs, "rms_du_v": [r["rms_du_v"] for r in runs]}


def _um(v) -> str:
    return "inf" if not math.isfinite(v) else f"{v * 1e6:.1f}"


def format_table(names, stats, plants) -> str:
    lines = [f"{'controller':<11}{'median max|e| um':>17}{'worst um':>10}{'diverged':>10}  worst plant"]
    for n in names:
        st = stats[n]
        w = st["worst_plant"]
        lines.append(f"{n:<11}{_um(st['median_max_abs_error_true_m']):>17}{_um(st['worst_max_abs_error_true_m']):>10}"
                     f"{st['divergences']:>6}/{len(plants):<3}  #{w}: {plants[w].describe() if w is not None else '-'}")
    return "\n".join(lines) + "\n"


def run(args) -> int:
    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError
    from presscontrol.tuning import spread
    from presscontrol.tuning.evaluate import DIVERGED_M, Case, Runner

    names = list(args.controller or DEFAULT_CONTROLLERS)
    problems = controller_problems(names)
    if len(set(names)) != len(names):
        problems.append(("--controller", " ".join(names), "distinct names"))
    if not 1 <= args.plants <= 10000:
        problems.append(("--plants", args.plants, "an integer in [1, 10000]"))
    if args.seed < 0:
        problems.append(("--seed", args.seed, "an integer >= 0"))
    if args.jobs is not None and args.jobs not in (1, 2):
        problems.append(("--jobs", args.jobs, "1 or 2 (the machine is shared)"))
    scn = Path(args.scenario) if args.scenario else default_scenario()
    if not scn.is_file():
        problems.append(("--scenario", str(scn), "an existing scenario YAML file"))
    problems += output_file_problems("--json", args.json)
    if problems:
        raise ConfigError(problems)
    base = load_scenario(scn)
    plants = spread.sample(args.plants, args.seed)
    cases = [Case(str(scn), n, (), ps, args.duration, f"plant{i}") for n in names for i, ps in enumerate(plants)]
    print(f"pressctl robustness: {len(plants)} plants (seed {args.seed}) around {base.name}, {args.duration:g} s each, "
          f"divergence = max|e| > {DIVERGED_M * 1e3:g} mm or non-finite; {len(cases)} runs", flush=True)
    with Runner(args.jobs) as runner:
        runs = runner.map(cases)
    stats = {}
    for j, n in enumerate(names):
        stats[n] = summarise(runs[j * len(plants):(j + 1) * len(plants)])
    print(format_table(names, stats, plants), end="")
    if args.json:
        out = {"scenario": base.name, "seed": args.seed, "duration_s": args.duration, "diverged_m": DIVERGED_M,
               "spread": spread.spread_table(), "plants": [p.as_dict() for p in plants],
               "results": {n: {k: v for k, v in stats[n].items()} for n in names}}
        Path(args.json).write_text(json.dumps(_finite(out), indent=2) + "\n")
    return 0


def _finite(v):
    """JSON has no infinity: a non-finite figure (a run that blew up) is written as null."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v
