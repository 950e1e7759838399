"""Gains tuned on the identified model against gains tuned on the true press (issue 13, hardware-I).

    nice -n 10 .venv/bin/python benchmarks/bench_identify_tune.py [--press-seed S ...] [--budget N] [--seed S]
        [--window S] [--plants K] [--max-steps K] [--controller pid_ff ...] [--workdir DIR]

Each true press runs hardware-I's test cycle (config/scenarios/hardware-I.yaml: trajectory I, its sensors,
the sine load, seal friction 0.5 % of the pressure force, a 60 Hz valve, one sample of delay) and differs
from config/press.yaml:

* ``--press-seed 0`` (the default): hardware-I's own plant (mass x1.3, viscous x0.75, bulk modulus x0.7,
  Coulomb x1.25, Stribeck 1.5, overlap 0.05 V) with unequal valve edges (1.15 / 0.85) and twice its null
  leakage;
* ``--press-seed S`` (S >= 1): a press drawn with ``numpy.random.default_rng(S)`` from issue 13's spread
  (presscontrol.ident.spread: flow gain per edge +-30 %, overlap 0-0.1 V, bulk modulus x0.6-1.3, viscous and
  Coulomb friction x0.5-2, mass x0.8-1.5, Stribeck ratio 1-1.5, leakage x0.5-3) on hardware-I's plant.

Several seeds run one after the other and end with a table of the median and worst ratios. Per press:

1. the identification stroke (config/recipes/identify.yaml, as config/scenarios/identify.yaml runs it) on the
   true press, offline: ``pressctl sim --scenario true-stroke.yaml --out stroke.csv``;
2. ``pressctl identify --csv stroke.csv --scenario config/scenarios/hardware-I.yaml --scenario-out
   identified-hw1.yaml``: hardware-I (the test cycle: reference, sensors, loads, valve dynamics) with its
   plant replaced by the identified press. The valve's data sheet as the controllers know it
   (``press.valve_overlap_v``, ``press.valve_null_leakage``) is the identified one there, as the commissioning
   procedure puts it (the patch of ``identify --out``), and the true one on the true press's scenario;
3. ``pressctl tune`` of each controller on (a) identified-hw1.yaml and (b) true-hw1.yaml (hardware-I on the
   true press): same budget, seed, window, perturbed plants and objective, no held-out runs (defaults: budget
   16, seed 1, one perturbed plant, window 12 s = one period of trajectory I; a 6 s window sees only the
   first half period and tunes away from where hardware-I's error is);
4. both tuned gain sets (and the untuned press.yaml gains) run the whole 48 s of hardware-I on the **true**
   press (the set tuned on the identified press with the identified data sheet, as it would be commissioned);
   printed: max|e|, RMS e, rms du (valve activity) and the ratios identified-tuned / true-tuned of max|e| and
   RMS e (issue 13 asks for <= 1.5; exit 1 if a ratio is above).

Every command is printed as run. Writes its files to --workdir (default: a new temporary directory), one
sub-directory per press.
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


def true_press(seed: int) -> tuple[dict, str]:
    """hardware-I's ``plant:`` mapping for the true press of ``seed`` (module docstring) and a description."""
    import numpy as np

    from presscontrol.config import load_scenario
    from presscontrol.ident import spread
    from presscontrol.params import to_mapping

    hw = yaml.safe_load((SCN / "hardware-I.yaml").read_text())
    if seed == 0:
        plant = hw["plant"]
        valve = plant["valve"]
        valve["gain_a_factor"], valve["gain_b_factor"] = EDGE_A, EDGE_B
        valve["null_leakage"] = float(valve["null_leakage"]) * LEAK_FACTOR
        return plant, f"hardware-I's plant, edges {EDGE_A}/{EDGE_B}, null leakage x{LEAK_FACTOR:g}"
    press = spread.draw(np.random.default_rng(seed))
    plant = to_mapping(spread.plant_of(press, load_scenario(SCN / "hardware-I.yaml").scenario.plant))
    return plant, "drawn (seed %d): " % seed + ", ".join(f"{k} {v:.3g}" for k, v in press.items())


def _data_sheet(scn: dict) -> None:
    """The controllers' valve data sheet of scenario mapping ``scn`` set to its plant's overlap and leakage."""
    valve = scn["plant"]["valve"]
    scn.setdefault("press", {})
    scn["press"]["valve_overlap_v"] = float(valve.get("overlap_v", 0.0) or 0.0)
    scn["press"]["valve_null_leakage"] = float(valve["null_leakage"])


def write_scenarios(work: Path, seed: int) -> tuple[Path, Path, str]:
    """true-hw1.yaml (hardware-I on the true press of ``seed``), true-stroke.yaml (the identification stroke on
    it) and the press's description."""
    hw = yaml.safe_load((SCN / "hardware-I.yaml").read_text())
    hw["plant"], what = true_press(seed)
    hw["description"] = f"hardware-I on the true press: {what}"[:200]
    hw["press_config"] = str(PRESS)
    _data_sheet(hw)
    true_hw = work / "true-hw1.yaml"
    true_hw.write_text(yaml.safe_dump(hw, sort_keys=False))
    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError

    try:
        load_scenario(true_hw)
    except ConfigError as e:  # a stiffer press than hardware-I's: the RK4 step must resolve its pressure mode
        if "plant.substep_s" not in str(e):
            raise
        hw["plant"]["substep_s"] = 1e-4
        true_hw.write_text(yaml.safe_dump(hw, sort_keys=False))
        load_scenario(true_hw)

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
    return true_hw, stroke, what


def with_identified_sheet(identified: Path, true_hw: Path, work: Path) -> Path:
    """The identified scenario with the identified valve data sheet and the true press's RK4 step (rewritten in
    place), and the true press's scenario with that data sheet (where the gains tuned on the identified press
    are judged)."""
    text = identified.read_text()
    head = "".join(line + "\n" for line in text.splitlines() if line.startswith("#"))
    ident = yaml.safe_load(text)
    _data_sheet(ident)
    hw = yaml.safe_load(true_hw.read_text())
    ident["plant"]["substep_s"] = hw["plant"]["substep_s"]  # the same integration as the true press
    identified.write_text(head + yaml.safe_dump(ident, sort_keys=False))
    hw["press"] = dict(ident["press"])
    out = work / "true-hw1-identified-sheet.yaml"
    out.write_text(yaml.safe_dump(hw, sort_keys=False))
    return out


def tuned_gains(patch: Path, controller: str) -> dict:
    return yaml.safe_load(patch.read_text())["control"][controller]


def evaluate(scenario: Path, controller: str, gains: dict) -> dict:
    from presscontrol.tuning.evaluate import Case, run_case

    return run_case(Case(scenario=str(scenario), controller=controller, gains=tuple(sorted(gains.items()))))


def one_press(work: Path, seed: int, a, P) -> list:
    """Steps 1-4 of the module docstring on the true press of ``seed``: [(controller, results), ...]."""
    work.mkdir(parents=True, exist_ok=True)
    true_hw, stroke, what = write_scenarios(work, seed)
    print(f"\n=== press seed {seed}: {what}\n    work directory {work}", flush=True)
    csv = work / "stroke.csv"
    ident = work / "identified-hw1.yaml"
    run([*P, "sim", "--scenario", str(stroke), "--out", str(csv)])
    out = run([*P, "identify", "--csv", str(csv), "--config", str(PRESS), "--scenario", str(SCN / "hardware-I.yaml"),
               "--max-steps", str(a.max_steps), "--scenario-out", str(ident)], log=work / "identify.log")
    print(out)
    true_ident_sheet = with_identified_sheet(ident, true_hw, work)
    common = ["--held-out", "--spread-scenario", str(SCN / "paper-I.yaml"), "--budget", str(a.budget),
              "--seed", str(a.seed), "--window", f"{a.window:g}", "--plants", str(a.plants)]
    rows = []
    from presscontrol.tuning import space

    for c in a.controller:
        patches = {}
        for label, scn in (("identified", ident), ("true", true_hw)):
            patches[label] = work / f"{c}-{label}.yaml"
            run([*P, "tune", "--controller", c, "--scenario", str(scn), *common, "--out", str(patches[label])],
                log=work / f"tune-{c}-{label}.log")
        res = {"untuned": evaluate(true_hw, c, {}),
               "true": evaluate(true_hw, c, tuned_gains(patches["true"], c)),
               "identified": evaluate(true_ident_sheet, c, tuned_gains(patches["identified"], c))}
        rows.append((c, res))
        keys = [k.key for k in space.knobs(c)]
        for label, patch in patches.items():
            g = tuned_gains(patch, c)
            print(f"{c} tuned on {label}: " + " ".join(f"{k}={g[k]:.4g}" for k in keys))
    print(f"\nOn the TRUE press's hardware-I (48 s, {true_hw}); tuning: budget {a.budget}, seed {a.seed}, "
          f"window {a.window:g} s, {a.plants} perturbed plant(s)")
    print(f"{'controller':<10} {'gains':<22} {'max|e| um':>10} {'RMS e um':>9} {'rms du mV':>10}")
    for c, res in rows:
        for label in ("untuned", "true", "identified"):
            r = res[label]
            name = {"untuned": "press.yaml (untuned)", "true": "tuned on true press",
                    "identified": "tuned on identified"}[label]
            print(f"{c:<10} {name:<22} {r['max_abs_error_true_m'] * 1e6:>10.2f} {r['rms_error_true_m'] * 1e6:>9.2f} {r['rms_du_v'] * 1e3:>10.2f}")
        rmax, rrms = ratios(res)
        print(f"{c:<10} ratio identified/true: max|e| {rmax:.3f}, RMS {rrms:.3f} "
              f"({'within' if rmax <= 1.5 and rrms <= 1.5 else 'NOT within'} 1.5x)", flush=True)
    return rows


def ratios(res) -> tuple[float, float]:
    return (res["identified"]["max_abs_error_true_m"] / res["true"]["max_abs_error_true_m"],
            res["identified"]["rms_error_true_m"] / res["true"]["rms_error_true_m"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--press-seed", type=int, nargs="+", default=[0],
                    help="true presses: 0 = hardware-I's plant with unequal edges, S >= 1 = drawn from issue 13's spread")
    ap.add_argument("--controller", nargs="+", default=["pid_ff"])
    ap.add_argument("--budget", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--window", type=float, default=12.0)
    ap.add_argument("--plants", type=int, default=1)
    ap.add_argument("--max-steps", type=int, default=12)
    ap.add_argument("--workdir", default=None)
    a = ap.parse_args(argv)
    if any(s < 0 for s in a.press_seed):
        ap.error(f"--press-seed: got {a.press_seed}, expected integers >= 0")
    work = Path(a.workdir) if a.workdir else Path(tempfile.mkdtemp(prefix="identtune-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"work directory: {work}")
    P = _pressctl()
    per_press = [(seed, one_press(work / f"press-{seed}", seed, a, P)) for seed in a.press_seed]
    print(f"\nSummary over {len(per_press)} true press(es) (seeds {' '.join(map(str, a.press_seed))}): "
          f"identified-tuned / true-tuned on the true press's 48 s hardware-I")
    print(f"{'controller':<10} {'press':>6} {'max|e| ratio':>13} {'RMS ratio':>10}")
    ok = True
    import statistics

    for c in a.controller:
        rs = []
        for seed, rows in per_press:
            res = dict(rows)[c]
            rs.append(ratios(res))
            print(f"{c:<10} {seed:>6} {rs[-1][0]:>13.3f} {rs[-1][1]:>10.3f}")
        mx, rm = [r[0] for r in rs], [r[1] for r in rs]
        print(f"{c:<10} {'median':>6} {statistics.median(mx):>13.3f} {statistics.median(rm):>10.3f}")
        print(f"{c:<10} {'worst':>6} {max(mx):>13.3f} {max(rm):>10.3f}")
        ok = ok and max(mx) <= 1.5 and max(rm) <= 1.5
    print(f"{'all within' if ok else 'NOT all within'} 1.5x; files: {work}{os.sep}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
