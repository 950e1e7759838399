"""PID (39)/(40) and PID + velocity feed-forward: sign, anti-windup, integral limit, bumpless enable,
non-finite inputs, the model's velocity gains, and the following error of (39) on a synthetic loop."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from presscontrol.control.pid import PID_39, PID_40, PID_FF, PID_SETS, PidController, PidGains, model_velocity_gains
from presscontrol.errors import ConfigError
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import PressParams, from_mapping

MODEL = HydraulicModel(PressParams())
DT = 1e-3
REST = (5e6, 8e6)


def names(c):
    return dict(zip(c.diag_names, c.diag))


def test_named_sets_are_the_papers_gains():
    assert (PID_SETS["pid"].kp_v_per_m, PID_SETS["pid"].ki_v_per_m_s, PID_SETS["pid"].kd_v_s_per_m) == (2300.0, 100.0, 10.0)
    assert (PID_SETS["pid_e"].kp_v_per_m, PID_SETS["pid_e"].ki_v_per_m_s, PID_SETS["pid_e"].kd_v_s_per_m) == (1800.0, 300.0, 10.0)
    assert not PID_39.feedforward and not PID_40.feedforward and PID_FF.feedforward
    assert dataclasses.replace(PID_FF, feedforward=False) == PID_39


def test_gains_load_from_yaml_mapping():
    g = from_mapping(PidGains, {"kp_v_per_m": 1000, "feedforward": True, "kv_extend_mps_per_v": 0.03})
    assert g.kp_v_per_m == 1000.0 and g.feedforward and g.kv_extend_mps_per_v == 0.03
    with pytest.raises(ConfigError):
        from_mapping(PidGains, {"feedforward": "yes"})
    with pytest.raises(ConfigError):
        from_mapping(PidGains, {"kv_retract_mps_per_v": 0.0})


def test_model_velocity_gains_per_direction():
    """Kv = kqv sqrt(dp)/A: about 0.028 m/s/V extending and 0.021 retracting (pressure intensification)."""
    kv_ext, kv_ret = model_velocity_gains(MODEL, 0.0314)
    assert kv_ext == pytest.approx(0.028, rel=0.05)
    assert kv_ret == pytest.approx(0.021, rel=0.05)
    # consistent with the model's own steady flow: at u = v/Kv the valve passes exactly A1 v
    v = 0.0314
    p1, p2 = MODEL.steady_pressures(1.0, v, MODEL.G - MODEL.b * v - MODEL.friction(v))
    q1, _ = MODEL.flows(v / kv_ext, p1, p2)
    assert q1 == pytest.approx(MODEL.A1 * v, rel=1e-9)


def test_feedforward_is_v_over_kv_per_direction():
    c = PidController(MODEL, dataclasses.replace(PID_FF, kv_extend_mps_per_v=0.025, kv_retract_mps_per_v=0.02))
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    c.update(0.1, 0.03, *REST, 0.1, 0.03, 0.0, 0.0, DT)
    assert names(c)["u_ff_v"] == pytest.approx(0.03 / 0.025)
    c.update(0.1, -0.03, *REST, 0.1, -0.03, 0.0, 0.0, DT)
    assert names(c)["u_ff_v"] == pytest.approx(-0.03 / 0.02)
    off = PidController(MODEL, PID_39)
    off.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    off.update(0.1, 0.03, *REST, 0.1, 0.03, 0.0, 0.0, DT)
    assert names(off)["u_ff_v"] == 0.0


@pytest.mark.parametrize("gains", [PID_39, PID_40, PID_FF], ids=["pid", "pid_e", "pid_ff"])
def test_positive_error_gives_positive_command_which_moves_plus_x(gains):
    c = PidController(MODEL, gains)
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    u = c.update(0.1, 0.0, *REST, 0.1 + 1e-3, 0.0, 0.0, 0.0, DT)  # reference below the ram (+x)
    assert u > 0.0
    # u > 0 feeds the cap side: p1 rises, the ram accelerates in +x
    _, a, dp1, dp2 = MODEL.derivative(0.1, 0.0, *REST, u, 0.0)
    assert dp1 > 0.0 and dp2 < 0.0
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    assert c.update(0.1, 0.0, *REST, 0.1 - 1e-3, 0.0, 0.0, 0.0, DT) < 0.0


@pytest.mark.parametrize("gains", [PID_39, PID_40, PID_FF], ids=["pid", "pid_e", "pid_ff"])
@pytest.mark.parametrize("offset", [0.0, 3e-6, -2e-5])
def test_enabling_is_bumpless(gains, offset):
    """The integral term is preset so that the first command is 0 V, even with a small position offset
    between reference and measurement and a noisy velocity estimate."""
    c = PidController(MODEL, gains)
    c.reset(0.1 + offset, 7e-5, *REST, 0.1, 0.0, 0.0, 0.0)
    for k in range(5):
        u = c.update(0.1 + offset, 7e-5 * (-1) ** k, *REST, 0.1, 0.0, 0.0, 0.0, DT)
        assert abs(u) < 0.05


def test_anti_windup_integrator_does_not_wind_while_saturated():
    c = PidController(MODEL, dataclasses.replace(PID_40, integral_limit_v=100.0))
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    # a 10 mm error: Kp e = 18 V, saturated; the ram does not move (e.g. blocked)
    for _ in range(3000):
        u = c.update(0.1, 0.0, *REST, 0.11, 0.0, 0.0, 0.0, DT)
        assert u == MODEL.u_max and names(c)["sat"] == 1.0
    assert names(c)["u_i_v"] == pytest.approx(0.0, abs=1e-12)  # 3 s of 10 mm at 300 V/(m s) would be 9 V
    # the error reverses: the command leaves saturation at once (no wound-up integral to unwind)
    u = c.update(0.1, 0.0, *REST, 0.099, 0.0, 0.0, 0.0, DT)
    assert u == pytest.approx(-1.8 - 0.3e-3, abs=1e-3)


def test_integrates_when_the_error_pulls_out_of_saturation():
    c = PidController(MODEL, PID_40)
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    c.ui = 20.0  # a saturating integral term (e.g. preset): a negative error must be integrated away
    c.update(0.1, 0.0, *REST, 0.1 - 1e-4, 0.0, 0.0, 0.0, DT)
    assert names(c)["u_i_v"] < 20.0


def test_integral_term_is_limited():
    c = PidController(MODEL, dataclasses.replace(PID_40, integral_limit_v=0.5, kp_v_per_m=0.0, kd_v_s_per_m=0.0))
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    for _ in range(10000):
        u = c.update(0.1, 0.0, *REST, 0.101, 0.0, 0.0, 0.0, DT)
    assert u == pytest.approx(0.5) and names(c)["u_i_v"] == pytest.approx(0.5)


def test_saturates_both_ways():
    c = PidController(MODEL, PID_39)
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    assert c.update(0.1, 0.0, *REST, 0.2, 0.0, 0.0, 0.0, DT) == MODEL.u_max and names(c)["sat"] == 1.0
    assert c.update(0.1, 0.0, *REST, 0.0, 0.0, 0.0, 0.0, DT) == -MODEL.u_max and names(c)["sat"] == -1.0


@pytest.mark.parametrize("i", range(9))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zero_and_a_fault(i, bad):
    c = PidController(MODEL, PID_FF)
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    good = [0.1, 0.01, *REST, 0.1001, 0.01, 0.0, 0.0, DT]
    c.update(*good)
    ui = c.ui
    args = list(good)
    args[i] = bad
    assert c.update(*args) == 0.0
    assert names(c)["input_fault"] == 1.0
    assert c.ui == ui
    assert math.isfinite(c.update(*good)) and names(c)["input_fault"] == 0.0


finite = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(finite, finite, finite, finite, finite, finite, finite, finite, st.floats(1e-6, 1.0)),
                min_size=1, max_size=20))
def test_command_always_finite_and_within_range(samples):
    c = PidController(MODEL, PID_FF)
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    for s in samples:
        u = c.update(*s)
        assert math.isfinite(u) and abs(u) <= MODEL.u_max
        assert abs(c.ui) <= PID_FF.integral_limit_v
        assert all(math.isfinite(v) for v in c.diag)


def test_following_error_of_pid39_on_a_ramp_is_v_over_kp_kv():
    """Synthetic loop (the nominal model, RK4 at 100 us, exact velocity), a 20 mm/s downward ramp: the
    steady following error of (39) without feed-forward is about v/(Kp Kv) (the integral removes it only
    slowly, Ki/Kp = 0.04 1/s); with feed-forward it nearly vanishes."""
    kv_ext, _ = model_velocity_gains(MODEL, 0.02)
    out = {}
    for name in ("pid", "pid_ff"):
        c = PidController(MODEL, PID_SETS[name])
        x = [0.05, 0.0, *MODEL.steady_pressures(1.0, 0.0, MODEL.G)]
        ref = lambda t: 0.05 + 0.02 * t  # noqa: E731
        c.reset(x[0], 0.0, x[2], x[3], ref(0.0), 0.02, 0.0, 0.0)
        h = DT / 10
        for k in range(1500):
            t = k * DT
            u = c.update(x[0], x[1], x[2], x[3], ref(t), 0.02, 0.0, 0.0, DT)
            for _ in range(10):
                f = MODEL.derivative
                k1 = f(*x, u, 0.0)
                y = [x[i] + 0.5 * h * k1[i] for i in range(4)]
                k2 = f(*y, u, 0.0)
                y = [x[i] + 0.5 * h * k2[i] for i in range(4)]
                k3 = f(*y, u, 0.0)
                y = [x[i] + h * k3[i] for i in range(4)]
                k4 = f(*y, u, 0.0)
                x = [x[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
        out[name] = ref(1500 * DT) - x[0]
    expected = 0.02 / (2300.0 * kv_ext)
    assert out["pid"] == pytest.approx(expected, rel=0.25)
    assert abs(out["pid_ff"]) < 0.1 * expected


@pytest.mark.parametrize("gains", [PID_39, PID_40, PID_FF], ids=["pid", "pid_e", "pid_ff"])
@pytest.mark.parametrize("u0", [1.5, -1.2, 0.0])
def test_switch_in_motion_keeps_the_command_in_force(gains, u0):
    """At a switch in motion the integral is preset so that the first command equals the command in force
    (u0), feed-forward and the velocity error included (the ram moving at about the reference's velocity); the
    preset respects the integral limit."""
    c = PidController(MODEL, gains)
    v = 0.03 if u0 >= 0.0 else -0.03
    # 5 um of error, a velocity estimate 0.4 mm/s off the reference's
    c.reset(0.1, v + 4e-5, *REST, 0.1 + 5e-6, v, 0.0, 0.0, u0=u0)
    assert c.last_u == u0
    u = c.update(0.1 + v * DT, v + 4e-5, *REST, 0.1 + 5e-6 + v * DT, v, 0.0, 0.0, DT)
    assert u == pytest.approx(u0, abs=5e-3)
    lim = PidController(MODEL, dataclasses.replace(gains, integral_limit_v=0.2))
    lim.reset(0.1, v, *REST, 0.1, v, 0.0, 0.0, u0=5.0)
    assert abs(names(lim)["u_i_v"]) <= 0.2


def test_feedforward_takes_the_declared_valve_lead_and_overlap():
    """pid_ff's feed-forward: (v1d + tau_ff a1d)/Kv + overlap tanh(v1d/overlap_switch), the same terms as the
    model-based controllers (base.ModelTerms from the press's valve data sheet); the paper's sets get none."""
    from presscontrol.control import make_controller
    from presscontrol.control.base import NO_TERMS, ModelTerms, model_terms
    from presscontrol.control.gains import ControlParams

    model = HydraulicModel(PressParams(valve_overlap_v=0.05, valve_bandwidth_hz=60.0))
    terms = model_terms(model, ControlParams(), 1e-3)
    assert terms.tau_ff == pytest.approx(2 * 0.7 / (2 * math.pi * 60.0) + 0.5e-3)
    assert terms.overlap_v == 0.05 and 2.6e-3 < terms.tau_v < 2.9e-3
    g = dataclasses.replace(PID_FF, kv_extend_mps_per_v=0.025, kv_retract_mps_per_v=0.02)
    c = PidController(model, g, terms=ModelTerms(0.0, 3e-3, 0.05, 5e-4))
    c.reset(0.1, 0.0, *REST, 0.1, 0.0, 0.0, 0.0)
    c.update(0.1, 0.03, *REST, 0.1, 0.03, 1.0, 0.0, DT)
    assert names(c)["u_ff_v"] == pytest.approx((0.03 + 3e-3) / 0.025 + 0.05 * math.tanh(0.03 / 5e-4))
    for name in ("pid", "pid_e", "edo_paper"):
        k = make_controller(name, model, ControlParams())
        assert (k.tau_v, k.tau_ff, k.ov) == (NO_TERMS.tau_v, NO_TERMS.tau_ff, NO_TERMS.overlap_v)
    for name in ("pid_ff", "arc", "edo"):
        k = make_controller(name, model, ControlParams())
        assert (k.tau_v, k.tau_ff, k.ov) == (terms.tau_v, terms.tau_ff, terms.overlap_v)
