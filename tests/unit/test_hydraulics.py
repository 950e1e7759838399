"""The hydraulic model of eqs (1)-(7): volumes, orifice law, flows in both valve-sign branches, derivative
terms, the controllers' g3/g4/f1/f2, and the facts in control-law.md section 1."""

import math

import pytest

from presscontrol.hydraulics import HydraulicModel, orifice
from presscontrol.params import Deviations, PressParams

P = PressParams()
M = HydraulicModel(P)


def test_volumes_eq3():
    assert M.volumes(0.0) == pytest.approx((P.dead_volume_cap_m3, P.dead_volume_rod_m3 + P.area_rod_m2 * P.stroke_m))
    assert M.volumes(P.stroke_m) == pytest.approx((P.dead_volume_cap_m3 + P.area_cap_m2 * P.stroke_m, P.dead_volume_rod_m3))


def test_orifice_is_odd_continuous_with_laminar_region():
    dl = 1e5
    il = 1 / math.sqrt(dl)
    assert orifice(4e6, dl, il) == pytest.approx(2000.0)
    assert orifice(-4e6, dl, il) == pytest.approx(-2000.0)
    assert orifice(dl, dl, il) == pytest.approx(math.sqrt(dl))
    assert orifice(dl * (1 - 1e-9), dl, il) == pytest.approx(math.sqrt(dl), rel=1e-8)  # continuous at dp_lin
    assert orifice(0.5 * dl, dl, il) == pytest.approx(0.5 * math.sqrt(dl))  # linear below
    assert orifice(0.0, dl, il) == 0.0


def test_flows_both_branches():
    q1, q2 = M.flows(2.0, 5e6, 6e6)
    assert q1 == pytest.approx(P.flow_gain * 2.0 * math.sqrt(P.supply_pressure_pa - 5e6))
    assert q2 == pytest.approx(P.flow_gain * 2.0 * math.sqrt(6e6))
    q1, q2 = M.flows(-2.0, 9e6, 16e6)
    assert q1 == pytest.approx(-P.flow_gain * 2.0 * math.sqrt(9e6))
    assert q2 == pytest.approx(-P.flow_gain * 2.0 * math.sqrt(P.supply_pressure_pa - 16e6))
    assert M.flows(0.0, 9e6, 16e6) == (0.0, 0.0)
    assert M.flows(1.0, 5e6, 6e6, gain_b=0.0)[1] == 0.0


def test_derivative_terms():
    x1, x2, p1, p2, u, d = 0.1, 0.02, 5e6, 6e6, 1.0, 300.0
    dx1, a, dp1, dp2 = M.derivative(x1, x2, p1, p2, u, d)
    V1, V2 = M.volumes(x1)
    q1, q2 = M.flows(u, p1, p2)
    assert dx1 == x2
    assert a == pytest.approx((P.area_cap_m2 * p1 - P.area_rod_m2 * p2 - M.b * x2 - M.Fc * math.tanh(x2 / M.vs) + M.G - d) / M.m)
    assert dp1 == pytest.approx(M.beta / V1 * (q1 - P.area_cap_m2 * x2))
    assert dp2 == pytest.approx(M.beta / V2 * (P.area_rod_m2 * x2 - q2))
    # extra flows and a friction magnitude enter where they should
    _, a2, dp1b, dp2b = M.derivative(x1, x2, p1, p2, u, d, friction_n=0.0, q1_extra=1e-6, q2_extra=-1e-6)
    assert a2 - a == pytest.approx(M.Fc * math.tanh(x2 / M.vs) / M.m)
    assert dp1b - dp1 == pytest.approx(M.beta / V1 * 1e-6)
    assert dp2b - dp2 == pytest.approx(-M.beta / V2 * 1e-6)


def test_with_factors():
    m = HydraulicModel.with_factors(P, Deviations(mass_factor=1.3, damping_factor=0.75, bulk_modulus_factor=0.7, coulomb_factor=1.25))
    assert (m.m, m.b, m.beta, m.Fc) == pytest.approx((1.3 * P.mass_kg, 0.75 * P.viscous_damping_nspm, 0.7 * P.bulk_modulus_pa, 1.25 * P.coulomb_friction_n))
    assert m.G == pytest.approx(m.m * P.gravity_mps2)


def test_g3_g4_floor_and_f2_positive():
    floor = 1e5
    assert M.g3(True, 19.99e6, floor) == pytest.approx(math.sqrt(floor))
    assert M.g4(False, 20.5e6, floor) == pytest.approx(math.sqrt(floor))
    assert M.g3(True, 5e6, floor) == pytest.approx(math.sqrt(15e6))
    assert M.f2(0.1, 25e6, -1e6, True, floor) > 0.0
    V1, V2 = M.volumes(0.1)
    assert M.f1(0.1) == pytest.approx(P.area_cap_m2 ** 2 * M.beta / V1 + P.area_rod_m2 ** 2 * M.beta / V2)


def test_natural_frequency_facts():
    # control-law.md: beta 1.2e9 -> 89 Hz at 0.12 m, 98 Hz at 0.06 m, 127 Hz at 0 m
    for x, f in ((0.12, 89), (0.06, 98), (0.0, 127)):
        assert M.natural_frequency(x) / (2 * math.pi) == pytest.approx(f, abs=1.5)


def test_steady_pressures_obey_intensification():
    r2 = (P.area_cap_m2 / P.area_rod_m2) ** 2
    p1, p2 = M.steady_pressures(1.0, 0.03, M.G - M.b * 0.03)
    assert M.ps - p1 == pytest.approx(r2 * p2)
    assert P.area_cap_m2 * p1 - P.area_rod_m2 * p2 + M.G - M.b * 0.03 == pytest.approx(0.0, abs=1e-6)
    p1, p2 = M.steady_pressures(-1.0, -0.03, M.G + M.b * 0.03)
    assert p1 == pytest.approx(r2 * (M.ps - p2))
