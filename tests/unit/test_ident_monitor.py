"""Condition monitoring, the pure parts: the leakage estimate inverts the plant's own rest balance; the
monitor's trend, thresholds and hysteresis; estimates that a cycle does not allow are nan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from presscontrol.hydraulics import HydraulicModel
from presscontrol.ident.monitor import (ConditionMonitor, MonitorParams, commissioning_values, cycle_estimates,
                                        estimate_friction, estimate_leakage)
from presscontrol.params import PlantParams, PressParams, ValveParams
from presscontrol.sim.plant import Plant


@pytest.mark.parametrize("kl", [1e-13, 3e-13, 9e-13])
@pytest.mark.parametrize("x", [0.02, 0.1, 0.19])
def test_leakage_from_the_rest_command(kl, x):
    press = PressParams()
    plant = Plant(press, PlantParams(valve=ValveParams(null_leakage=kl, gain_a_factor=1.1, gain_b_factor=0.9,
                                                       overlap_v=0.03)))
    p1, p2, u = plant.rest_state(x)
    est = estimate_leakage(u, p1, p2, HydraulicModel(press), gain_a=1.1, gain_b=0.9, overlap_v=0.03)
    assert est == pytest.approx(kl, rel=1e-3)


def test_leakage_inside_overlap_is_zero():
    assert estimate_leakage(0.02, 5e6, 1.2e7, HydraulicModel(PressParams()), overlap_v=0.05) == 0.0


def test_friction_cancels_direction_independent_force():
    # d-hat = true friction - model friction + a constant mismatch of 300 N
    fc_model, b = 1200.0, 1e5
    true = 1800.0
    d_down = (true - fc_model) + 300.0
    d_up = -(true - fc_model) + 300.0
    assert estimate_friction(0.02, d_down, -0.02, d_up, b, fc_model) == pytest.approx(true + b * 0.02)


def test_monitor_trend_threshold_hysteresis():
    mon = ConditionMonitor({"leakage": 1.0, "friction_n": 100.0}, MonitorParams(trend_cycles=3))
    seq = [1.0, 1.1, 2.5, 2.6, 2.7, 1.95, 1.95]
    raised = [mon.update({"leakage": v, "friction_n": 100.0}) for v in seq]
    names = [[w.name for w in r] for r in raised]
    assert names[2] == []                       # one high value: the median of three is not yet above 2
    assert names[3] == ["LEAKAGE_HIGH"]         # two of the last three above 2x
    assert all(n == [] for n in names[4:])      # raised once, not every cycle
    assert "LEAKAGE_HIGH" in mon.active         # 1.95x: within the hysteresis, still in force
    mon.update({"leakage": 1.0})
    mon.update({"leakage": 1.0})
    assert "LEAKAGE_HIGH" not in mon.active     # below (2.0 - 0.1)x: cleared
    assert "FRICTION_HIGH" not in mon.active


def test_nan_estimates_are_skipped_and_no_baseline_no_warning():
    mon = ConditionMonitor({"friction_n": 100.0})
    for _ in range(5):
        assert mon.update({"leakage": 5.0, "friction_n": math.nan}) == []
    assert commissioning_values([{"leakage": math.nan, "friction_n": 2.0}, {"leakage": 1.0, "friction_n": 4.0}]) == \
        {"leakage": 1.0, "friction_n": 3.0}


def test_cycle_without_rest_or_moves_gives_nan():
    n = 1000
    t = np.arange(n) * 1e-3
    cols = ("t_s", "u_v", "p1_pa", "p2_pa", "x1_m", "x2_est_mps", "v1d_mps", "a1d_mps2", "d_hat_n", "b_hat_nspm")
    data = np.column_stack([t, np.zeros(n), np.full(n, 7e6), np.full(n, 1.27e7), 0.1 + 0.01 * t, np.full(n, 0.01),
                            np.full(n, 0.01), np.zeros(n), np.zeros(n), np.full(n, 1e5)])
    est = cycle_estimates(cols, data, HydraulicModel(PressParams()))
    assert math.isnan(est["leakage"]) and math.isnan(est["friction_n"])
