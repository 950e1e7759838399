"""The plant's fixed-step RK4 against scipy's Radau (rtol 1e-10) on a command sequence with velocity
reversals, sample by sample with the command held (ZOH): position within 1e-8 m, pressures within 10 Pa."""

import dataclasses

import pytest

from presscontrol.params import FrictionExtras, PlantParams, PressParams, ValveParams
from presscontrol.sim import verify
from presscontrol.sim.plant import Plant, expm2

pytest.importorskip("scipy")


def _plant(pp: PlantParams, x0=0.1):
    p = Plant(PressParams(), pp)
    p.reset(x0)
    return p


@pytest.mark.parametrize("case", ["nominal", "hardware"])
def test_rk4_matches_radau(case):
    if case == "nominal":
        pp = PlantParams()  # default sub-step, 80 Hz valve, null leakage, cap relief
        n = 1000
    else:  # Stribeck + seal friction, overlap, unequal edges, 60 Hz valve, plant mismatch
        pp = PlantParams(valve=ValveParams(bandwidth_hz=60.0, overlap_v=0.05, gain_a_factor=1.1, gain_b_factor=0.9),
                         friction=FrictionExtras(stribeck_ratio=1.5, stribeck_velocity_mps=1e-3, seal_coefficient=0.005))
        pp = dataclasses.replace(pp, deviations=dataclasses.replace(pp.deviations, mass_factor=1.3, bulk_modulus_factor=0.7))
        n = 700
    u = verify.reversal_command(n)
    rk = verify.rk4_states(_plant(pp), u)
    ref = verify.radau_states(_plant(pp), u)
    # the sequence really reverses the ram
    assert ref[:, 2].min() < -5e-3 and ref[:, 2].max() > 5e-3
    err = verify.compare(rk, ref)
    assert err["x1_m"] < 1e-8, err
    assert err["p_pa"] < 10.0, err
    assert err["spool_v"] < 1e-9, err  # the spool is solved exactly


def test_expm2_against_closed_form():
    # exp([[0, 1], [-w^2, -2 z w]] t) for the underdamped case, closed form
    import math

    w, z, t = 2 * math.pi * 80, 0.7, 1e-4
    wd = w * math.sqrt(1 - z * z)
    e = math.exp(-z * w * t)
    c, s = math.cos(wd * t), math.sin(wd * t)
    exact = (e * (c + z * w / wd * s), e * s / wd, -e * w * w / wd * s, e * (c - z * w / wd * s))
    got = expm2(0.0, 1.0, -w * w, -2 * z * w, t)
    for a, b in zip(got, exact):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15)


def test_events_are_integrated_with_finer_sub_steps():
    """+-2 V steps: every switch takes the spool through 0 V (a kink of the flow law) and reverses the ram
    quickly through the steep friction region. Those samples are integrated again EVENT_REFINE times finer,
    which keeps the error within the floor at the default 200 us; without it the same sequence misses it."""
    u = verify.step_command(330)  # +2 V 0.15 s, -2 V 0.15 s, +2 V: two switches
    pp = PlantParams()
    ref = verify.radau_states(_plant(pp), u)
    assert ref[:, 2].min() < -0.03 and ref[:, 2].max() > 0.05  # the ram really reverses, fast
    p = _plant(pp)
    err = verify.compare(verify.rk4_states(p, u), ref)
    assert err["x1_m"] < 1e-8 and err["p_pa"] < 10.0, err
    # only a few samples around each switch are refined (the cost stays that of the plain step elsewhere)
    assert 2 <= p.refined_samples <= 20
    coarse = _plant(pp)
    coarse._refine = 1  # the same plant without the event refinement
    err1 = verify.compare(verify.rk4_states(coarse, u), ref)
    assert err1["p_pa"] > 3.0 * err["p_pa"], (err1, err)


def test_no_refinement_on_a_slow_reversal_or_at_rest():
    p = _plant(PlantParams())
    for _ in range(300):  # at rest: the null-leakage command holds the ram
        p.step(p.rest_command_v)
    assert p.refined_samples == 0
    # trajectory I's reversal: 0.016 m/s^2, i.e. 16 um/s per sample, integrates accurately without it
    assert not p._friction_event(-1e-5, 6e-6)
    assert p._friction_event(-18e-3, 1e-3) and p._friction_event(-18e-3, -4e-5)
