"""Condition monitoring on a simulated series of press cycles (issue 13): a null leakage growing to 3x raises
the leakage warning before it reaches 3x; friction growing to 2x raises the friction warning; a healthy press
over the same series raises none. Each cycle: the EDO holds 1 s, moves 40 mm down and back at 20 mm/s, dwells.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.hydraulics import HydraulicModel
from presscontrol.ident.monitor import ConditionMonitor, commissioning_values, cycle_estimates
from presscontrol.params import Move, TrajectoryParams
from presscontrol.sim import runner
from presscontrol.trajectory import make_trajectory

ROOT = Path(__file__).resolve().parents[2]
CYCLES = 10
TRAJ = TrajectoryParams(kind="moves", start_m=0.1, moves=(Move(0.1, 0.02, 0.2, 5.0, 1.0), Move(0.14, 0.02, 0.2, 5.0, 0.5),
                                                         Move(0.1, 0.02, 0.2, 5.0, 1.2)))


def _cycle(loaded, leakage: float, friction: float, seed: int) -> dict:
    scn = loaded.scenario
    plant = dataclasses.replace(
        scn.plant, valve=dataclasses.replace(scn.plant.valve, null_leakage=3e-13 * leakage),
        deviations=dataclasses.replace(scn.plant.deviations, coulomb_factor=friction, damping_factor=friction))
    duration = make_trajectory(TRAJ).duration_s + 0.5
    scn = dataclasses.replace(scn, trajectory=TRAJ, duration_s=duration, seed=seed, plant=plant)
    lo = dataclasses.replace(loaded, scenario=scn)
    res = runner.simulate(lo, runner.make_controller(lo, "edo"))
    return cycle_estimates(res.columns, res.data, HydraulicModel(lo.config.press))


@pytest.fixture(scope="module")
def series():
    loaded = load_scenario(ROOT / "config" / "scenarios" / "moves.yaml")  # nominal press, realistic sensors
    commissioning = commissioning_values([_cycle(loaded, 1.0, 1.0, seed=100)])
    growth = np.linspace(0.0, 1.0, CYCLES)
    out = {"commissioning": commissioning}
    for name, leak, fric in (("healthy", np.ones(CYCLES), np.ones(CYCLES)),
                             ("wearing", 1.0 + 2.0 * growth, 1.0 + growth)):
        mon = ConditionMonitor(commissioning)
        raised = []
        for k in range(CYCLES):
            est = _cycle(loaded, float(leak[k]), float(fric[k]), seed=k + 1)
            raised += [(k, w) for w in mon.update(est)]
        out[name] = (mon, raised, leak, fric)
    return out


def test_commissioning_values_match_the_plant(series):
    c = series["commissioning"]
    assert c["leakage"] == pytest.approx(3e-13, rel=0.05)
    assert c["friction_n"] == pytest.approx(1200.0 + 1e5 * 0.02, rel=0.05)  # Fc + b v at 20 mm/s


def test_growing_leakage_warns_before_3x(series):
    mon, raised, leak, _ = series["wearing"]
    first = [(k, w) for k, w in raised if w.name == "LEAKAGE_HIGH"]
    assert first, "no leakage warning while the leakage grew to 3x"
    k, w = first[0]
    assert leak[k] < 3.0 and w.ratio > 2.0
    assert "LEAKAGE_HIGH" in mon.active and "null leakage" in w.text()


def test_growing_friction_warns(series):
    mon, raised, _, fric = series["wearing"]
    first = [(k, w) for k, w in raised if w.name == "FRICTION_HIGH"]
    assert first and fric[first[0][0]] < 2.0


def test_healthy_press_raises_nothing(series):
    mon, raised, _, _ = series["healthy"]
    assert raised == [] and mon.active == {}
    assert max(mon.history["leakage"]) < 1.2 * series["commissioning"]["leakage"]
