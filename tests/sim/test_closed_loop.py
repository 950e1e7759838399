"""Each controller in closed loop with the simulated press meets a bound (short runs of the paper's
experiments with the scenarios' realistic sensors), bumpless enable, controller switch and hold."""

import dataclasses
import math
from pathlib import Path

import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.params import TrajectoryParams
from presscontrol.sim.plant import Plant
from presscontrol.sim.runner import simulate

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
UM = 1e-6


def run(scenario, controller, duration_s=None):
    loaded = load_scenario(SCN / f"{scenario}.yaml")
    pipe = make_pipeline(loaded.config, controller, loaded.scenario.trajectory)
    return simulate(loaded, pipe, duration_s=duration_s, controller=controller).summary()


# (scenario, controller, duration, bound on max|e| [um], bound on max|e| outside the step windows [um])
CASES = [
    ("paper-II", "edo", None, 3.0, None),
    ("paper-II", "arc", None, 5.0, None),
    ("paper-II", "pid_ff", None, 30.0, None),
    ("paper-II", "edo_paper", None, 150.0, None),
    ("paper-I", "edo", 24.0, 5.0, None),
    ("mismatch-II", "edo", None, 300.0, 10.0),
    ("mismatch-II", "arc", None, 400.0, 10.0),
    ("mismatch-II", "pid_ff", None, 400.0, 60.0),
    ("hardware-II", "edo", None, 60.0, None),
    ("hardware-II", "arc", None, 60.0, None),
]


@pytest.mark.parametrize("scenario,controller,duration,bound,bound_outside", CASES,
                         ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_tracking_bound(scenario, controller, duration, bound, bound_outside):
    s = run(scenario, controller, duration)
    assert s["max_abs_error_true_m"] <= bound * UM, s
    if bound_outside is not None:
        assert s["max_abs_error_outside_steps_true_m"] <= bound_outside * UM, s
    assert s["peak_abs_u_v"] < 10.0  # never saturates on these references
    assert s.get("bad_commands", 0) == 0


@pytest.mark.parametrize("controller,lo,hi", [("pid", 500.0, 700.0), ("pid_e", 550.0, 800.0)])
def test_pid_following_error_is_the_papers_experiment(controller, lo, hi):
    """PID without feed-forward lags by v/(Kp Kv): ~0.6 mm at 31 mm/s, the paper's experimental +-0.6 mm."""
    s = run("paper-II", controller)
    assert lo * UM <= s["max_abs_error_true_m"] <= hi * UM, s


@pytest.mark.slow
@pytest.mark.parametrize("scenario,bound,bound_outside", [("mismatch-I", 300.0, 10.0), ("hardware-I", 60.0, None)])
def test_edo_on_trajectory_I_with_mismatch(scenario, bound, bound_outside):
    s = run(scenario, "edo", 24.0)  # includes the 5 kN step on at 9 s, off at 15 s; two velocity reversals
    assert s["max_abs_error_true_m"] <= bound * UM, s
    if bound_outside is not None:
        assert s["max_abs_error_outside_steps_true_m"] <= bound_outside * UM, s


def _loop(loaded, pipe, seconds, dt=1e-3, events=None):
    plant = Plant.from_scenario(loaded, dt_s=dt)
    x, p1, p2 = plant.measure()
    pipe.reset(0.0, x, p1, p2)
    rows = []
    for k in range(int(round(seconds / dt))):
        t = k * dt
        if events and k in events:
            events[k](pipe)
        x, p1, p2 = plant.measure()
        u = pipe.step(t, dt, x, p1, p2)
        rows.append((t, plant.x1_m, u, pipe.x1d))
        plant.step(u)
    return rows


# edo_paper is left out on purpose: its literal sgn(s) switches m c2 = 1750 N at every sign change of s,
# i.e. ~0.2 V of chatter from the first sample on (the paper's law; the reason the tuned set has a layer)
@pytest.mark.parametrize("controller", ["edo", "arc", "arc_soft", "pid", "pid_e", "pid_ff"])
def test_enable_at_rest_moves_the_command_less_than_50mV(controller):
    loaded = load_scenario(SCN / "paper-II.yaml")
    hold = TrajectoryParams(kind="hold", start_m=0.1)
    loaded = dataclasses.replace(loaded, scenario=dataclasses.replace(
        loaded.scenario, trajectory=hold, plant=dataclasses.replace(loaded.scenario.plant, initial_position_m=0.1)))
    pipe = make_pipeline(loaded.config, controller, hold)
    rows = _loop(loaded, pipe, 0.05)
    assert max(abs(r[2]) for r in rows) < 0.05


@pytest.mark.parametrize("to", ["arc", "arc_soft", "pid_ff", "edo"])
def test_switching_controller_in_motion_is_bumpless(to):
    loaded = load_scenario(SCN / "paper-II.yaml")
    pipe = make_pipeline(loaded.config, "arc" if to == "edo" else "edo", loaded.scenario.trajectory)
    k_sw = 3000  # at 3 s: full speed (31 mm/s)
    rows = _loop(loaded, pipe, 3.5, events={k_sw: lambda p: p.switch_controller(to)})
    du = abs(rows[k_sw][2] - rows[k_sw - 1][2])
    step_before = max(abs(rows[k][2] - rows[k - 1][2]) for k in range(k_sw - 200, k_sw))
    assert du < 0.05 + step_before
    assert pipe.controller.name == to
    assert all(math.isfinite(r[2]) for r in rows)


@pytest.mark.parametrize("to", ["pid", "pid_ff"])
def test_switching_edo_to_pid_in_motion_keeps_the_command(to):
    """edo -> pid / pid_ff at 3 s on paper-II (31 mm/s upwards, about -1.5 V): the PID presets its integral
    so that its first command is the command in force. For PID (39) without feed-forward the integral then
    carries the velocity demand and hands it back to the following error over Kp/Ki = 23 s."""
    loaded = load_scenario(SCN / "paper-II.yaml")
    pipe = make_pipeline(loaded.config, "edo", loaded.scenario.trajectory)
    k_sw = 3000
    rows = _loop(loaded, pipe, 3.2, events={k_sw: lambda p: p.switch_controller(to)})
    assert abs(rows[k_sw - 1][2]) > 1.0  # really in motion
    assert abs(rows[k_sw][2] - rows[k_sw - 1][2]) < 0.05
    assert max(abs(rows[k][2] - rows[k - 1][2]) for k in range(k_sw, k_sw + 50)) < 0.05
    assert pipe.controller.name == to


def test_hold_in_motion_stops_smoothly_near_the_present_position():
    loaded = load_scenario(SCN / "paper-II.yaml")
    pipe = make_pipeline(loaded.config, "edo", loaded.scenario.trajectory)
    k_hold = 3000  # at full speed, 31 mm/s upwards
    rows = _loop(loaded, pipe, 4.0, events={k_hold: lambda p: p.hold()})
    x_at_hold = rows[k_hold - 1][3]
    x_end = pipe.trajectory.end_m
    # stopping distance 0.4 v T with T = 16/9 v / a_max: ~0.7 mm from 31 mm/s at 1 m/s^2
    assert 0.3e-3 < abs(x_end - x_at_hold) < 1.0e-3
    # a 1 m/s^2 stop is 60 times the paper's acceleration: the EDO lags it by up to ~0.1 mm (velocity-filter
    # delay against the jerk of the stop), then settles
    assert max(abs(r[1] - r[3]) for r in rows[k_hold:]) < 150 * UM
    assert max(abs(r[1] - x_end) for r in rows[-200:]) < 3 * UM  # and holds there
    assert max(abs(rows[k][2] - rows[k - 1][2]) for k in range(k_hold, k_hold + 5)) < 0.1
