"""Fast jerk-limited moves (config/scenarios/moves.yaml: 20 <-> 180 mm, up to 0.2 m/s, 1 m/s^2, 20 m/s^3) in
closed loop on the nominal press. The EDO's bound is the issue's target (40 um; it measures 16 um with the
velocity-lag correction and the valve lead, docs/control.md); the others record what each achieves today
with some margin, so that a regression fails; they are not a specification of the press."""

from pathlib import Path

import dataclasses

import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.sim.runner import simulate

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
UM = 1e-6


def run(controller, control=None, **edo_gains):
    loaded = load_scenario(SCN / "moves.yaml")
    cfg = loaded.config
    if edo_gains or control:
        cp = dataclasses.replace(cfg.control, edo=dataclasses.replace(cfg.control.edo, **edo_gains), **(control or {}))
        cfg = dataclasses.replace(cfg, control=cp)
    pipe = make_pipeline(cfg, controller, loaded.scenario.trajectory)
    return simulate(loaded, pipe, controller=controller).summary()


# (controller, EDO gain overrides, bound on max|e| [um], bound on RMS e [um]); measured 16/1.4, 17/1.4, 39/8
CASES = [
    ("edo", {}, 40.0, 5.0),
    ("edo", {"velocity_observer_radps": 1000.0}, 40.0, 5.0),
    ("arc", {}, 50.0, 11.0),
]


@pytest.mark.parametrize("controller,gains,bound,bound_rms", CASES, ids=["edo", "edo-velocity-observer", "arc"])
def test_moves_tracking_bound(controller, gains, bound, bound_rms):
    s = run(controller, **gains)
    assert s["max_abs_error_true_m"] <= bound * UM, s
    assert s["rms_error_true_m"] <= bound_rms * UM, s
    assert s["peak_abs_u_v"] < 10.0, s  # 0.2 m/s needs about 8 V: no saturation
    assert s.get("bad_commands", 0) == 0


def test_lag_corrections_remove_most_of_the_edo_error_on_moves():
    """The velocity-lag correction (the estimator's own group delay) and the valve lead (the data sheet's lag)
    more than halve the EDO's error on fast moves; the paper's law without them lags in every jerk phase."""
    base = run("edo")["max_abs_error_true_m"]
    plain = run("edo", control=dict(velocity_lag_correction=False, valve_lead=False))["max_abs_error_true_m"]
    assert base < 0.5 * plain
