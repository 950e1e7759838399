"""The force-capable controllers: the position law untouched without limits, the min/max selection, the EDO's
force loop is its inner loop (33) with alpha2 := Fd, the PI loop's feed-forward, conditional integration."""

import math

import pytest

from presscontrol.control import make_controller
from presscontrol.control.force import (
    MODE_FORCE,
    MODE_POSITION,
    SEL_FMAX,
    SEL_FMIN,
    SEL_FORCE,
    SEL_LIMIT,
    SEL_POSITION,
    EdoForceController,
    ForceParams,
    make_force_controller,
)
from presscontrol.control.gains import ControlParams
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import PressParams

MODEL = HydraulicModel(PressParams())
CP = ControlParams()


def _signals(k):
    t = k * 1e-3
    x1 = 0.1 + 0.01 * math.sin(2.0 * t)
    x2 = 0.02 * math.cos(2.0 * t)
    p2 = 6e6 + 1e5 * math.sin(3.0 * t)
    p1 = (MODEL.A2 * p2 - MODEL.G + 2000.0 * math.sin(5.0 * t)) / MODEL.A1
    return x1, x2, p1, p2, x1 + 1e-4 * math.sin(4 * t), x2, 0.0, 0.0, 1e-3


@pytest.mark.parametrize("name", ["edo", "edo_paper", "pid", "pid_ff"])
def test_without_limits_the_position_law_is_untouched(name):
    a = make_controller(name, MODEL, CP)
    b = make_force_controller(name, MODEL, CP)
    if isinstance(b, EdoForceController):  # the force range of the press (the EDO's own bounds already are)
        assert b.dmax >= a.dmax and b.dmin <= a.dmin and b.dmax >= MODEL.ps * MODEL.A1
    s = _signals(0)
    a.reset(*s[:8])
    b.reset(*s[:8])
    for k in range(2000):
        s = _signals(k)
        assert b.update(*s) == a.update(*s)
        assert b.sel == SEL_POSITION
    for n, v in zip(a.diag_names, a.diag):
        assert b.diag[b.diag_names.index(n)] == v


def test_the_edo_force_loop_is_its_inner_loop_with_alpha2_the_force_command():
    c = make_force_controller("edo", MODEL, CP)
    c.fki = 0.0  # the paper's loop alone
    x1, x2, p1, p2 = 0.12, 0.003, 9e6, 1e6
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    c.set_force(MODE_FORCE, 4e4, 1e5)
    u = c.update(x1, x2, p1, p2, x1, x2, 0.0, 0.0, 1e-3)
    F = MODEL.hydraulic_force_n(p1, p2)
    num = MODEL.f1(x1) * x2 + 1e5 - c.c3 * (F - 4e4)
    expect = num / (MODEL.kqv * MODEL.f2(x1, p1, p2, num >= 0.0, CP.dp_floor_pa))
    assert u == pytest.approx(min(expect, MODEL.u_max)) and c.sel == SEL_FORCE
    assert c.diag[c.diag_names.index("force_cmd_n")] == 4e4 and c.diag[c.diag_names.index("force_n")] == F


@pytest.mark.parametrize("name", ["edo", "pid_ff"])
def test_force_limits_are_min_max_selections(name):
    c = make_force_controller(name, MODEL, CP)
    x1, x2, p2 = 0.12, 0.005, 1e6
    p1 = (3e4 + MODEL.A2 * p2) / MODEL.A1  # F = 30 kN
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    ref = (x1 + 2e-3, x2, 0.0, 0.0)  # the position law wants to push on
    c.set_force(MODE_POSITION, fmax=math.inf)
    u_free = c.update(x1, x2, p1, p2, *ref, 1e-3)
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    c.set_force(MODE_POSITION, fmax=3.01e4)
    u_lim = c.update(x1, x2, p1, p2, *ref, 1e-3)
    assert c.sel == SEL_FMAX and u_lim < u_free
    # pulling: the fmin loop raises a command that would pull harder than allowed
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    c.set_force(MODE_POSITION, fmin=2.99e4)
    u = c.update(x1, x2, p1, p2, x1 - 5e-3, -0.01, 0.0, 0.0, 1e-3)
    assert c.sel == SEL_FMIN and u > -c.u_max
    # force mode with the limit: the position law (following its reference) caps the force loop
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    c.set_limits(True)
    c.set_force(MODE_FORCE, 6e4, 0.0)
    c.update(x1, x2, p1, p2, x1, 0.0, 0.0, 0.0, 1e-3)
    assert c.sel == SEL_LIMIT
    c.set_limits(False)
    c.update(x1, x2, p1, p2, x1, 0.0, 0.0, 0.0, 1e-3)
    assert c.sel == SEL_FORCE


def test_the_position_integral_does_not_wind_while_a_limit_commands():
    c = make_force_controller("edo", MODEL, CP)
    x1, x2, p2 = 0.12, 0.0, 1e6
    p1 = (2e4 + MODEL.A2 * p2) / MODEL.A1
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    c.set_force(MODE_POSITION, fmax=2e4)
    iz0 = c.iz
    for k in range(500):
        c.update(x1, x2, p1, p2, x1 + 1e-5 * k, 0.01, 0.0, 0.0, 1e-3)  # the reference runs away
    assert c.sel == SEL_FMAX and c.iz == iz0
    assert c.fiz != 0.0  # the force loop's own integral moved instead


def test_pi_force_loop_gains_from_the_model():
    c = make_force_controller("pid_ff", MODEL, CP)
    fp = ForceParams()
    x = 0.5 * MODEL.L
    p1 = (fp.pi_design_force_n + MODEL.A2 * 1e6) / MODEL.A1
    kf = MODEL.kqv * MODEL.f2(x, p1, 1e6, True, CP.dp_floor_pa)
    assert c.fpi.kp == pytest.approx(fp.pi_bandwidth_radps / kf)
    assert c.fpi.ki == pytest.approx(fp.pi_integral_ratio * fp.pi_bandwidth_radps * c.fpi.kp)
    # at the working point with no error and no motion, the command is the integral alone
    c.fpi.ui = 0.1
    assert c.fpi.u(x, 0.0, p1, 1e6, 5e4, 5e4, 0.0) == pytest.approx(0.1)
    # saturated and pushing further: no integration
    c.fpi.integrate(4e4, 5e4, 1e-3, c.u_max, c.u_max)
    assert c.fpi.ui == 0.1


def test_non_finite_input_still_returns_zero():
    c = make_force_controller("edo", MODEL, CP)
    c.reset(0.1, 0.0, 5e6, 6e6, 0.1, 0.0, 0.0, 0.0)
    c.set_force(MODE_FORCE, 3e4, 0.0)
    assert c.update(0.1, 0.0, math.nan, 6e6, 0.1, 0.0, 0.0, 0.0, 1e-3) == 0.0
    assert c.diag[-1] == 1.0
