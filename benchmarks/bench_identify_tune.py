"""Gains tuned on the identified model against gains tuned on the true press (issue 13, hardware-I).

    nice -n 10 .venv/bin/python benchmarks/bench_identify_tune.py [--budget N] [--seed S] [--window S]
        [--plants K] [--max-steps K] [--controller pid_ff ...] [--workdir DIR]

The true press is config/scenarios/hardware-I.yaml's plant (mass x1.3, viscous x0.75, bulk modulus x0.7,
Coulomb x1.25, Stribeck 1.5, seal friction, overlap 0.05 V, 60 Hz valve, one sample of delay) with unequal
valve edges (1.15 / 0.85) and twice its null leakage: a press that differs from config/press.yaml. Steps:

1. the identification stroke (config/recipes/identify.yaml, as config/scenarios/identify.yaml runs it) on the
   true press, offline: ``pressctl sim --scenario true-stroke.yaml --out stroke.csv``;
2. ``pressctl identify --csv stroke.csv --scenario config/scenarios/hardware-I.yaml --scenario-out
   identified-hw1.yaml``: hardware-I (the test cycle: reference, sensors, loads, valve data sheet) with its
   plant replaced by the identified press;
3. ``pressctl tune`` of each controller on (a) identified-hw1.yaml and (b) true-hw1.yaml (hardware-I on the
   true press): same budget, seed, window, perturbed plants and objective, no held-out runs (defaults: budget
   16, seed 1, one perturbed plant, window 12 s = one period of trajectory I; a 6 s window sees only the
   first half period and tunes away from where hardware-I's error is);
4. both tuned gain sets (and the untuned press.yaml gains) run the whole 48 s of true-hw1.yaml; printed:
   max|e|, RMS e, rms du (valve activity, the objective's other term) and the ratios identified-tuned /
   true-tuned of max|e| and RMS e (issue 13 asks for <= 1.5; exit 1 if a ratio is above).

Every command is printed as run. Writes its files to --workdir (default: a new temporary directory).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCN = ROOT / "config" / "scenarios"
PRESS = ROOT / "config" / "press.yaml"
#: how the true press differs from hardware-I's plant (hardware-I itself already differs from press.yaml)
EDGE_A, EDGE_B, LEAK_FACTOR = 1.15, 0.85, 2.0


def _pressctl() -> list[str]:
    exe = Path(sys.executable).with_name("pressctl")
    return [str(exe)] if exe.is_file() else [sys.executable, "-c", "from presscontrol.cli import main; main()"]


def run(cmd: list[str], log: Path | None = None) -> str:
    full = ["nice", "-n", "10", *cmd]
    print("$ " + " ".join(full), flush=True)
    t0 = time.perf_counter()
    p = subprocess.run(full, capture_output=True, text=True)
    if log is not None:
        log.write_text(p.stdout + p.stderr)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"command failed with exit {p.returncode}")
    print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    return p.stdout


def write_scenarios(work: Path) -> tuple[Path, Path]:
    """true-hw1.yaml (hardware-I on the true press) and true-stroke.yaml (the identification stroke on it)."""
    hw = yaml.safe_load((SCN / "hardware-I.yaml").read_text())
    hw["description"] = f"hardware-I on the true press: edges {EDGE_A}/{EDGE_B}, null leakage x{LEAK_FACTOR:g}"
    hw["press_config"] = str(PRESS)
    valve = hw["plant"]["valve"]
    valve["gain_a_factor"], valve["gain_b_factor"] = EDGE_A, EDGE_B
    valve["null_leakage"] = float(valve["null_leakage"]) * LEAK_FACTOR
    true_hw = work / "true-hw1.yaml"
    true_hw.write_text(yaml.safe_dump(hw, sort_keys=False))

    st = yaml.safe_load((SCN / "identify.yaml").read_text())
    st["description"] = "identification stroke on the true press of true-hw1.yaml"
    st["press_config"] = str(PRESS)
    st["identify"] = str((SCN / st["identify"]).resolve())
    plant = yaml.safe_load(yaml.safe_dump(hw["plant"]))
    plant["initial_position_m"] = st["plant"]["initial_position_m"]
    st["plant"] = plant
    st["computation_delay_samples"] = hw["computation_delay_samples"]
    stroke = work / "true-stroke.yaml"
    stroke.write_text(yaml.safe_dump(st, sort_keys=False))
    return true_hw, stroke


def tuned_gains(patch: Path, controller: str) -> dict:
    return yaml.safe_load(patch.read_text())["control"][controller]


def evaluate(true_hw: Path, controller: str, gains: dict) -> dict:
    from presscontrol.tuning.evaluate import Case, run_case

    return run_case(Case(scenario=str(true_hw), controller=controller, gains=tuple(sorted(gains.items()))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", nargs="+", default=["pid_ff"])
    ap.add_argument("--budget", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--window", type=float, default=12.0)
    ap.add_argument("--plants", type=int, default=1)
    ap.add_argument("--max-steps", type=int, default=12)
    ap.add_argument("--workdir", default=None)
    a = ap.parse_args(argv)
    work = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="identtune-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"work directory: {work}")
    P = _pressctl()
    true_hw, stroke = write_scenarios(work)
    csv = work / "stroke.csv"
    ident = work / "identified-hw1.yaml"
    run([*P, "sim", "--scenario", str(stroke), "--out", str(csv)])
    out = run([*P, "identify", "--csv", str(csv), "--config", str(PRESS), "--scenario", str(SCN / "hardware-I.yaml"),
               "--max-steps", str(a.max_steps), "--scenario-out", str(ident)], log=work / "identify.log")
    print(out)
    common = ["--held-out", "--spread-scenario", str(SCN / "paper-I.yaml"), "--budget", str(a.budget),
              "--seed", str(a.seed), "--window", f"{a.window:g}", "--plants", str(a.plants)]
    rows = []
    for c in a.controller:
        patches = {}
        for label, scn in (("identified", ident), ("true", true_hw)):
            patches[label] = work / f"{c}-{label}.yaml"
            run([*P, "tune", "--controller", c, "--scenario", str(scn), *common, "--out", str(patches[label])],
                log=work / f"tune-{c}-{label}.log")
        res = {"untuned": evaluate(true_hw, c, {})}
        for label, patch in patches.items():
            res[label] = evaluate(true_hw, c, tuned_gains(patch, c))
        rows.append((c, res))
        from presscontrol.tuning import space

        keys = [k.key for k in space.knobs(c)]
        for label, patch in patches.items():
            g = tuned_gains(patch, c)
            print(f"{c} tuned on {label}: " + " ".join(f"{k}={g[k]:.4g}" for k in keys))
    print(f"\nOn the TRUE press's hardware-I (48 s, {true_hw.name}); tuning: budget {a.budget}, seed {a.seed}, "
          f"window {a.window:g} s, {a.plants} perturbed plant(s)")
    print(f"{'controller':<10} {'gains':<22} {'max|e| um':>10} {'RMS e um':>9} {'rms du mV':>10}")
    ok = True
    for c, res in rows:
        for label in ("untuned", "true", "identified"):
            r = res[label]
            name = {"untuned": "press.yaml (untuned)", "true": "tuned on true press",
                    "identified": "tuned on identified"}[label]
            print(f"{c:<10} {name:<22} {r['max_abs_error_true_m'] * 1e6:>10.2f} {r['rms_error_true_m'] * 1e6:>9.2f} {r['rms_du_v'] * 1e3:>10.2f}")
        rmax = res["identified"]["max_abs_error_true_m"] / res["true"]["max_abs_error_true_m"]
        rrms = res["identified"]["rms_error_true_m"] / res["true"]["rms_error_true_m"]
        ok = ok and rmax <= 1.5 and rrms <= 1.5
        print(f"{c:<10} ratio identified/true: max|e| {rmax:.3f}, RMS {rrms:.3f} "
              f"({'within' if rmax <= 1.5 and rrms <= 1.5 else 'NOT within'} 1.5x)")
    print(f"files: {work}{os.sep}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
