"""The EDO on presses that differ from its model: a valve whose flow gain is off its data sheet (per edge pair),
a workpiece held under load, and a press whose valve data sheet (overlap, bandwidth) the scenario declares."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_scenario
from presscontrol.control.pipeline import make_pipeline
from presscontrol.errors import ConfigError
from presscontrol.sim.runner import simulate

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"
UM = 1e-6


def sim(name, controller="edo", duration=None):
    loaded = load_scenario(SCN / f"{name}.yaml")
    pipe = make_pipeline(loaded.config, controller, loaded.scenario.trajectory)
    return loaded, simulate(loaded, pipe, duration_s=duration, controller=controller)


@pytest.mark.parametrize("name, ka, kb", [("valve-gain-high", 1.3, 1.35), ("valve-gain-low", 0.65, 0.7)])
def test_a_valve_off_its_data_sheet_is_learnt_and_tracked(name, ka, kb):
    """The paper's law with the tuned integral term diverged at 1.3x (22 mm) and reached 237 um at 0.65x; the
    flow estimate learns each edge pair's gain from the pressure equations within the first stroke."""
    loaded, res = sim(name, duration=12.0)
    s = res.summary()
    assert s["max_abs_error_true_m"] < 5 * UM, s
    t = res.column("t_s")
    late = t > 6.0
    assert np.median(res.column("kq_a_hat")[late]) == pytest.approx(ka, abs=0.06)
    assert np.median(res.column("kq_b_hat")[late]) == pytest.approx(kb, abs=0.06)


def test_workpiece_hold_without_limit_cycle_or_relief():
    """Position control against a 2e7 N/m part, about 50 kN: the hold under load within 50 um, per-cycle
    command change rms <= 20 mV, the cap-side relief (14 MPa) never opens. (With d_hat projected at +-20 kN,
    which the load exceeds, it limit-cycled at +-220 um and opened the relief.)"""
    loaded, res = sim("workpiece")
    xd, vd = res.column("x1d_m"), res.column("v1d_mps")
    hold = (np.abs(xd - 0.1225) < 1e-9) & (vd == 0.0)
    assert hold.sum() >= 1900
    e = res.column("x1_true_m") - xd
    assert np.max(np.abs(e[hold])) < 50 * UM
    du = np.diff(res.column("u_v"))
    both = hold[1:] & hold[:-1]
    assert np.sqrt(np.mean(du[both] ** 2)) < 0.020
    assert res.column("p1_true_pa").max() < loaded.scenario.plant.relief.pressure_pa
    assert np.mean(res.column("d_hat_n")[hold]) > 4.5e4  # the load is inside the projection


def test_a_scenario_declares_its_press_valve_data_sheet():
    loaded = load_scenario(SCN / "hardware-I.yaml")
    assert loaded.config.press.valve_overlap_v == 0.05 and loaded.config.press.valve_bandwidth_hz == 60.0
    assert load_scenario(SCN / "paper-I.yaml").config.press.valve_overlap_v == 0.0


def test_a_bad_press_key_in_a_scenario_names_it(tmp_path):
    text = (SCN / "hardware-II.yaml").read_text().replace("valve_overlap_v: 0.05", "valve_overlap_v: -1.0")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("../press.yaml", str((SCN.parent / "press.yaml").resolve())))
    with pytest.raises(ConfigError, match="press.valve_overlap_v"):
        load_scenario(bad)


def test_overlap_declared_removes_the_reversal_stall_on_hardware_I():
    """hardware-I (the first reversal, 13 s) with the data sheet's overlap (the shipped file) against the same
    press told zero lap: the ram stalls inside the dead band at the reversal (40 against 15 um)."""
    loaded, res = sim("hardware-I", duration=13.0)
    zero = dataclasses.replace(loaded, config=dataclasses.replace(
        loaded.config, press=dataclasses.replace(loaded.config.press, valve_overlap_v=0.0)))
    pipe = make_pipeline(zero.config, "edo", zero.scenario.trajectory)
    res0 = simulate(zero, pipe, duration_s=13.0, controller="edo")
    assert res.summary()["max_abs_error_true_m"] < 20 * UM
    assert res.summary()["max_abs_error_true_m"] < 0.7 * res0.summary()["max_abs_error_true_m"]
