"""The cycle's non-I/O stages: velocity estimator, reference timing, limit, hold, controller switch."""

import math

import pytest

from presscontrol.config import load_press_config
from presscontrol.control.estimators import VelocityEstimator, butterworth2
from presscontrol.control.pipeline import make_pipeline
from presscontrol.params import TrajectoryParams
from presscontrol.trajectory import make_trajectory

CONFIG = load_press_config("config/press.yaml")
PAPER = TrajectoryParams(kind="paper")


def test_butterworth_has_unit_dc_gain_and_is_stable():
    for fc, dt in ((100.0, 1e-3), (50.0, 1e-3), (400.0, 1e-3), (100.0, 1.3e-3), (5000.0, 1e-3)):
        b0, b1, b2, a1, a2 = butterworth2(fc, dt)
        assert (b0 + b1 + b2) / (1 + a1 + a2) == pytest.approx(1.0)
        # poles inside the unit circle: |a2| < 1 and |a1| < 1 + a2
        assert abs(a2) < 1.0 and abs(a1) < 1.0 + a2


def test_velocity_estimator_tracks_a_ramp_with_jittered_period():
    est = VelocityEstimator(100.0)
    est.reset(0.1)
    t, x, v = 0.0, 0.1, 0.0
    for k in range(2000):
        dt = 1e-3 * (1.0 + 0.05 * math.sin(0.7 * k))
        t += dt
        x = 0.1 + 0.03 * t
        v = est.update(x, dt)
    assert v == pytest.approx(0.03, rel=1e-6)


def test_velocity_estimator_delay_and_noise():
    """A sine through the estimator lags by about the filter's group delay (~2 ms at 100 Hz); quantisation
    noise of 1 um is attenuated to well below 1 mm/s."""
    est = VelocityEstimator(100.0)
    dt = 1e-3
    w = 2 * math.pi * 1.0
    est.reset(0.0, 0.01 * w)
    worst = 0.0
    for k in range(1, 3000):
        t = k * dt
        x = round(0.01 * math.sin(w * t) * 1e6) / 1e6  # 1 um quantisation
        v = est.update(x, dt)
        if k > 500:
            worst = max(worst, abs(v - 0.01 * w * math.cos(w * (t - 2.7e-3))))
    assert worst < 1e-3


def test_velocity_estimator_holds_on_bad_samples():
    est = VelocityEstimator(100.0)
    est.reset(0.1)
    for k in range(100):
        est.update(0.1 + 1e-5 * k, 1e-3)
    v = est.v
    for bad in (math.nan, math.inf):
        assert est.update(bad, 1e-3) == v and est.fault == 1.0
    assert est.update(0.1 + 1e-5 * 100, 0.0) == v and est.fault == 1.0
    est.update(0.1 + 1e-5 * 100, 1e-3)
    assert est.fault == 0.0 and math.isfinite(est.v)


def test_columns_and_values():
    p = make_pipeline(CONFIG, "edo", PAPER)
    for c in ("x1d_m", "v1d_mps", "x2_est_mps", "e_m", "u_v", "sat", "input_fault", "d_hat_n", "b_hat_nspm", "alpha2_n"):
        assert c in p.columns
    assert len(p.values) == len(p.columns) and len(set(p.columns)) == len(p.columns)


def test_reference_time_is_relative_to_reset():
    p = make_pipeline(CONFIG, "edo", PAPER)
    tr = make_trajectory(PAPER)
    p.reset(100.0, 0.125, 3e6, 6e6)
    p.step(100.5, 1e-3, 0.125, 3e6, 6e6)
    vals = dict(zip(p.columns, p.values))
    x, v, a, j = tr.eval(0.5)
    assert vals["x1d_m"] == pytest.approx(x) and vals["v1d_mps"] == pytest.approx(v)
    assert vals["e_m"] == pytest.approx(0.125 - x)


def test_limit_clamps_and_rejects_non_finite():
    p = make_pipeline(CONFIG, "pid", PAPER)
    assert p.limit(math.nan) == 0.0
    assert p.limit(25.0) == 10.0 and p.limit(-25.0) == -10.0
    p.u_limit_v = 2.0
    assert p.limit(3.0) == 2.0 and p.limit(1.5) == 1.5


@pytest.mark.parametrize("name", ["edo", "edo_paper", "arc", "pid", "pid_e", "pid_ff"])
def test_enable_at_rest_with_a_hold_reference(name):
    hold = TrajectoryParams(kind="hold", start_m=0.08)
    p = make_pipeline(CONFIG, name, hold)
    m = p.model
    p2 = 7e6
    p1 = (m.A2 * p2 - m.G + 200.0) / m.A1
    p.reset(0.0, 0.08, p1, p2)
    for k in range(1, 4):
        u = p.step(k * 1e-3, 1e-3, 0.08, p1, p2)
        assert abs(u) < 0.05


def test_hold_from_the_reference_when_tracking():
    p = make_pipeline(CONFIG, "edo", PAPER)
    tr = make_trajectory(PAPER)
    p.reset(0.0, 0.125, 3e6, 6e6)
    for k in range(1, 3001):
        p.step(k * 1e-3, 1e-3, tr.eval(k * 1e-3)[0], 3e6, 6e6)  # the ram on the reference
    x0, v0, a0 = p.x1d, p.v1d, p.a1d
    p.hold()
    p.step(3.001, 1e-3, p.x1, 3e6, 6e6)
    vals = dict(zip(p.columns, p.values))
    assert vals["hold"] == 1.0
    # continuous: the stop starts from the reference's own state
    assert vals["x1d_m"] == pytest.approx(x0 + v0 * 1e-3, abs=5e-8)
    assert vals["v1d_mps"] == pytest.approx(v0 + a0 * 1e-3, abs=2e-4)
    p.step(10.0, 1e-3, p.x1, 3e6, 6e6)
    assert p.v1d == 0.0 and p.a1d == 0.0
    T = 16 / 9 * abs(v0) / CONFIG.control.hold_decel_mps2
    assert p.x1d == pytest.approx(x0 + 0.4 * v0 * T + a0 * T * T / 20, rel=1e-6)


def test_hold_from_the_measurement_when_not_tracking():
    p = make_pipeline(CONFIG, "pid", PAPER)
    p.reset(0.0, 0.125, 3e6, 6e6)
    for k in range(1, 3001):
        p.step(k * 1e-3, 1e-3, 0.125, 3e6, 6e6)  # the ram stuck at the start: far behind
    p.hold()
    p.step(3.001, 1e-3, 0.125, 3e6, 6e6)
    assert p.x1d == pytest.approx(0.125, abs=1e-9) and abs(p.v1d) < 1e-9
    assert p.holding


def test_switch_keeps_the_columns():
    p = make_pipeline(CONFIG, "edo", PAPER)
    cols = p.columns
    p.reset(0.0, 0.125, 3e6, 6e6)
    for k in range(1, 200):
        p.step(k * 1e-3, 1e-3, 0.125 - 1e-6 * k, 3e6, 6e6)
    p.switch_controller("pid_ff")
    assert p.controller.name == "pid_ff" and p.columns == cols
    p.step(0.201, 1e-3, 0.1248, 3e6, 6e6)
    vals = dict(zip(p.columns, p.values))
    assert math.isnan(vals["d_hat_n"])  # not a PID signal
    assert vals["controller"] == float(p.controller_names.index("pid_ff"))
    assert math.isfinite(vals["u_v"])


def test_unknown_controller_is_a_config_error():
    from presscontrol.errors import ConfigError

    with pytest.raises(ConfigError):
        make_pipeline(CONFIG, "lqr", PAPER)


def test_publish_refreshes_values_after_the_stages_run_one_by_one():
    """The RT loop calls estimate, reference, control, limit and then publish(u_ctrl, u): the values are those
    of ``step`` for the same inputs, with the controller's and the limited command in their own columns."""
    a = make_pipeline(CONFIG, "edo", PAPER)
    b = make_pipeline(CONFIG, "edo", PAPER)
    for p in (a, b):
        p.reset(0.0, 0.125, 3e6, 6e6)
        p.u_limit_v = 0.02  # low enough that limit() changes the command
    i_u, i_ctrl, i_x1d = b.columns.index("u_v"), b.columns.index("u_ctrl_v"), b.columns.index("x1d_m")
    for k in range(1, 50):
        t, x = k * 1e-3, 0.125 - 2e-6 * k
        ua = a.step(t, 1e-3, x, 3e6, 6e6)
        b.estimate(t, 1e-3, x, 3e6, 6e6)
        b.reference(t)
        u_ctrl = b.control(1e-3)
        ub = b.limit(u_ctrl)
        if k > 1:  # before publish the values still hold the previous cycle
            assert b.values[i_x1d] != b.x1d
        b.publish(u_ctrl, ub)
        assert ub == ua
        assert b.values[i_u] == ub and b.values[i_ctrl] == u_ctrl
        assert b.values == a.values


def test_stall_policy_clamps_the_period_every_controller_integrates():
    """A stall (a period much longer than nominal) reaches the controller as dt_max_periods periods, for every
    controller alike; ordinary periods pass unchanged."""
    seen = []
    for name in ("edo", "arc", "pid_ff"):
        p = make_pipeline(CONFIG, name, PAPER)
        assert p.dt_max_s == pytest.approx(CONFIG.control.dt_max_periods / CONFIG.loop.rate_hz)
        p.reset(0.0, 0.125, 3e6, 6e6)
        real = p.controller

        gaps = []

        class Spy:
            diag = real.diag

            def gap(self):
                gaps.append(1)  # noqa: B023 - the spy is used within its own iteration
                real.gap()  # noqa: B023

            def update(self, *a):
                seen.append(a[-1])
                return real.update(*a)  # noqa: B023

        p.controller = Spy()
        seen.clear()
        p.step(1e-3, 1e-3, 0.125, 3e6, 6e6)
        p.step(0.051, 0.05, 0.125, 3e6, 6e6)
        assert seen == [1e-3, p.dt_max_s] and p.stalls == 1 and gaps == [1]


def test_one_long_period_does_not_redesign_the_velocity_filter():
    from presscontrol.control.estimators import REDESIGN_AFTER, group_delay_s

    est = VelocityEstimator(100.0)
    coeffs = (est._b0, est._a1, est._a2)
    est.reset(0.1)
    est.update(0.1, 1e-3)
    est.update(0.1 + 0.03 * 0.05, 0.05)     # a 50 ms stall at 30 mm/s: the average velocity enters the filter
    assert (est._b0, est._a1, est._a2) == coeffs
    for _ in range(REDESIGN_AFTER):          # a different loop rate, kept: redesigned
        est.update(0.1, 2e-3)
    assert (est._b0, est._a1, est._a2) != coeffs
    # the design's lag: dt/2 + sqrt(2)/w_c, about 2.75 ms at 100 Hz and 1 kHz
    assert group_delay_s(100.0, 1e-3) == pytest.approx(0.5e-3 + math.sqrt(2) / (2e3 * math.tan(math.pi * 0.1)))
    assert 2.6e-3 < group_delay_s(100.0, 1e-3) < 2.9e-3
