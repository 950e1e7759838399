"""ARC: projection bounds, saturation, non-finite inputs, bumpless enable, the analytic alpha2-dot, and the
closed loop on a synthetic plant (the nominal model itself, no valve lag, exact velocity) with a constant load
the controller does not know."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from presscontrol.control.arc import ARC_SETS, ARC_SOFT, ARC_TUNED, ArcController, ArcGains
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import PressParams, from_mapping
from presscontrol.errors import ConfigError

MODEL = HydraulicModel(PressParams())
DT = 1e-3


def names(c):
    return dict(zip(c.diag_names, c.diag))


def at_rest_pressures(model, load_n):
    """Chamber pressures that hold the ram still against gravity and a load ``load_n`` (opposes +x)."""
    return model.steady_pressures(1.0, 0.0, model.G - load_n)


class SyntheticPlant:
    """The nominal model (eqs 1-7) integrated with RK4 at 100 us, the command held over each 1 ms sample,
    no valve dynamics, exact measurements. ``d`` is the lumped load (N, opposes +x)."""

    def __init__(self, model, x1, d=0.0):
        self.model = model
        self.d = d
        p1, p2 = at_rest_pressures(model, d)
        self.s = [x1, 0.0, p1, p2]

    def step(self, u, dt=DT, n=10):
        h = dt / n
        f = self.model.derivative
        d = self.d
        for _ in range(n):
            x = self.s
            k1 = f(x[0], x[1], x[2], x[3], u, d)
            y = [x[i] + 0.5 * h * k1[i] for i in range(4)]
            k2 = f(y[0], y[1], y[2], y[3], u, d)
            y = [x[i] + 0.5 * h * k2[i] for i in range(4)]
            k3 = f(y[0], y[1], y[2], y[3], u, d)
            y = [x[i] + h * k3[i] for i in range(4)]
            k4 = f(y[0], y[1], y[2], y[3], u, d)
            self.s = [x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
        return self.s


def sine_ref(t, A=0.06, T=12.0, off=0.005):
    """The paper's (37) with offset, from 120 mm downwards: x = A cos(w t) + A + off."""
    w = 2 * math.pi / T
    return (A * math.cos(w * t) + A + off, -A * w * math.sin(w * t), -A * w * w * math.cos(w * t),
            A * w ** 3 * math.sin(w * t))


def run_loop(ctrl, plant, t_end, ref=sine_ref, record=None):
    x1, x2, p1, p2 = plant.s
    ctrl.reset(x1, x2, p1, p2, *ref(0.0))
    errs = []
    n = int(round(t_end / DT))
    for k in range(n):
        t = k * DT
        x1, x2, p1, p2 = plant.s
        r = ref(t)
        u = ctrl.update(x1, x2, p1, p2, r[0], r[1], r[2], r[3], DT)
        if record is not None:
            record.append((t, list(ctrl.diag), u))
        errs.append((t, x1 - r[0]))
        plant.step(u)
    return errs


# ---- gains records ---------------------------------------------------------------------------------

def test_named_sets_are_the_notes_gains():
    g = ARC_SETS["arc"]
    assert (g.k1_per_s, g.k2_per_s, g.k3_per_s) == (150.0, 400.0, 300.0)
    assert (g.gamma_b, g.gamma_d, g.gamma_beta, g.w3_m_per_n) == (1e7, 7e6, 0.0, 1e-7)
    s = ARC_SETS["arc_soft"]
    assert (s.k1_per_s, s.k2_per_s, s.k3_per_s) == (100.0, 300.0, 200.0)
    c = ArcController(MODEL, ARC_TUNED)
    assert c.k2s == pytest.approx(MODEL.m * 400.0)  # the loop rate times the nominal mass


def test_gains_load_from_yaml_mapping_and_reject_inverted_bounds():
    g = from_mapping(ArcGains, {"k1_per_s": 120, "gamma_d": "5e6"})
    assert g.k1_per_s == 120.0 and g.gamma_d == 5e6
    with pytest.raises(ConfigError) as exc:
        from_mapping(ArcGains, {"d_min_n": 100.0, "d_max_n": -100.0})
    assert "d_max_n" in str(exc.value)
    with pytest.raises(ConfigError):
        from_mapping(ArcGains, {"k1_per_s": -1.0})


# ---- robustness of the law ----------------------------------------------------------------------

finite = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False, allow_infinity=False)
pressure = st.floats(min_value=-1e8, max_value=1e9, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-1.0, 1.0), finite, pressure, pressure, st.floats(-1.0, 1.0), finite,
                          finite, finite, st.floats(1e-5, 1.0)), min_size=1, max_size=20))
def test_projection_bounds_and_saturation_hold_under_extreme_inputs(samples):
    g = dataclasses.replace(ARC_TUNED, gamma_beta=1e25)  # exercise the beta projection too
    c = ArcController(MODEL, g)
    c.reset(0.1, 0.0, 5e6, 8e6, 0.1, 0.0, 0.0, 0.0)
    for s in samples:
        u = c.update(*s)
        assert math.isfinite(u) and abs(u) <= MODEL.u_max
        d = names(c)
        assert c.bmin <= c.b_hat <= c.bmax
        assert c.dmin <= c.d_hat <= c.dmax
        assert g.beta_min_pa <= c.beta_hat <= g.beta_max_pa
        assert all(math.isfinite(v) for v in c.diag)
        if d["input_fault"] == 0.0:
            assert d["sat"] == (0.0 if abs(u) < MODEL.u_max else math.copysign(1.0, u))


def test_estimates_stop_at_the_bounds_and_leave_them_again():
    c = ArcController(MODEL)
    p1, p2 = at_rest_pressures(MODEL, 0.0)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    # the ram lags far behind (z1 < 0): d^ rises to its upper bound and stays there
    for _ in range(2000):
        u = c.update(0.05, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, DT)
        assert c.d_hat <= c.dmax
    assert c.d_hat == c.dmax
    assert u == MODEL.u_max and names(c)["sat"] == 1.0
    # the error reverses: the estimate leaves the bound at once (no windup beyond it)
    c.update(0.15, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, DT)
    assert c.d_hat < c.dmax


def test_default_bounds_come_from_the_press():
    """d^ may reach every load the press can hold: the force range (supply x areas) plus gravity and the
    Coulomb friction; b^ the declared spread of the damping (0.5-2 x nominal)."""
    c = ArcController(MODEL)
    A1, A2, ps, pt = MODEL.A1, MODEL.A2, MODEL.ps, MODEL.pt
    assert c.dmax == pytest.approx(A1 * ps - A2 * pt + MODEL.G + MODEL.Fc)
    assert c.dmin == pytest.approx(A1 * pt - A2 * ps + MODEL.G - MODEL.Fc)
    assert (c.bmin, c.bmax) == pytest.approx((0.5 * MODEL.b, 2.0 * MODEL.b))
    assert c.dmax > 1e5 and c.dmin < -5.5e4  # a 50 kN workpiece is far inside


def test_saturates_both_ways():
    c = ArcController(MODEL)
    p1, p2 = at_rest_pressures(MODEL, 0.0)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    assert c.update(0.1, 0.0, p1, p2, 0.2, 0.0, 0.0, 0.0, DT) == MODEL.u_max      # far below target: +x
    assert names(c)["sat"] == 1.0
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    assert c.update(0.1, 0.0, p1, p2, 0.0, 0.0, 0.0, 0.0, DT) == -MODEL.u_max
    assert names(c)["sat"] == -1.0


@pytest.mark.parametrize("i", range(9))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_zero_and_a_fault_and_keeps_the_states(i, bad):
    c = ArcController(MODEL)
    p1, p2 = at_rest_pressures(MODEL, 1000.0)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    good = [0.1, 0.001, p1, p2, 0.1001, 0.002, 0.01, 0.0, DT]
    c.update(*good)
    before = (c.b_hat, c.d_hat, c.beta_hat)
    args = list(good)
    args[i] = bad
    assert c.update(*args) == 0.0
    assert names(c)["input_fault"] == 1.0
    assert (c.b_hat, c.d_hat, c.beta_hat) == before
    u = c.update(*good)  # recovers on the next good sample
    assert math.isfinite(u) and names(c)["input_fault"] == 0.0


def test_reset_with_non_finite_measurement_keeps_states_finite():
    c = ArcController(MODEL)
    c.reset(math.nan, 0.0, math.inf, 1e6, 0.1, 0.0, 0.0, 0.0)
    assert names(c)["input_fault"] == 1.0
    assert all(math.isfinite(v) for v in (c.b_hat, c.d_hat, c.beta_hat))


@pytest.mark.parametrize("gains", [ARC_TUNED, ARC_SOFT], ids=["tuned", "soft"])
@pytest.mark.parametrize("load", [-5000.0, 0.0, 3000.0, 15000.0])
def test_enabling_at_rest_is_bumpless(gains, load):
    """At rest under an unknown load, with the reference at the measured position, the first commands stay
    within 0.05 V (d^ is preset so that the measured force is explained)."""
    c = ArcController(MODEL, gains)
    p1, p2 = at_rest_pressures(MODEL, load)
    c.reset(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0)
    assert c.d_hat == pytest.approx(load, abs=1e-6)
    for _ in range(5):
        u = c.update(0.1, 0.0, p1, p2, 0.1, 0.0, 0.0, 0.0, DT)
        assert abs(u) < 0.05


def test_bumpless_with_measurement_noise_and_a_stationary_reference():
    """Realistic readings at rest: 1 um position quantisation, 2.5 kPa pressure noise, velocity noise."""
    import random

    rng = random.Random(3)
    c = ArcController(MODEL)
    p1, p2 = at_rest_pressures(MODEL, 2000.0)
    x1 = 0.1000004
    c.reset(round(x1, 6), 0.0, p1, p2, round(x1, 6), 0.0, 0.0, 0.0)
    for _ in range(20):
        u = c.update(round(x1 + rng.gauss(0, 3e-7), 6), rng.gauss(0, 7e-5), p1 + rng.gauss(0, 2500),
                     p2 + rng.gauss(0, 2500), round(x1, 6), 0.0, 0.0, 0.0, DT)
        assert abs(u) < 0.05


# ---- the law itself ---------------------------------------------------------------------------------

def test_alpha2_dot_is_the_derivative_of_alpha2():
    """With the exact model (no adaptation, d^ = d preset at rest, exact velocity) alpha2-dot has no
    uncomputable part: the analytic value must equal the time derivative of alpha2 along the closed loop."""
    g = dataclasses.replace(ARC_TUNED, gamma_b=0.0, gamma_d=0.0)
    c = ArcController(MODEL, g)
    plant = SyntheticPlant(MODEL, sine_ref(0.0)[0], d=2000.0)
    rec = []
    run_loop(c, plant, 3.0, record=rec)
    i_a, i_ad = c.diag_names.index("alpha2_n"), c.diag_names.index("alpha2_dot_nps")
    worst = 0.0
    scale = 0.0
    for k in range(500, len(rec) - 1):
        fd = (rec[k + 1][1][i_a] - rec[k - 1][1][i_a]) / (2 * DT)
        worst = max(worst, abs(fd - rec[k][1][i_ad]))
        scale = max(scale, abs(rec[k][1][i_ad]))
    assert scale > 1000.0  # the trajectory does excite it (N/s)
    assert worst < 0.005 * scale  # measured: 0.1 %; a missing term shows as several %


def test_tracks_under_an_unknown_constant_load():
    """Synthetic loop: trajectory (37) from 120 mm, an unknown 3 kN load and a 30 % damping error in the
    controller's model. d^ and b^ adapt; the error settles to a few micrometres."""
    c = ArcController(MODEL, dataclasses.replace(ARC_TUNED, b_init_nspm=0.7 * MODEL.b))
    plant = SyntheticPlant(MODEL, sine_ref(0.0)[0], d=0.0)
    plant.d = 3000.0  # applied after the controller has preset d^ at rest without it
    errs = run_loop(c, plant, 4.0)
    late = [abs(e) for t, e in errs if t >= 2.0]
    assert max(late) < 10e-6
    assert c.dmin < c.d_hat < c.dmax


def test_without_adaptation_the_same_load_leaves_a_larger_error():
    """The adaptation is what removes the load: frozen estimates leave a clearly larger error."""
    frozen = ArcController(MODEL, dataclasses.replace(ARC_TUNED, gamma_b=0.0, gamma_d=0.0,
                                                      b_init_nspm=0.7 * MODEL.b))
    adaptive = ArcController(MODEL, dataclasses.replace(ARC_TUNED, b_init_nspm=0.7 * MODEL.b))
    out = []
    for c in (frozen, adaptive):
        plant = SyntheticPlant(MODEL, sine_ref(0.0)[0])
        plant.d = 3000.0
        errs = run_loop(c, plant, 3.0)
        out.append(max(abs(e) for t, e in errs if t >= 2.0))
    assert out[0] > 3 * out[1]


@pytest.mark.parametrize("x2,v1d", [(0.005, 0.0), (-0.005, 0.0), (0.005, 0.01), (-0.005, -0.01)],
                         ids=["moving+x-must-brake", "moving-x-must-brake", "moving+x-push", "moving-x-push"])
def test_command_produces_the_designed_force_rate_in_either_valve_branch(x2, v1d):
    """The valve branch follows the sign of the numerator, not of the velocity: with the returned command the
    model's force rate d(A1 p1 - A2 p2)/dt equals the designed beta (nu_a + nu_s) = alpha2c' - z2/w3 - k3s z3,
    also when the ram must be braked (command opposite to the motion)."""
    g = dataclasses.replace(ARC_TUNED, gamma_b=0.0, gamma_d=0.0)
    c = ArcController(MODEL, g)
    p1, p2 = 8e6, 9e6  # away from the square-root floors and the laminar region
    x1 = 0.1
    c.reset(x1, x2, p1, p2, x1, x2, 0.0, 0.0)
    u = c.update(x1, x2, p1, p2, x1, v1d, 0.0, 0.0, DT)
    assert abs(u) < MODEL.u_max
    d = names(c)
    _, _, dp1, dp2 = MODEL.derivative(x1, x2, p1, p2, u, 0.0)
    rate = MODEL.A1 * dp1 - MODEL.A2 * dp2
    designed = d["alpha2_dot_nps"] - d["z2_mps"] / g.w3_m_per_n - g.k3_per_s * d["z3_n"]
    assert rate == pytest.approx(designed, rel=1e-9, abs=1e-3)
    assert u * x2 < 0 if v1d == 0.0 else u * x2 > 0  # braking: the command opposes the motion
