"""The baselines (ARC, ARC soft, PID (39), PID (40), PID (39) + velocity feed-forward) in closed loop with the
simulated press, trajectory II (6 s) with the scenarios' realistic sensors: each meets a bound, PID (39) lands
at its following error (the paper's experimental +-0.6 mm), the ordering is the expected one, the ARC's load
estimate follows a load step, and enabling at rest does not jump the command.

Bounds are about 1.5-2x the measured values (docs: the comparison table), so a real regression fails."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.sim.runner import simulate

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
UM = 1e-6


def run(scenario, controller, duration_s=None, scenario_change=None):
    loaded = load_scenario(SCN / f"{scenario}.yaml")
    if scenario_change is not None:
        loaded = dataclasses.replace(loaded, scenario=scenario_change(loaded.scenario))
    pipe = make_pipeline(loaded.config, controller, loaded.scenario.trajectory)
    res = simulate(loaded, pipe, duration_s=duration_s, controller=controller)
    return res.summary(), res


# (scenario, controller, max|e| bound [um], outside-steps bound [um] or None, RMS bound [um])
# measured (max / outside / RMS): see the comments
CASES = [
    ("paper-II", "arc", 7.0, None, 5.0),          # 4.0 / - / 3.1 with the tuned gains (docs/tuning.md; 2.1 / 1.3 before)
    ("paper-II", "arc_soft", 30.0, None, 22.0),   # 17 / - / 13
    ("paper-II", "pid_ff", 2.0, None, 1.0),       # 0.6 / - / 0.2 with the tuned gains (7.0 / 4.2 before)
    ("mismatch-II", "arc", 350.0, 6.0, 20.0),     # 232 / 2.2 / 13 (the 5 kN step: the oil spring)
    ("mismatch-II", "arc_soft", 250.0, 30.0, 22.0),  # 141 / 18 / 14
    ("mismatch-II", "pid_ff", 250.0, 45.0, 30.0),    # 152 / 25 / 18
    ("hardware-II", "arc", 25.0, None, 10.0),     # 12 / - / 5.3
    ("hardware-II", "arc_soft", 100.0, None, 80.0),  # 61 / - / 51
    ("hardware-II", "pid_ff", 50.0, None, 35.0),     # 26 / - / 22
]


@pytest.mark.parametrize("scenario,controller,bound,bound_outside,bound_rms", CASES,
                         ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_baseline_meets_its_bound(scenario, controller, bound, bound_outside, bound_rms):
    s, _ = run(scenario, controller)
    assert s["max_abs_error_true_m"] <= bound * UM, s
    assert s["rms_error_true_m"] <= bound_rms * UM, s
    if bound_outside is not None:
        assert s["max_abs_error_outside_steps_true_m"] <= bound_outside * UM, s
    assert s["peak_abs_u_v"] < 10.0, s  # the valve is ~7x oversized for this reference: never saturated
    assert s.get("bad_commands", 0) == 0


@pytest.mark.parametrize("scenario", ["paper-II", "mismatch-II", "hardware-II"])
def test_pid39_lands_at_its_following_error(scenario):
    """Without feed-forward PID (39) lags by about v/(Kp Kv) = 31 mm/s / (2300 V/m * 0.021 m/s/V) ~ 0.6 mm on the
    upstroke: the paper's *experimental* +-0.6 mm (its simulated +-0.2 mm does not follow from its gains)."""
    s, _ = run(scenario, "pid")
    assert 400 * UM <= s["max_abs_error_true_m"] <= 800 * UM, s
    assert s["peak_abs_u_v"] < 10.0


def test_pid40_lags_more_than_pid39():
    """(40) has the lower Kp (1800 V/m): a proportionally larger following error."""
    s39, _ = run("paper-II", "pid")
    s40, _ = run("paper-II", "pid_e")
    ratio = s40["max_abs_error_true_m"] / s39["max_abs_error_true_m"]
    assert 1.0 < ratio < 2300.0 / 1800.0 + 0.1, (s39, s40)


def test_ordering_on_the_nominal_press():
    """With the equal-effort tuned gains (docs/tuning.md) PID + feed-forward < ARC < PID on the nominal press:
    the tuned ARC trades nominal accuracy for its margin on the perturbed plants (it diverged on one of the
    tuner's plants with the hand-picked set); the feed-forward alone removes >20x."""
    e = {c: run("paper-II", c)[0]["max_abs_error_true_m"] for c in ("arc", "pid_ff", "pid")}
    assert e["pid_ff"] < e["arc"] < e["pid"], e
    assert e["pid"] > 20 * e["pid_ff"], e


def test_arc_load_estimate_follows_the_load_step():
    """mismatch-II: a 5 kN step load (positive opposes +x) at 2 s. d^ takes it up within a fraction of a
    second (it also absorbs the mismatch of mass, damping and friction, so only the step is compared)."""
    s, res = run("mismatch-II", "arc")
    t = res.column("t_s")
    d = res.column("d_hat_n")
    before = d[(t > 1.7) & (t < 1.99)].mean()
    after = d[(t > 2.5) & (t < 2.8)].mean()
    assert 3500.0 < after - before < 6500.0, (before, after)
    lo, hi = -2e4, 2e4
    assert np.all((d >= lo) & (d <= hi))


@pytest.mark.parametrize("controller", ["arc", "arc_soft", "pid", "pid_e", "pid_ff"])
def test_enabling_at_rest_does_not_jump_the_command(controller):
    """The run starts at rest with the reference at rest at the measured position (the sine starts with
    v = 0): the first command is within 0.05 V of null."""
    _, res = run("paper-II", controller, duration_s=0.05)
    u = res.column("u_v")
    assert abs(u[0]) < 0.05, u[:5]
    assert np.all(np.abs(u[:10]) < 0.1), u[:10]


def test_soft_arc_survives_a_25_hz_valve():
    """The softer set is the robust one (control-law.md: robust down to a 25 Hz valve); the tuned set's
    loop gains are too high for a valve that slow."""

    def slow_valve(scn):
        return dataclasses.replace(scn, plant=dataclasses.replace(
            scn.plant, valve=dataclasses.replace(scn.plant.valve, bandwidth_hz=25.0)))

    s, _ = run("mismatch-II", "arc_soft", scenario_change=slow_valve)
    assert s["max_abs_error_outside_steps_true_m"] <= 60 * UM, s
    assert s["peak_abs_u_v"] < 10.0, s
