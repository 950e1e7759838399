"""The EDO controller: analytic alpha2-dot, saturation, projection, non-finite inputs, bumpless enable."""

import math

import pytest

from presscontrol.control import make_controller
from presscontrol.control.edo import EDO_PAPER, EdoController, EdoGains
from presscontrol.control.gains import CONTROLLERS, ControlParams
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import PressParams

MODEL = HydraulicModel(PressParams())
ALL = tuple(CONTROLLERS)


def rest_pressures(model, p2=8e6):
    """Chamber pressures that hold the ram at rest without friction: A1 p1 - A2 p2 + G = 0."""
    return (model.A2 * p2 - model.G) / model.A1, p2


def _signals(t):
    """A smooth synthetic motion and a reference that differs from it (so every error term is active)."""
    w = 2.0
    x1 = 0.1 + 0.01 * math.sin(w * t)
    x2 = 0.01 * w * math.cos(w * t)
    a2 = -0.01 * w * w * math.sin(w * t)
    e = 2e-4 * math.sin(3.0 * t + 0.3)
    ed, edd, eddd = 6e-4 * math.cos(3.0 * t + 0.3), -1.8e-3 * math.sin(3.0 * t + 0.3), -5.4e-3 * math.cos(3.0 * t + 0.3)
    x1d, v1d = x1 + e, x2 + ed
    a1d = a2 + edd
    j1d = -0.01 * w ** 3 * math.cos(w * t) + eddd
    return x1, x2, a2, x1d, v1d, a1d, j1d


@pytest.mark.parametrize("gains", [EdoGains(), EdoGains(phi_mps=0.005, lam_i_ps2=1e4)], ids=["tuned", "thin-layer"])
def test_alpha2_dot_is_the_time_derivative_of_alpha2(gains):
    """Along a motion that obeys the model (x2' equals the model acceleration of the measured pressures and
    the estimates), the analytic alpha2-dot equals the finite difference of alpha2, including the adaptation
    rates, the integral state, the boundary layer and the friction compensation at the desired velocity."""
    c = EdoController(MODEL, gains)
    dt = 1e-5
    x1, x2, a2, x1d, v1d, a1d, j1d = _signals(0.0)
    p2 = 8e6
    p1 = (MODEL.A2 * p2 - MODEL.G) / MODEL.A1
    c.reset(x1, x2, p1, p2, x1d, v1d, a1d, j1d)
    c.x2h = x2 - 1e-4  # an observer error, so that d_hat and b_hat move
    c.dh = 300.0
    alpha, dalpha = [], []
    n = 3000
    for k in range(n):
        t = k * dt
        x1, x2, a2, x1d, v1d, a1d, j1d = _signals(t)
        p2 = 8e6 + 1e5 * math.sin(5.0 * t)
        # p1 such that the model acceleration from the measurement equals the true one: x2' = a2_hat
        rhs = MODEL.m * a2 - MODEL.G + MODEL.Fc * math.tanh(x2 / MODEL.vs) + c.bh * x2 + c.dh
        p1 = (rhs + MODEL.A2 * p2) / MODEL.A1
        c.update(x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt)
        alpha.append(c.diag[c.diag_names.index("alpha2_n")])
        dalpha.append(c.diag[c.diag_names.index("alpha2_dot_nps")])
    scale = max(abs(v) for v in dalpha)
    assert scale > 100.0  # the test exercises something
    worst = max(abs((alpha[k + 1] - alpha[k - 1]) / (2 * dt) - dalpha[k]) for k in range(1, n - 1))
    assert worst < 2e-3 * scale


def test_saturation_and_flags():
    c = EdoController(MODEL)
    p1, p2 = rest_pressures(MODEL)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    u = c.update(0.1, 0.0, p1, p2, 0.2, 0.0, 0.0, 0.0, 1e-3)  # 100 mm behind: full command down
    assert u == MODEL.u_max and c.diag[c.diag_names.index("sat")] == 1.0
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    u = c.update(0.1, 0.0, p1, p2, 0.0, 0.0, 0.0, 0.0, 1e-3)
    assert u == -MODEL.u_max and c.diag[c.diag_names.index("sat")] == -1.0
    c.update(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, 1e-3)


@pytest.mark.parametrize("name", ALL)
def test_every_controller_saturates(name):
    c = make_controller(name, MODEL, ControlParams())
    p1, p2 = rest_pressures(MODEL)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    for _ in range(50):  # far behind a reference that also demands a large jerk
        u = c.update(0.1, 0.0, p1, p2, 0.2, 0.0, 0.0, 1e6, 1e-3)
        assert -MODEL.u_max <= u <= MODEL.u_max
    assert u == MODEL.u_max


def test_projection_bounds_hold():
    g = EdoGains(d_min_n=-3000.0, d_max_n=2500.0, b_min_nspm=9.999e4, b_max_nspm=1.0001e5)
    c = EdoController(MODEL, g)
    p1, p2 = rest_pressures(MODEL)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    i_b, i_d = c.diag_names.index("b_hat_nspm"), c.diag_names.index("d_hat_n")
    seen_d, seen_b = set(), set()
    # the measured velocity disagrees wildly with the pressures, first one way then the other
    for k in range(6000):
        sign = 1.0 if (k // 1500) % 2 == 0 else -1.0
        x2 = 0.05 * sign
        c.update(0.1, x2, p1 + sign * 2e6, p2, 0.1, 0.0, 0.0, 0.0, 1e-3)
        b, d = c.diag[i_b], c.diag[i_d]
        assert g.b_min_nspm <= b <= g.b_max_nspm
        assert g.d_min_n <= d <= g.d_max_n
        seen_d.add(d if d in (g.d_min_n, g.d_max_n) else None)
        seen_b.add(b if b in (g.b_min_nspm, g.b_max_nspm) else None)
    assert {g.d_min_n, g.d_max_n} <= seen_d  # both bounds were reached (and held)
    assert seen_b - {None}  # b_hat reached a bound too


BAD = (math.nan, math.inf, -math.inf)
ARGS = ("x1", "x2", "p1", "p2", "x1d", "v1d", "a1d", "j1d", "dt")


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("which", range(9), ids=ARGS)
def test_non_finite_input_gives_zero_and_a_fault(name, which):
    c = make_controller(name, MODEL, ControlParams())
    p1, p2 = rest_pressures(MODEL)
    good = [0.1, 0.001, p1, p2, 0.1002, 0.01, 0.0, 0.0, 1e-3]
    c.reset(*good[:8])
    u0 = c.update(*good)
    assert math.isfinite(u0)
    fault = c.diag_names.index("input_fault")
    for bad in BAD:
        args = list(good)
        args[which] = bad
        u = c.update(*args)
        assert u == 0.0
        assert c.diag[fault] == 1.0
        # a non-finite input does not poison the states: the next good sample is finite and clean
        u = c.update(*good)
        assert math.isfinite(u) and c.diag[fault] == 0.0
        assert all(math.isfinite(v) for v in c.diag)


@pytest.mark.parametrize("name", ALL)
def test_dt_zero_or_negative_is_a_fault(name):
    c = make_controller(name, MODEL, ControlParams())
    p1, p2 = rest_pressures(MODEL)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    for dt in (0.0, -1e-3):
        assert c.update(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, dt) == 0.0
        assert c.diag[c.diag_names.index("input_fault")] == 1.0


@pytest.mark.parametrize("name", ALL)
def test_reset_with_non_finite_measurement_keeps_states_finite(name):
    c = make_controller(name, MODEL, ControlParams())
    p1, p2 = rest_pressures(MODEL)
    c.reset(math.nan, math.inf, p1, -math.inf, 0.1, 0.0, 0.0, 0.0)
    assert c.diag[c.diag_names.index("input_fault")] == 1.0
    u = c.update(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, 1e-3)
    assert math.isfinite(u)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("p2", [3e6, 8e6, 15e6])
def test_enable_at_rest_is_bumpless(name, p2):
    """At rest with the reference at the measured position, the first commands stay within 0.05 V of the
    valve's null (where it was before enable)."""
    c = make_controller(name, MODEL, ControlParams())
    p1, p2 = rest_pressures(MODEL, p2)
    # friction-held rest: a force imbalance that friction carries (a few hundred N)
    p1 += 300.0 / MODEL.A1
    c.reset(0.08, 0.0, p1, p2, 0.08, 0.0, 0.0, 0.0)
    for _ in range(3):
        u = c.update(0.08, 0.0, p1, p2, 0.08, 0.0, 0.0, 0.0, 1e-3)
        assert abs(u) < 0.05


def test_valve_branch_follows_the_numerator_sign():
    """u = numerator / (kqv f2) with f2 of the branch that the numerator's sign selects (g3/g4 of eq 7 with
    floored arguments), the same f2 as the shared model's (the paper's law: no flow estimate, no leakage term)."""
    c = EdoController(MODEL, EdoGains(lam_i_ps2=0.0, flow_window_s=None))
    names = c.diag_names
    p1, p2 = 2e6, (MODEL.A1 * 2e6 + MODEL.G) / MODEL.A2
    for x1d in (0.1 + 2e-6, 0.1 - 2e-6):
        c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
        u = c.update(0.1, 0.0, p1, p2, x1d, 0.0, 0.0, 0.0, 1e-3)
        d = dict(zip(names, c.diag))
        num = d["alpha2_dot_nps"] - c.c3 * d["z2_n"] - c.k31 * d["s_mps"] / (c.k2 * c.m)
        f2 = MODEL.f2(0.1, p1, p2, num >= 0.0, c.dp_floor)
        f2_other = MODEL.f2(0.1, p1, p2, num < 0.0, c.dp_floor)
        assert u == pytest.approx(num / (MODEL.kqv * f2), rel=1e-12)
        assert abs(u - num / (MODEL.kqv * f2_other)) > 1e-3 * abs(u)
        assert (u > 0.0) == (x1d > 0.1)


def test_dp_floor_keeps_f2_positive():
    c = EdoController(MODEL)
    # chamber 1 at supply pressure, chamber 2 at tank: the 'down' branch has zero pressure drops
    c.reset(0.1, 0.0, MODEL.ps, 0.0, 0.1, 0.0, 0.0, 0.0)
    u = c.update(0.1, 0.0, MODEL.ps, 0.0, 0.1, 0.0, 0.0, 1e8, 1e-3)  # a demand that selects that branch
    assert u == MODEL.u_max
    assert all(math.isfinite(v) for v in c.diag)


def test_paper_gain_set_is_table_2():
    c = make_controller("edo_paper", MODEL, ControlParams())
    assert (c.w1, c.k12, c.k11, c.k2, c.k31, c.lam, c.c1, c.c2, c.c3, c.b0) == (6000.0, 8.0, 5e5, 100.0, 1.0, 60.0, 20.0, 10.0, 150.0, 1e5)
    assert c.phi == 0.0 and c.lam_i == 0.0
    assert EDO_PAPER.observer_bandwidth_radps is None


def test_tuned_observer_gains_follow_the_bandwidth():
    c = make_controller("edo", MODEL, ControlParams())
    assert c.w1 == pytest.approx(2 * 175.0 * 200.0)
    assert c.k12 == pytest.approx(175.0 ** 2 * 200.0 ** 2)


def test_velocity_observer_is_declared_and_off_by_default():
    assert EdoGains().velocity_observer_radps is None
    assert make_controller("edo", MODEL, ControlParams()).wv == 0.0


@pytest.mark.parametrize("wv", [600.0, 1000.0])
def test_velocity_observer_has_no_filter_lag_on_a_model_consistent_motion(wv):
    """With pressures that explain the motion (the model acceleration is the true one), the model-based
    velocity estimate follows a jerk-limited acceleration from the quantised position without the ~2.7 ms
    lag of the Butterworth estimate (2.7 mm/s at 1 m/s^2); at rest it stays at rest."""
    from presscontrol.control.estimators import VelocityEstimator

    c = EdoController(MODEL, EdoGains(velocity_observer_radps=wv))
    est = VelocityEstimator(100.0)
    dt = 1e-3
    p2 = 8e6
    x, v, a = 0.05, 0.0, 0.0
    c.reset(x, 0.0, (MODEL.A2 * p2 - MODEL.G) / MODEL.A1, p2, x, 0.0, 0.0, 0.0)
    est.reset(x)
    worst_obs = worst_filt = 0.0
    for k in range(400):
        j = 20.0 if k < 50 else 0.0  # 0 -> 1 m/s^2 in 50 ms, then constant acceleration
        xm = round(x * 1e6) / 1e6
        rhs = MODEL.m * a - MODEL.G + MODEL.Fc * math.tanh(v / MODEL.vs) + c.bh * v + c.dh
        p1 = (rhs + MODEL.A2 * p2) / MODEL.A1
        c.update(xm, 0.0, p1, p2, x, v, a, j, dt)  # the x2 argument is ignored with the observer on
        vf = est.update(xm, dt)
        if k > 30:
            worst_obs = max(worst_obs, abs(c.vv - (v + a * dt + 0.5 * j * dt * dt)))
            worst_filt = max(worst_filt, abs(vf - v))
        x += v * dt + 0.5 * a * dt * dt + j * dt ** 3 / 6.0
        v += a * dt + 0.5 * j * dt * dt
        a += j * dt
    assert worst_filt > 2e-3
    assert worst_obs < 0.25 * worst_filt and worst_obs < 6e-4, (worst_obs, worst_filt)


def _flow_plant_run(est, model, ka, kb, kl, seconds=3.0, u_of_t=None):
    """Integrate eqs (1)-(5) (with per-edge gains and laminar null leakage) under a command, no valve lag,
    feeding the estimator 1 ms samples with 1 um position quantisation."""
    x1, x2, p1, p2 = 0.1, 0.0, 4e6, 8e6
    h, n_sub = 1e-4, 10
    u = 0.0
    mid = model.ps + model.pt
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        u = u_of_t(t)
        for _ in range(n_sub):
            q1 = kl * (mid - 2.0 * p1)
            q2 = kl * (mid - 2.0 * p2)
            dx, a, dp1, dp2 = model.derivative(x1, x2, p1, p2, u, 0.0, q1_extra=q1, q2_extra=q2, gain_a=ka, gain_b=kb)
            x1, x2, p1, p2 = x1 + h * dx, x2 + h * a, p1 + h * dp1, p2 + h * dp2
        est.update(round(x1 * 1e6) / 1e6, p1, p2, u, 1e-3)
    return x1


@pytest.mark.parametrize("ka, kb, leak", [(1.3, 0.8, 2.0), (0.65, 1.45, 0.0), (1.0, 1.0, 1.0)])
def test_flow_estimator_learns_each_edge_pair_and_the_leakage(ka, kb, leak):
    """Moving back and forth, the estimate converges to each chamber's flow-gain factor (the pressure
    equations, not the tracking error, drive it) and stays inside the declared spread."""
    from presscontrol.control.estimators import FlowEstimator

    model = HydraulicModel(PressParams(valve_bandwidth_hz=2000.0))
    kl = leak * model.null_leakage
    est = FlowEstimator(model, 0.5, 0.6, 1.5, 3.0 * model.null_leakage)
    est.reset(0.1, 4e6, 8e6, 0.0, model.null_leakage)
    _flow_plant_run(est, model, ka, kb, kl, 3.0, lambda t: 0.8 * math.sin(2 * math.pi * 0.5 * t))
    assert est.ka == pytest.approx(ka, abs=0.03) and est.kb == pytest.approx(kb, abs=0.03)
    assert 0.0 <= est.ca <= 3.0 * model.null_leakage


def test_flow_estimator_holds_at_rest_and_respects_the_projection():
    from presscontrol.control.estimators import FlowEstimator

    model = HydraulicModel(PressParams(valve_bandwidth_hz=2000.0))
    est = FlowEstimator(model, 0.5, 0.6, 1.5, 3.0 * model.null_leakage)
    est.reset(0.1, 4e6, 8e6)
    # a valve twice as strong as the model: the estimate stops at the spread's upper bound
    _flow_plant_run(est, model, 2.0, 2.0, model.null_leakage, 2.0, lambda t: 0.6 * math.sin(2 * math.pi * 0.5 * t))
    assert est.ka == 1.5 and est.kb == 1.5
    # learnt, then at rest (a null command): nothing to learn from, the estimate is held
    est.reset(0.1, 4e6, 8e6)
    _flow_plant_run(est, model, 1.3, 1.3, model.null_leakage, 2.0, lambda t: 0.6 * math.sin(2 * math.pi * 0.5 * t))
    ka = est.ka
    _flow_plant_run(est, model, 1.3, 1.3, model.null_leakage, 1.0, lambda t: 0.0)
    assert est.ka == pytest.approx(ka, abs=0.02)
