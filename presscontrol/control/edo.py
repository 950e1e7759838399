"""The paper's EDO controller (extended disturbance observer + sliding-mode outer loop + backstepping inner
pressure loop), corrected as in ``notes/control-law.md``, with what a real press needs (docs/control.md lists
every departure from the paper and why).

Per sample (forward Euler at the measured dt, clamped by the pipeline's stall policy; states x2_hat, b_hat,
d_hat, the integral of z1, and the flow estimate's sums):

    flow estimate  (estimators.FlowEstimator, from the two pressure equations of the previous interval):
                   theta_a, theta_b (flow gain of each edge pair / kqv, projected onto [0.6, 1.5]) and the
                   null-leakage conductances c_a, c_b (projected onto [0, 3 x the data sheet's])
    x2 <- x2 + tau_v a1d                                           the velocity estimate's own lag (ModelTerms)
    pL    = A1 p1 - A2 p2                                        (the hydraulic force, N)
    x2~   = x2 - x2_hat
    db/dt = Proj(-(k11/m) x2 (x2~ + s/k2))                        (11) + corrector (25), b_hat in [0.5 b, 2 b]
    dd/dt = Proj(-(k12/m) x2~ [+ r_hat])                          (11), (12); d_hat in the press's force range
    m dx2_hat/dt = pL + G - Fc tanh(x2/vs) - b_hat x2 - d_hat + w1 x2~                       (8)
    z1 = x1 - x1d,  s = (x2 - v1d) + lam z1 + lam_i int(z1)                                  (18) + integral
    alpha2 = -G + Fc tanh(v1d/vs) + b_hat x2 + d_hat
             + m [a1d - lam (x2 - v1d) - lam_i z1 - c1 s - c2 sw(s)]                       (20)
    alpha2_dot (analytic, section 3 of the note) from the model acceleration a2_hat of the measured pressures and
             the estimates, the adaptation rates of the same sample and the trajectory's jerk
    z2 = pL - alpha2
    num = f1 x2 + alpha2_dot - c3 z2 - k31 s/(k2 m)                                          (33)
          + tau_ff (f1 a1d + b_hat j1d)                           valve lead of the feed-forward (ModelTerms)
          - [A1 h1 c_a (ps + pt - 2 p1) - A2 h2 c_b (ps + pt - 2 p2)]   the estimated leakage's force rate
    u = num / (kqv (A1 h1 theta_a g3 + A2 h2 theta_b g4)) + overlap tanh(v1d / overlap_switch)

sw(s) = tanh(s/phi) with its analytic derivative; phi = 0 is the literal sgn(s) (derivative dropped: a Dirac).
f2's valve branch (g3/g4) follows the sign of the numerator (f2 > 0), square-root arguments are floored at
dp_floor. Friction compensation is evaluated at the desired velocity (analytic derivative); the observer uses
the measured one. x1 is clamped to [0, L] in the volumes. All constants come from the HydraulicModel.

Why the flow estimate: the law divides by the model's kqv. With the real valve 1.3x stronger, the command
over-opens the valve by 30 % in every term; with the integral term this diverged on trajectory I (22 mm) at
any valve bandwidth, and 0.65x reached 237 um. Learning theta per edge pair from the pressure equations (position
differences and measured pressures, so neither the velocity filter's lag nor the tracking error drives it)
removes the cause instead of detuning the loop: 1.3x 1.8 um, 0.65x 3.1 um (valve-gain-high/low.yaml).

Fast moves (moves.yaml: 0.2 m/s, 1 m/s^2, 20 m/s^3): the paper's law reached 190 um, from the velocity
estimate's 2.75 ms lag (60 %) and the 80 Hz valve's 2.8 ms lag (the rest; the force loop ran ~900 N short
through each jerk phase). Both lags are known from their designs, so they are corrected where they act: the
velocity by tau_v a1d (estimators.group_delay_s), the feed-forward led by the valve data sheet's 2 zeta/w_n
plus half a sample: 16 um. ``velocity_observer_radps`` (a model-based velocity estimate without filter lag,
off) is an alternative for the first; with the lag correction it no longer improves moves (17 um).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from presscontrol.control.base import BASE_DIAG, NO_TERMS, Controller, ModelTerms
from presscontrol.params import param

_tanh = math.tanh
_sqrt = math.sqrt


@dataclass(frozen=True)
class EdoGains:
    """Gains of the EDO controller (paper eqs 8-33; names follow the paper, units in the key)."""

    observer_bandwidth_radps: float | None = param(
        200.0, "rad/s", "observer bandwidth w_o; when set, w1 = 2 m w_o and k12 = m^2 w_o^2 (critically damped x2_hat/d_hat "
        "estimator; with disturbance_rate: w1 = 3 m w_o, k12 = 3 m^2 w_o^2, k13 = m^2 w_o^3, three poles at -w_o) override "
        "w1_nspm and k12; null uses them literally", 1.0, 2000.0)
    disturbance_rate: bool = param(
        False, "-", "ramp-tracking disturbance observer (not in the paper): a third observer state r_hat, the rate of d, "
        "dd_hat/dt = -(k12/m) x2~ + r_hat, dr_hat/dt = -(k13/m) x2~, so that a load that changes at a steady rate (friction "
        "reversing through a velocity reversal, a pressing force building up) is followed without a lag error; only with "
        "observer_bandwidth_radps set. Off by default: hardware-I 11.7 against 15.1 um, but its overshoot when a ramp "
        "stops (a workpiece released on the return stroke) costs 370 against 135 um there")
    w1_nspm: float = param(3.5e4, "N s/m", "observer injection gain w1 of (8) (observer pole w1/m)", 0.0, 1e9)
    k12: float = param(3.0625e8, "kg N/m", "disturbance adaptation gain k12 of (11): dd_hat/dt = -(k12/m) x2~", 0.0, 1e14)
    k11: float = param(5e5, "kg N s/m^3", "damping adaptation gain k11 of (11)", 0.0, 1e14)
    k2: float = param(100.0, "-", "weight of s^2 in V2 (23); enters the corrector (25) as 1/k2", 1e-9, 1e12)
    k31: float = param(1.0, "-", "weight of z2^2 in V (35); the coupling term k31 s/(k2 m) of (33)", 0.0, 1e12)
    lam_ps: float = param(150.0, "1/s", "sliding-surface slope lambda of (18)", 0.0, 1e5)
    lam_i_ps2: float = param(3000.0, "1/s^2", "integral term lambda_i of s = z1' + lambda z1 + lambda_i int z1 (not in the paper; 0 = off)", 0.0, 1e7)
    c1_ps: float = param(20.0, "1/s", "linear reaching gain c1 of (20)", 0.0, 1e5)
    c2_mps2: float = param(10.0, "m/s^2", "switching gain c2 of (20) (switching force m c2)", 0.0, 1e5)
    phi_mps: float = param(0.026, "m/s", "boundary layer: tanh(s/phi) replaces sgn(s); 0 = the literal sgn", 0.0, 10.0)
    c3_ps: float = param(300.0, "1/s", "force-loop gain c3 of (33)", 0.0, 1e5)
    b0_nspm: float = param(1e5, "N s/m", "initial damping estimate b_hat(0)", 0.0, 1e8)
    b_min_nspm: float | None = param(5e4, "N s/m", "projection: lower bound of b_hat: the declared spread of the viscous damping, 0.5 x the press's b (1e5 N s/m); null: 0.5 x press.viscous_damping_nspm", 0.0, 1e8)
    b_max_nspm: float | None = param(2e5, "N s/m", "projection: upper bound of b_hat: 2 x the press's b; null: 2 x press.viscous_damping_nspm", 0.0, 1e8)
    d_min_n: float | None = param(None, "N", "projection (12): lower bound of d_hat (null: from the press, HydraulicModel.disturbance_bounds: "
                                  "A1 pt - A2 ps + G - Fc, the largest upward load the press can hold)", -1e8, 1e8)
    d_max_n: float | None = param(None, "N", "projection (12): upper bound of d_hat (null: A1 ps - A2 pt + G + Fc, the largest "
                                  "downward load, e.g. a workpiece, the press can push against)", -1e8, 1e8)
    d_init_from_measurement: bool = param(
        True, "-", "on reset, d_hat starts where the model acceleration from the measured pressures equals the "
        "reference acceleration (bumpless enable); false: d_hat(0) = 0 as in Table 2")
    flow_window_s: float | None = param(
        0.5, "s", "valve flow-gain and leakage estimate (estimators.FlowEstimator, not in the paper): the window of its "
        "excitation-weighted least squares on the two pressure equations; the law then uses the estimated flow gain "
        "of each edge pair in f2 and the estimated null leakage in the force rate; null: off (flow gain = the model's, "
        "no leakage)", 0.01, 100.0)
    flow_gain_min: float = param(0.6, "-", "projection of the flow-gain estimate: lowest plant/model ratio (the declared spread of real valves)", 0.05, 1.0)
    flow_gain_max: float = param(1.5, "-", "projection of the flow-gain estimate: highest plant/model ratio", 1.0, 20.0)
    leakage_max_factor: float = param(3.0, "-", "projection of the leakage estimate: at most this times the data sheet's press.valve_null_leakage", 0.0, 100.0)
    velocity_observer_radps: float | None = param(
        None, "rad/s", "model-based velocity estimate: a position-corrected (position, velocity, acceleration-bias) observer "
        "that integrates the model acceleration of the measured pressures (no filter lag), its three error poles "
        "at this rate; it replaces the pipeline's filtered x2 in the whole law; null: use the filtered x2. Better "
        "on fast moves, worse with model errors (edo.py docstring)",
        10.0, 5000.0)

    def check(self):
        out = []
        bmin, bmax = self.b_min_nspm, self.b_max_nspm
        if bmin is not None and bmax is not None and bmax < bmin:
            out.append(("b_max_nspm", bmax, f"at least b_min_nspm ({bmin:g})"))
        elif (bmin is not None and self.b0_nspm < bmin) or (bmax is not None and self.b0_nspm > bmax):
            out.append(("b0_nspm", self.b0_nspm, f"within [b_min_nspm, b_max_nspm] = [{bmin}, {bmax}]"))
        if self.d_min_n is not None and self.d_max_n is not None and self.d_max_n <= self.d_min_n:
            out.append(("d_max_n", self.d_max_n, f"greater than d_min_n ({self.d_min_n:g})"))
        return out


#: the declared spread of the viscous damping (plant / nominal) that b_hat's default projection covers
B_SPREAD = (0.5, 2.0)


def projection_bounds(model, b_min, b_max, d_min, d_max) -> tuple[float, float, float, float]:
    """(b_min, b_max, d_min, d_max) of the projections: the given values, or for None the press's own
    (B_SPREAD times the nominal damping; HydraulicModel.disturbance_bounds). Shared by the EDO and the ARC."""
    dlo, dhi = model.disturbance_bounds()
    return (B_SPREAD[0] * model.b if b_min is None else float(b_min), B_SPREAD[1] * model.b if b_max is None else float(b_max),
            dlo if d_min is None else float(d_min), dhi if d_max is None else float(d_max))


# Table 2 of the paper, literally (simulation): the observer pole w1/m = 34 rad/s and k12 = 8 make d_hat inert
# (time constant ~1e5 s), lambda = 60, c3 = 150, sgn(s) (phi = 0), no integral term. One deliberate departure:
# Table 2's d_hat(0) = 0 is replaced by the bumpless preset from the measurement (an enable at rest would
# otherwise step the command by ~0.5 V); with k12 = 8 d_hat then simply stays near that value.
EDO_PAPER = EdoGains(observer_bandwidth_radps=None, w1_nspm=6000.0, k12=8.0, k11=5e5, k2=100.0, k31=1.0,
                     lam_ps=60.0, lam_i_ps2=0.0, c1_ps=20.0, c2_mps2=10.0, phi_mps=0.0, c3_ps=150.0,
                     b0_nspm=1e5, d_init_from_measurement=True, flow_window_s=None, disturbance_rate=False)


class EdoController(Controller):
    """The corrected EDO (see the module docstring). Diagnostics: x2_hat, b_hat, d_hat, s, z2, alpha2,
    alpha2_dot, the integral of z1, sat, input_fault."""

    NAME = "edo"
    diag_names = ("x2_hat_mps", "b_hat_nspm", "d_hat_n", "s_mps", "z2_n", "alpha2_n", "alpha2_dot_nps",
                  "int_z1_ms", "kq_a_hat", "kq_b_hat") + BASE_DIAG

    __slots__ = ("gains", "dp_floor", "m", "A1", "A2", "L", "V01", "V02", "ps", "pt", "beta", "kqv", "Fc", "vs",
                 "G", "w1", "k12", "k11", "k2", "k31", "lam", "lam_i", "c1", "c2", "phi", "c3", "b0",
                 "bmin", "bmax", "dmin", "dmax", "x2h", "bh", "dh", "iz", "d_from_meas", "wv", "xv1", "vv", "av",
                 "flow", "tau_v", "tau_ff", "ov", "ov_v", "k13", "rh")

    def __init__(self, model, gains: EdoGains = EdoGains(), dp_floor_pa: float = 2e5, name: str | None = None,
                 terms: ModelTerms = NO_TERMS, period_s: float = 1e-3):
        """``terms``: the model terms beyond the paper (base.ModelTerms: velocity-lag correction, valve lead,
        overlap compensation); ``period_s`` the nominal period (the flow estimate's reference)."""
        super().__init__(model, name)
        self.gains = gains
        self.dp_floor = float(dp_floor_pa)
        for k in ("m", "A1", "A2", "L", "V01", "V02", "ps", "pt", "beta", "kqv", "Fc", "vs", "G"):
            setattr(self, k, float(getattr(model, k)))
        g = gains
        self.k13 = 0.0
        if g.observer_bandwidth_radps is not None:
            wo = g.observer_bandwidth_radps
            if g.disturbance_rate:  # (s + w_o)^3 = s^3 + (w1/m) s^2 + (k12/m^2) s + k13/m^2
                self.w1 = 3.0 * self.m * wo
                self.k12 = 3.0 * self.m * self.m * wo * wo
                self.k13 = self.m * self.m * wo * wo * wo
            else:
                self.w1 = 2.0 * self.m * wo
                self.k12 = self.m * self.m * wo * wo
        else:
            self.w1 = g.w1_nspm
            self.k12 = g.k12
        self.k11 = g.k11
        self.k2 = g.k2
        self.k31 = g.k31
        self.lam = g.lam_ps
        self.lam_i = g.lam_i_ps2
        self.c1 = g.c1_ps
        self.c2 = g.c2_mps2
        self.phi = g.phi_mps
        self.c3 = g.c3_ps
        self.b0 = g.b0_nspm
        self.bmin, self.bmax, self.dmin, self.dmax = projection_bounds(model, g.b_min_nspm, g.b_max_nspm, g.d_min_n, g.d_max_n)
        if not self.bmin <= self.b0 <= self.bmax:
            from presscontrol.errors import ConfigError

            raise ConfigError([("b0_nspm", self.b0, f"within the projection [{self.bmin:g}, {self.bmax:g}] N s/m")])
        self.d_from_meas = bool(g.d_init_from_measurement)
        self.wv = 0.0 if g.velocity_observer_radps is None else float(g.velocity_observer_radps)
        self.flow = None
        if g.flow_window_s is not None:
            from presscontrol.control.estimators import FlowEstimator

            self.flow = FlowEstimator(model, g.flow_window_s, g.flow_gain_min, g.flow_gain_max,
                                      g.leakage_max_factor * model.null_leakage, dp_floor_pa, period_s)
        self.tau_v, self.tau_ff, self.ov, self.ov_v = terms
        self.xv1 = 0.0
        self.vv = 0.0
        self.av = 0.0
        self.x2h = 0.0
        self.bh = self.b0
        self.dh = 0.0
        self.rh = 0.0
        self.iz = 0.0

    def gap(self) -> None:
        if self.flow is not None:
            self.flow.skip = True

    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        if self.flow is not None:
            self.flow.reset(x1, p1, p2, self.last_u, self.model.null_leakage)
        self.x2h = x2
        self.xv1 = x1
        self.vv = x2
        self.av = 0.0
        self.bh = self.b0
        self.iz = 0.0
        self.rh = 0.0
        if self.d_from_meas:
            # d_hat such that the model acceleration from the measured pressures is the reference acceleration
            pL = self.A1 * p1 - self.A2 * p2
            d = pL + self.G - self.Fc * _tanh(x2 / self.vs) - self.bh * x2 - self.m * a1d
            self.dh = self.dmin if d < self.dmin else (self.dmax if d > self.dmax else d)
        else:
            self.dh = 0.0
        diag = self.diag
        diag[0] = self.x2h
        diag[1] = self.bh
        diag[2] = self.dh
        diag[8] = diag[9] = 1.0

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        m = self.m
        fe = self.flow
        if fe is not None:
            fe.update(x1, p1, p2, self.last_u, dt)
            ka, kb = fe.ka, fe.kb
        else:
            ka = kb = 1.0
        # the velocity estimate's own lag (its design), corrected along the reference's acceleration
        x2 += self.tau_v * a1d
        wv = self.wv
        if wv > 0.0:
            # model-based velocity, replacing x2 in the whole law: a (position, velocity, acceleration-bias) observer, alpha-beta-gamma gains placing all three error
            # poles at r = exp(-wv dt); the bias state removes the velocity offset that a model error would
            # leave (a 2-state version biases v by 2 da/wv until d_hat catches up: 3.9 um in mismatch-II)
            r = math.exp(-wv * dt)
            q = 1.0 - r
            r3 = r * r * r
            q3 = q * q * q
            inn = x1 - self.xv1
            self.xv1 += (1.0 - r3) * inn
            x2 = self.vv + (3.0 * q - 1.0 + r3 - 0.5 * q3) / dt * inn
            self.av += q3 / (2.0 * dt * dt) * inn
        A1 = self.A1
        A2 = self.A2
        bh = self.bh
        dh = self.dh
        pL = A1 * p1 - A2 * p2
        # outer loop
        z1 = x1 - x1d
        ez = x2 - v1d
        lam = self.lam
        lam_i = self.lam_i
        s = ez + lam * z1 + lam_i * self.iz
        xt = x2 - self.x2h
        # adaptation rates of this sample (11) + (25), projection (12) on the rate
        bdot = -(self.k11 / m) * x2 * (xt + s / self.k2)
        if (bh >= self.bmax and bdot > 0.0) or (bh <= self.bmin and bdot < 0.0):
            bdot = 0.0
        rh = self.rh
        ddot = -(self.k12 / m) * xt + rh
        if (dh >= self.dmax and ddot > 0.0) or (dh <= self.dmin and ddot < 0.0):
            ddot = 0.0
        # model acceleration from the measured pressures and the estimates (observer RHS without injection)
        Fc = self.Fc
        vs = self.vs
        G = self.G
        fric = Fc * _tanh(x2 / vs)
        a2h = (pL + G - fric - bh * x2 - dh) / m
        # friction compensation at the desired velocity, with its analytic derivative
        th = _tanh(v1d / vs)
        phi = self.phi
        if phi > 0.0:
            ts = _tanh(s / phi)
            dsw = (1.0 - ts * ts) / phi
        else:
            ts = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            dsw = 0.0
        c1 = self.c1
        c2 = self.c2
        alpha2 = -G + Fc * th + bh * x2 + dh + m * (a1d - lam * ez - lam_i * z1 - c1 * s - c2 * ts)
        sdot = a2h - a1d + lam * ez + lam_i * z1
        alpha2_dot = (Fc * (1.0 - th * th) * a1d / vs + bdot * x2 + bh * a2h + ddot
                      + m * (j1d - lam * (a2h - a1d) - lam_i * ez - (c1 + c2 * dsw) * sdot))
        z2 = pL - alpha2
        # inner loop (33): f1, f2 from the model's volumes (x1 clamped to the stroke)
        L = self.L
        x = 0.0 if x1 < 0.0 else (L if x1 > L else x1)
        beta = self.beta
        h1 = beta / (self.V01 + A1 * x)
        h2 = beta / (self.V02 + A2 * (L - x))
        f1 = A1 * A1 * h1 + A2 * A2 * h2
        num = f1 * x2 + alpha2_dot - self.c3 * z2 - self.k31 * s / (self.k2 * m) + self.tau_ff * (f1 * a1d + bh * j1d)
        if fe is not None:
            # the estimated null leakage's force rate: A1 h1 q_l1 - A2 h2 q_l2, q_li = c_i (ps + pt - 2 p_i)
            pp = self.ps + self.pt
            num -= A1 * h1 * fe.ca * (pp - 2.0 * p1) - A2 * h2 * fe.cb * (pp - 2.0 * p2)
        dpf = self.dp_floor
        if num >= 0.0:
            d3 = self.ps - p1
            d4 = p2 - self.pt
        else:
            d3 = p1 - self.pt
            d4 = self.ps - p2
        g3 = _sqrt(d3 if d3 > dpf else dpf)
        g4 = _sqrt(d4 if d4 > dpf else dpf)
        u = num / (self.kqv * (A1 * h1 * ka * g3 + A2 * h2 * kb * g4))
        ov = self.ov
        if ov != 0.0:
            u += ov * _tanh(v1d / self.ov_v)
        # integrate the states (forward Euler), projection by clamping after the update
        if wv > 0.0:
            # predict the velocity observer: exponential integration of the linearised friction + damping
            # slope (Fc/vs up to 6e5 N s/m: explicit Euler would be unstable at rest) plus the bias state;
            # x2_hat takes the same model increment (not the bias) so that x2~ sees the position corrections
            # and the bias, which d_hat then takes over
            t0 = fric / Fc if Fc != 0.0 else 0.0
            mu = (Fc * (1.0 - t0 * t0) / vs + (bh if bh > 0.0 else 0.0)) * dt / m
            dv = a2h * dt * ((1.0 - math.exp(-mu)) / mu if mu > 1e-9 else 1.0)
            dva = dv + dt * self.av
            self.xv1 += dt * (x2 + 0.5 * dva)
            self.vv = x2 + dva
            self.x2h += dv + dt * self.w1 * xt / m
        else:
            self.x2h += dt * (a2h + self.w1 * xt / m)
        bh += dt * bdot
        self.bh = self.bmin if bh < self.bmin else (self.bmax if bh > self.bmax else bh)
        dh += dt * ddot
        self.dh = self.dmin if dh < self.dmin else (self.dmax if dh > self.dmax else dh)
        k13 = self.k13
        if k13 != 0.0:
            rdot = -(k13 / m) * xt
            # the rate does not wind up against the projection: held while d_hat sits on a bound it pushes past
            if not ((self.dh >= self.dmax and rh + dt * rdot > 0.0) or (self.dh <= self.dmin and rh + dt * rdot < 0.0)):
                self.rh = rh + dt * rdot
            else:
                self.rh = 0.0
        # conditional integration: do not wind the integral further into a saturated command
        um = self.u_max
        if not ((u >= um and z1 < 0.0) or (u <= -um and z1 > 0.0)):
            self.iz += dt * z1
        diag = self.diag
        diag[0] = self.x2h
        diag[1] = self.bh
        diag[2] = self.dh
        diag[3] = s
        diag[4] = z2
        diag[5] = alpha2
        diag[6] = alpha2_dot
        diag[7] = self.iz
        diag[8] = ka
        diag[9] = kb
        return u


__all__ = ["EdoController", "EdoGains", "EDO_PAPER", "projection_bounds", "B_SPREAD"]
