"""Physics of the simulated press that can fail: pressure intensification and force balance in steady flow,
holding at u = 0, the relief valve, the end stops, oil volume conservation, the cavitation floor, the spool."""

import dataclasses
import math

import pytest

from presscontrol.params import Deviations, FrictionExtras, PlantParams, PressParams, ReliefParams, ValveParams
from presscontrol.sim.plant import Plant

PRESS = PressParams()


def plant_with(**kw) -> Plant:
    valve = kw.pop("valve", ValveParams())
    relief = kw.pop("relief", ReliefParams())
    dev = kw.pop("deviations", Deviations())
    fr = kw.pop("friction", FrictionExtras())
    pp = PlantParams(valve=valve, relief=relief, deviations=dev, friction=fr, **kw)
    return Plant(PRESS, pp)


def run(p: Plant, u: float, seconds: float, holding_valve_open: bool = True):
    for _ in range(int(round(seconds / p.dt_s))):
        p.step(u, holding_valve_open)


# ---- (b) steady flow: pressure intensification and force balance ------------------------------------
@pytest.mark.parametrize("u", [1.0, 2.0, -1.0, -2.0])
def test_steady_flow_intensification_and_force_balance(u):
    p = plant_with(valve=ValveParams(null_leakage=0.0), deviations=Deviations(coulomb_factor=0.0))
    m = p.model
    p.reset(0.05 if u > 0 else 0.16)
    # the slowest mode is the mean-pressure one, beta Kc / V ~ 10 |u| 1/s: wait it out
    run(p, u, 0.3 + 1.2 / abs(u))
    # steady: velocity constant to a part in 1e4 over 10 ms
    v0 = p.x2_mps
    run(p, u, 0.01)
    assert abs(p.x2_mps - v0) < 1e-4 * abs(v0)
    assert (p.x2_mps > 0) == (u > 0)
    p1, p2, v = p.p1_pa, p.p2_pa, p.x2_mps
    r2 = (m.A1 / m.A2) ** 2
    if u > 0:  # ps - p1 = (A1/A2)^2 (p2 - pt)
        assert m.ps - p1 == pytest.approx(r2 * (p2 - m.pt), rel=2e-3)
    else:  # p1 - pt = (A1/A2)^2 (ps - p2)
        assert p1 - m.pt == pytest.approx(r2 * (m.ps - p2), rel=2e-3)
    # force balance: A1 p1 - A2 p2 - b v + G = 0 (no Coulomb friction, no load)
    resid = m.A1 * p1 - m.A2 * p2 - m.b * v + m.G
    assert abs(resid) < 1e-3 * m.A1 * m.ps
    # and the model's own closed-form steady pressures agree
    q1, q2 = m.steady_pressures(u, v, m.G - m.b * v)
    assert p1 == pytest.approx(q1, abs=2e4) and p2 == pytest.approx(q2, abs=2e4)
    # the flow continuity behind it: Q1 = A1 v, Q2 = A2 v
    f1, f2 = p.net_flows()
    assert f1 == pytest.approx(m.A1 * v, rel=1e-3) and -f2 == pytest.approx(m.A2 * v, rel=1e-3)


def test_downstroke_and_upstroke_pressure_levels():
    # control-law.md: downstroke p1 ~ 4.3, p2 ~ 6.3 MPa; upstroke p1 ~ 8.8, p2 ~ 16.5 MPa at about 31 mm/s
    p = plant_with()
    p.reset(0.1)
    run(p, 1.1, 0.3)
    assert 0.025 < p.x2_mps < 0.037
    assert p.p1_pa == pytest.approx(4.3e6, abs=0.3e6) and p.p2_pa == pytest.approx(6.3e6, abs=0.3e6)
    p.reset(0.15)
    run(p, -1.5, 0.3)
    assert p.p1_pa == pytest.approx(8.8e6, abs=0.3e6) and p.p2_pa == pytest.approx(16.5e6, abs=0.4e6)


# ---- (c) holding against gravity --------------------------------------------------------------------
def test_rest_state_is_at_rest():
    p = plant_with()
    p.reset(0.1)
    m = p.model
    assert m.A1 * p.p1_pa - m.A2 * p.p2_pa + m.G == pytest.approx(0.0, abs=1e-6)
    run(p, p.rest_command_v, 2.0)  # the leakage-compensating command holds it
    assert abs(p.x1_m - 0.1) < 1e-9 and abs(p.x2_mps) < 1e-9


def test_holds_at_null_up_to_leakage():
    p = plant_with()
    p.reset(0.1)
    m = p.model
    kl = p.params.valve.null_leakage
    T = 2.0
    run(p, 0.0, T)
    drift = p.x1_m - 0.1
    # the ram moves only as fast as the leakage can fill a chamber: |v| <= kl (ps - pt) / A2 (both edges)
    v_max = kl * (m.ps - m.pt) / m.A2
    assert abs(drift) <= v_max * T
    assert abs(drift) > 0.05 * v_max * T  # the leakage is there: at null a zero-lapped valve drifts
    # without leakage the ram does not move at all
    q = plant_with(valve=ValveParams(null_leakage=0.0))
    q.reset(0.1)
    run(q, 0.0, T)
    assert abs(q.x1_m - 0.1) < 1e-9


def test_holding_valve_closed_holds_by_trapped_oil():
    # no leakage, valve at null, rod side trapped: the ram does not move
    q = plant_with(valve=ValveParams(null_leakage=0.0))
    q.reset(0.1)
    run(q, 0.0, 2.0, holding_valve_open=False)
    assert abs(q.x1_m - 0.1) < 1e-9
    # the valve commanded open with the rod side trapped: the cap side pressurises (to the relief setting),
    # the trapped oil compresses; the ram moves only by that compression and stops
    p20 = q.p2_pa
    run(q, 1.0, 1.0, holding_valve_open=False)
    m = q.model
    V2 = m.volumes(q.x1_m)[1]
    assert q.p1_pa > 13.9e6 and abs(q.x2_mps) < 1e-5
    assert 0.0 < q.x1_m - 0.1 <= V2 * (q.p2_pa - p20) / m.beta / m.A2 * 1.05
    # with leakage and the valve at null: the cap side creeps to ~ps/2, the trapped rod-side oil compresses
    # until the force balances; the creep is bounded by that compressibility and then stops.
    p = plant_with()
    p.reset(0.1)
    m = p.model
    p20 = p.p2_pa
    # time constant (V1 + (A1/A2)^2 V2) / (2 kl beta) ~ 3.3 s here
    run(p, 0.0, 25.0, holding_valve_open=False)
    x25 = p.x1_m
    run(p, 0.0, 1.0, holding_valve_open=False)
    assert abs(p.x1_m - x25) < 2e-6 and abs(p.x2_mps) < 2e-6     # held: the creep has stopped
    V2 = m.volumes(p.x1_m)[1]
    creep_bound = V2 * (p.p2_pa - p20) / m.beta / m.A2 * 1.05  # volume the compression explains
    assert 0.0 <= p.x1_m - 0.1 <= creep_bound
    assert p.x1_m - 0.1 < 1e-3
    f1, f2 = p.net_flows()
    assert f2 == 0.0  # nothing flows through the closed holding valve


# ---- (d) relief valve ------------------------------------------------------------------------------
def test_relief_caps_cap_pressure_against_the_stop():
    p = plant_with(relief=ReliefParams(pressure_pa=14e6, chamber="cap"))
    p.reset(0.19)
    u = 3.0
    peak = 0.0
    for _ in range(800):
        p.step(u)
        peak = max(peak, p.p1_pa)
    m = p.model
    kr = p.params.relief.flow_gain
    q_in = m.kqv * u * math.sqrt(m.ps - 14e6) + p.params.valve.null_leakage * m.ps
    assert p.x1_m == m.L
    assert 14e6 < peak <= 14e6 + q_in / kr * 1.02
    # without the relief valve the pressure goes on up towards supply
    q = plant_with(relief=ReliefParams(chamber="none"))
    q.reset(0.19)
    run(q, u, 0.8)
    assert q.p1_pa > 19e6


def test_relief_on_rod_side_opens_on_the_upstroke():
    # pressure intensification: p2 ~ 16.5 MPa on the upstroke, so a 14 MPa rod-side relief opens
    p = plant_with(relief=ReliefParams(pressure_pa=14e6, chamber="rod"))
    p.reset(0.15)
    peak = 0.0
    for _ in range(300):
        p.step(-1.5)
        peak = max(peak, p.p2_pa)
    assert peak < 14.6e6
    q = plant_with(relief=ReliefParams(pressure_pa=14e6, chamber="cap"))
    q.reset(0.15)
    run(q, -1.5, 0.3)
    assert q.p2_pa > 16e6


# ---- (e) end stops ---------------------------------------------------------------------------------
@pytest.mark.parametrize("u", [4.0, -4.0])
def test_end_stop_holds_and_pressure_builds(u):
    p = plant_with(relief=ReliefParams(chamber="none"))
    L = p.model.L
    p.reset(0.18 if u > 0 else 0.03)
    lo, hi = 1.0, -1.0
    for _ in range(1500):
        p.step(u)
        lo, hi = min(lo, p.x1_m), max(hi, p.x1_m)
    assert 0.0 <= lo and hi <= L  # no penetration
    assert p.x1_m == (L if u > 0 else 0.0) and p.x2_mps == 0.0
    if u > 0:
        assert p.p1_pa > 19e6  # the pressure side builds to supply against the stop
    else:
        assert p.p2_pa > 19e6
    # and the ram leaves the stop when the command reverses
    run(p, -u, 0.2)
    assert 0.0 < p.x1_m < L


def test_impact_zeroes_velocity():
    p = plant_with()
    p.reset(0.2)
    run(p, 8.0, 0.2)
    assert p.x1_m == p.model.L and p.x2_mps == 0.0


# ---- (f) oil volume conservation -------------------------------------------------------------------
def test_oil_volume_conserved_through_the_flows():
    """Integral of the flows into each chamber = change of chamber volume + compression (V/beta dp)."""
    p = plant_with(relief=ReliefParams(pressure_pa=8e6, chamber="both"))  # relief opens on the way
    m = p.model
    p.reset(0.1)
    dt = p.dt_s
    sub = 10  # evaluate the balance on a fine grid: step the plant at 0.1 ms (its own RK4 sub-step stays)
    fine = Plant(PRESS, dataclasses.replace(p.params, substep_s=2e-5), dt_s=dt / sub)
    fine.reset(0.1)
    q1_int = q2_int = comp1 = comp2 = 0.0
    f_prev = fine.net_flows()
    V_prev = m.volumes(fine.x1_m)
    p_prev = (fine.p1_pa, fine.p2_pa)
    abs_q = 0.0
    for k in range(1500 * sub):
        t = k * fine.dt_s
        u = 1.5 * math.sin(2 * math.pi * 1.0 * t)
        # the flows depend on the spool, which moves within the step: average start/end (trapezoid)
        fine.step(u)
        f = fine.net_flows()
        V = m.volumes(fine.x1_m)
        q1_int += 0.5 * (f[0] + f_prev[0]) * fine.dt_s
        q2_int += 0.5 * (f[1] + f_prev[1]) * fine.dt_s
        abs_q += abs(f[0]) * fine.dt_s
        comp1 += 0.5 * (V[0] + V_prev[0]) / m.beta * (fine.p1_pa - p_prev[0])
        comp2 += 0.5 * (V[1] + V_prev[1]) / m.beta * (fine.p2_pa - p_prev[1])
        f_prev, V_prev, p_prev = f, V, (fine.p1_pa, fine.p2_pa)
    V0 = m.volumes(0.1)
    dV1, dV2 = V[0] - V0[0], V[1] - V0[1]
    assert abs_q > 1e-4  # a real amount of oil moved (over 0.1 L)
    assert abs(q1_int - (dV1 + comp1)) < 2e-4 * abs_q
    assert abs(q2_int - (dV2 + comp2)) < 2e-4 * abs_q


# ---- cavitation floor, spool, commands -------------------------------------------------------------
def test_cavitation_floor():
    # pull the ram down hard with a heavy mass and a big negative load: chamber 1 would go below 0
    p = plant_with(cavitation_pa=0.0, deviations=Deviations(mass_factor=10.0))
    p.reset(0.05)
    lowest = 1e9
    for _ in range(600):
        p.step(8.0 if p.x1_m < 0.15 else -8.0)
        lowest = min(lowest, p.p1_pa, p.p2_pa)
    assert lowest >= 0.0


def test_spool_second_order_step_response():
    p = plant_with(valve=ValveParams(bandwidth_hz=80.0, damping=0.7, null_leakage=0.0))
    p.reset(0.1, 5e6, None)
    p.step(1.0)
    s = [p.spool_v]
    for _ in range(40):
        p.step(1.0)
        s.append(p.spool_v)
    wn, z = 2 * math.pi * 80, 0.7
    wd = wn * math.sqrt(1 - z * z)
    for k, val in enumerate(s, start=1):
        t = k * 1e-3
        exact = 1 - math.exp(-z * wn * t) * (math.cos(wd * t) + z / math.sqrt(1 - z * z) * math.sin(wd * t))
        assert val == pytest.approx(exact, abs=1e-12)


def test_overlap_dead_band_gives_no_flow():
    p = plant_with(valve=ValveParams(overlap_v=0.05, null_leakage=0.0))
    p.reset(0.1)
    p1 = p.p1_pa
    run(p, 0.04, 0.5)
    assert abs(p.x1_m - 0.1) < 1e-9 and p.p1_pa == pytest.approx(p1, abs=1e-6)
    run(p, 0.3, 0.2)
    assert p.x1_m > 0.1 + 1e-4


def test_computation_delay_and_bad_commands():
    pp = PlantParams(valve=ValveParams(null_leakage=0.0))
    p = Plant(PRESS, pp, computation_delay_samples=2)
    p.reset(0.1)
    p.step(1.0)
    assert p.u_applied_v == 0.0
    p.step(2.0)
    assert p.u_applied_v == 0.0
    p.step(3.0)
    assert p.u_applied_v == 1.0
    q = Plant(PRESS, pp)
    q.reset(0.1)
    q.step(float("nan"))
    q.step(50.0)
    assert q.bad_commands == 1 and q.u_applied_v == PRESS.valve_max_v
    assert math.isfinite(q.p1_pa)


def test_stribeck_and_seal_friction_slow_a_creeping_ram():
    base = plant_with(valve=ValveParams(null_leakage=0.0))
    hw = plant_with(valve=ValveParams(null_leakage=0.0),
                    friction=FrictionExtras(stribeck_ratio=1.5, stribeck_velocity_mps=1e-3, seal_coefficient=0.005))
    for p in (base, hw):
        p.reset(0.1)
        run(p, 0.08, 0.5)
    assert 0.0 < hw.x2_mps < base.x2_mps


def test_mass_mismatch_reaches_the_plant():
    p = plant_with(deviations=Deviations(mass_factor=1.3, bulk_modulus_factor=0.7))
    assert p.model.m == pytest.approx(1.3 * PRESS.mass_kg)
    assert p.model.beta == pytest.approx(0.7 * PRESS.bulk_modulus_pa)
    p.reset(0.1)
    assert p.model.A1 * p.p1_pa - p.model.A2 * p.p2_pa + p.model.G == pytest.approx(0.0, abs=1e-6)
