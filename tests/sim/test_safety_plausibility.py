"""The pressure transducers' analytic redundancy (PRESSURE_IMPLAUSIBLE) in the closed loop: a 1 MPa offset on
either transducer is caught at rest, and nothing trips where the force balance is not valid (moving, in
contact with a part, against an unknown load) or where it holds (every shipped scenario, offsets of 15-20 kPa,
a 30 % mass error)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_safety_injected import Harness

from presscontrol.rt.loop import fault_names
from presscontrol.safety import faults as F
from presscontrol.safety.params import SafetyParams

A1, A2, MG = 5.0265e-3, 3.0361e-3, 175.0 * 9.81
#: moves.yaml runs its long strokes at 0.2 m/s, above the shipped 0.15 m/s over-speed limit
MOVES_SAFETY = dataclasses.replace(SafetyParams(), velocity_max_mps=0.25)


def residual(h):
    """A1 p1 - A2 p2 + m g on the readings (what the monitor judges)."""
    return A1 * h.col("p1_pa") - A2 * h.col("p2_pa") + MG


@pytest.mark.parametrize("fault,offset_pa", [("p1_offset", 1e6), ("p1_offset", -1e6), ("p2_offset", 1e6),
                                             ("p2_offset", -1e6)])
def test_a_1_mpa_transducer_offset_is_detected_at_rest_and_the_outputs_go_safe(fault, offset_pa):
    # moves.yaml: dwell at 20 mm, 160 mm downstroke, ... the last dwell at 20 mm from ~7.9 s. The offset
    # appears at 3 s (in motion, then at rest at 180 mm: outside the judged zone) and is caught at 20 mm.
    t_f = 3.0
    h = Harness("moves", safety=MOVES_SAFETY).at(t_f, lambda p: p.inject_fault(fault, offset_pa=offset_pa))
    res = h.run()
    assert res["fault_bits"] & F.PRESSURE_IMPLAUSIBLE, res["faults"]
    t = h.t()
    flag = h.col("fault_pressure_implausible")
    i = int(np.argmax(flag > 0))
    sp = h.cfg.safety
    x = h.col("x1_m")
    # judged only at rest inside the zone: the ram had been within the rest band for the validity window
    w = slice(i - sp.plausibility_rest_cycles - sp.plausibility_delay_cycles + 1, i + 1)
    assert t[i] > t_f and np.ptp(x[w]) <= 2 * sp.plausibility_rest_band_m
    assert sp.plausibility_x_min_m <= x[i] <= sp.plausibility_x_max_m
    r = residual(h)
    assert np.all(np.abs(r[i - sp.plausibility_delay_cycles + 1: i + 1]) > sp.plausibility_force_tol_n)
    assert res["first_fault_t_s"] - res["enabled_at_s"] == pytest.approx(t[i], abs=1e-9), res["faults"]
    # valve null + holding valve closed from the latch cycle on; the ram stays
    assert np.all(h.col("u_v")[i:] == 0.0) and np.all(h.col("holding_valve_open")[i:] == 0.0)
    xt = h.col("x1_true_m")
    print(f"\n{fault} {offset_pa / 1e6:+.0f} MPa at t = {t_f} s: PRESSURE_IMPLAUSIBLE at t = {t[i]:.3f} s, x1 "
          f"{x[i] * 1e3:.2f} mm, residual {r[i]:.0f} N (tolerance {sp.plausibility_force_tol_n:.0f} N); drift "
          f"after {np.max(np.abs(xt[i:] - xt[i])) * 1e3:.3f} mm")


def test_an_offset_while_disabled_at_rest_latches_and_enable_is_refused():
    h = Harness("moves", duration_s=1.0, safety=MOVES_SAFETY)
    h.loop.auto_enable = False
    h.plant.inject_fault("p2_offset", offset_pa=1e6)
    h.loop.run(max_cycles=1500)
    assert h.loop.fault_bits & F.PRESSURE_IMPLAUSIBLE, fault_names(h.loop.fault_bits)
    h.loop.enable()
    assert h.loop.enable_cycle < 0 and not h.loop.enabled


@pytest.mark.parametrize("name", ["moves", "mismatch-II", "workpiece"])
def test_no_false_alarm_where_the_balance_holds_or_is_not_judged(name):
    h = Harness(name, safety=MOVES_SAFETY if name == "moves" else None)
    res = h.run()
    assert res["fault_bits"] == 0, res["faults"]
    print(f"\n{name}: no trip; max |A1 p1 - A2 p2 + m g| over the whole run (motion and contact included) "
          f"{np.max(np.abs(residual(h))):.0f} N")


def test_contact_at_rest_is_why_the_zone_exists():
    # the workpiece dwell (2 s at rest, 2.5 mm into the part at 120 mm, ~50 kN): judged there (x_max raised),
    # the contact force would read as a transducer fault; with the shipped zone (x1 <= 100 mm) it is not judged
    # (the ram creeps ~70 um/s into the part there: a wider rest band)
    sp = dataclasses.replace(SafetyParams(), plausibility_x_max_m=0.2, plausibility_rest_band_m=3e-4)
    res = Harness("workpiece", safety=sp).run()
    assert res["fault_bits"] & F.PRESSURE_IMPLAUSIBLE, res["faults"]


def test_a_known_load_is_taken_into_account():
    # a constant 2.5 kN force opposing +x at rest (a counterbalance): declared, no trip; undeclared, a trip
    from presscontrol.config import load_scenario
    from presscontrol.params import StepLoad
    from test_safety_injected import SCEN

    loaded = load_scenario(SCEN / "moves.yaml")
    sc = dataclasses.replace(loaded.scenario, loads=(StepLoad(force_n=2500.0, on_s=0.0),))
    loaded = dataclasses.replace(loaded, scenario=sc)
    res = Harness("moves", duration_s=2.0, loaded=loaded, safety=MOVES_SAFETY).run()
    assert res["fault_bits"] & F.PRESSURE_IMPLAUSIBLE, res["faults"]
    sp = dataclasses.replace(MOVES_SAFETY, plausibility_load_n=2500.0)
    res = Harness("moves", duration_s=2.0, loaded=loaded, safety=sp).run()
    assert res["fault_bits"] == 0, res["faults"]
