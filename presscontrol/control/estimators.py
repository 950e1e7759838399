"""Estimators shared by the controllers: the velocity from the displacement signal.

The paper's rig differentiates the position signal; so do we: a backward difference of the (quantised)
position over the *measured* period, through a 2nd-order Butterworth low-pass (bilinear transform with
pre-warping). The filter coefficients are designed for the period in use and kept through ordinary jitter
(changing them every sample would itself inject noise: 2 % on a ramp with 5 % jitter); they are redesigned
only when the period stays more than 25 % away for ``REDESIGN_AFTER`` samples in a row (a different loop
rate). A single long period (a stall) is differenced over its true length (the average velocity over the
gap) through the unchanged filter.

The estimate's low-frequency lag is part of the design: :meth:`VelocityEstimator.group_delay_s` = dt/2 (the
backward difference) + sqrt(2)/(2 pi fc) (the Butterworth's group delay at DC), about 2.75 ms at 100 Hz and
1 kHz; model-based controllers correct the velocity by it (x2 + tau a1d) instead of a tuned constant. At 100 Hz the group delay is about 2 ms and
the noise of a 1 um quantised signal differentiated at 1 kHz drops to ~7e-5 m/s rms (control-law.md section 9).
Pure numbers: no clock, no I/O.
"""

from __future__ import annotations

import math

_SQRT2 = math.sqrt(2.0)


def butterworth2(cutoff_hz: float, dt_s: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the discrete 2nd-order Butterworth low-pass y = (b0 + b1 z^-1 + b2 z^-2) /
    (1 + a1 z^-1 + a2 z^-2) x; the cutoff is capped at 0.45 of the sampling rate."""
    wc = cutoff_hz * dt_s
    if wc > 0.45:
        wc = 0.45
    K = math.tan(math.pi * wc)
    K2 = K * K
    n = 1.0 / (1.0 + _SQRT2 * K + K2)
    b0 = K2 * n
    return b0, 2.0 * b0, b0, 2.0 * (K2 - 1.0) * n, (1.0 - _SQRT2 * K + K2) * n


#: consecutive samples at a period more than 25 % off the design before the filter is redesigned
REDESIGN_AFTER = 20


def group_delay_s(cutoff_hz: float, dt_s: float) -> float:
    """Low-frequency lag [s] of the estimate behind the true velocity: dt/2 of the backward difference plus
    the DC group delay of the bilinear 2nd-order Butterworth (sqrt(2)/w_c of the pre-warped analogue
    prototype, w_c = tan(pi fc dt) 2/dt; the bilinear map itself adds nothing at DC)."""
    wc = cutoff_hz * dt_s
    if wc > 0.45:
        wc = 0.45
    w_analog = 2.0 / dt_s * math.tan(math.pi * wc)
    return 0.5 * dt_s + _SQRT2 / w_analog


class VelocityEstimator:
    """x2 from x1: backward difference over the measured dt, then a 2nd-order Butterworth low-pass.

    ``update(x1_m, dt_s) -> v [m/s]``. A non-finite position or dt <= 0 holds the last estimate (and the last
    position) and sets ``fault`` = 1 until the next good sample; the filter never takes a NaN.
    """

    __slots__ = ("cutoff_hz", "v", "fault", "_x", "_dt", "_b0", "_b1", "_b2", "_a1", "_a2", "_s1", "_s2", "_off")

    def __init__(self, cutoff_hz: float = 100.0, dt_s: float = 1e-3):
        self.cutoff_hz = float(cutoff_hz)
        self._off = 0
        self._dt = -1.0
        self._set_dt(dt_s)
        self.reset(0.0)

    def _set_dt(self, dt):
        self._b0, self._b1, self._b2, self._a1, self._a2 = butterworth2(self.cutoff_hz, dt)
        self._dt = dt

    def group_delay_s(self) -> float:
        """The estimate's low-frequency lag [s] at the designed period (module docstring)."""
        return group_delay_s(self.cutoff_hz, self._dt)

    def reset(self, x1_m: float, v_mps: float = 0.0) -> None:
        """Start at position ``x1_m`` with the filter in steady state at ``v_mps`` (0: at rest)."""
        self._x = float(x1_m) if x1_m - x1_m == 0.0 else 0.0
        v = float(v_mps) if v_mps - v_mps == 0.0 else 0.0
        self.v = v
        self.fault = 0.0
        self._s2 = (self._b2 - self._a2) * v
        self._s1 = (self._b1 - self._a1) * v + self._s2

    def update(self, x1_m: float, dt_s: float) -> float:
        if (x1_m - x1_m != 0.0) or not (dt_s > 0.0) or (dt_s - dt_s != 0.0):
            self.fault = 1.0
            return self.v
        self.fault = 0.0
        d = dt_s - self._dt
        if d > 0.25 * self._dt or d < -0.25 * self._dt:
            self._off += 1
            if self._off >= REDESIGN_AFTER:
                self._set_dt(dt_s)
                self._off = 0
        else:
            self._off = 0
        raw = (x1_m - self._x) / dt_s
        self._x = x1_m
        y = self._b0 * raw + self._s1
        self._s1 = self._b1 * raw - self._a1 * y + self._s2
        self._s2 = self._b2 * raw - self._a2 * y
        self.v = y
        return y




class FlowEstimator:
    """Online estimate of the valve's flow gain per chamber (edge pair) and of its null leakage, from the two
    pressure equations (2) of the model, which the EDO's mechanical-side observer cannot see.

    Over each sample interval, for chamber 1 (cap) and chamber 2 (rod), the oil balance

        (V1/beta) dp1 + A1 dx1 = theta_a kqv int(ue g3) + c_a int(ps + pt - 2 p1)            [m^3]
        A2 dx1 - (V2/beta) dp2 = theta_b kqv int(ue g4) - c_b int(ps + pt - 2 p2)

    is a linear regression in (theta, c): theta the edge pair's flow gain over the model's kqv, c the laminar
    null-leakage conductance (flow into chamber i = c (ps + pt - 2 p_i)). The left side uses the position
    DIFFERENCE (no velocity estimate, so no filter lag) and measured pressures; ue is the effective spool
    opening: the command applied over the interval through the valve data sheet's lag (a first-order lag of
    2 zeta/w_n, averaged over the interval) and dead band (overlap). It is solved by exponentially weighted
    least squares whose forgetting is proportional to the excitation: a sample forgets dt/window_s of the
    past times min(1, (r/r_ref)^2), r the flow regressor and r_ref its value at 0.5 V and ps/2; at rest the
    flow gain is therefore held (nothing to learn it from), not forgotten. The sums start from a prior worth
    0.1 s of well-excited data at theta = 1 and c = the data sheet's leakage. Projection: theta in
    [theta_min, theta_max] (the declared spread of the valve's flow gain), c in [0, c_max]; a clipped
    parameter is held at the bound and the other re-solved given it.

    Per sample: a few dozen float operations and two square roots (no allocation). ``update(x1, p1, p2,
    u_applied, dt)`` takes the command that was applied over the interval since the previous call; after
    ``skip = True`` (the pipeline's stall policy, via the controller's ``gap()``) the next call only
    re-anchors at its sample.
    """

    __slots__ = ("A1", "A2", "L", "V01", "V02", "ps", "pt", "ibeta", "kqv", "floor", "tau", "ov", "window",
                 "lo", "hi", "cmax", "r_ref2", "l_ref2", "prior", "spool", "x1", "p1", "p2",
                 "ka", "kb", "ca", "cb", "Sa", "Sb", "skip", "_dt_a", "_a", "_avg")

    def __init__(self, model, window_s: float, theta_min: float, theta_max: float, leak_max: float,
                 dp_floor_pa: float = 2e5, dt_s: float = 1e-3):
        self.A1, self.A2, self.L = model.A1, model.A2, model.L
        self.V01, self.V02 = model.V01, model.V02
        self.ps, self.pt = model.ps, model.pt
        self.ibeta = 1.0 / model.beta
        self.kqv = model.kqv
        self.floor = float(dp_floor_pa)
        self.tau = model.valve_lag_s
        self.ov = model.overlap_v
        self.window = float(window_s)
        self.lo, self.hi = float(theta_min), float(theta_max)
        self.cmax = float(leak_max)
        r_ref = model.kqv * 0.5 * math.sqrt(0.5 * (model.ps - model.pt)) * dt_s
        self.r_ref2 = r_ref * r_ref
        l_ref = (model.ps - model.pt) * dt_s
        self.l_ref2 = l_ref * l_ref
        self.prior = 0.1 / dt_s  # samples' worth of prior information
        self._dt_a = -1.0  # the period the lag's coefficients below are for
        self._a = self._avg = 0.0
        self.Sa = [0.0] * 5  # rr, rl, ll, ry, ly
        self.Sb = [0.0] * 5
        self.reset(0.0, 0.0, 0.0, 0.0, model.null_leakage)

    def reset(self, x1, p1, p2, u0=0.0, leak=None) -> None:
        """Start at the measurement with theta = 1 and c = ``leak`` (None: keep the present c's start)."""
        self.x1, self.p1, self.p2 = x1, p1, p2
        self.spool = u0
        self.skip = False
        c0 = self.cmax / 3.0 if leak is None else min(max(float(leak), 0.0), self.cmax)
        self.ka = self.kb = 1.0
        self.ca = self.cb = c0
        n = self.prior
        for S in (self.Sa, self.Sb):
            S[0] = n * self.r_ref2
            S[1] = 0.0
            S[2] = n * self.l_ref2
            S[3] = n * self.r_ref2 * 1.0
            S[4] = n * self.l_ref2 * c0

    def _solve(self, S, th, c):
        rr, rl, ll, ry, ly = S
        det = rr * ll - rl * rl
        cmax = self.cmax
        if cmax > 0.0 and det > 1e-12 * rr * ll:
            th = (ry * ll - ly * rl) / det
            c = (ly * rr - ry * rl) / det
            if c < 0.0 or c > cmax:
                c = 0.0 if c < 0.0 else cmax
                th = (ry - c * rl) / rr
        elif rr > 0.0:
            c = 0.0 if cmax <= 0.0 else c
            th = (ry - c * rl) / rr
        if th < self.lo or th > self.hi:
            th = self.lo if th < self.lo else self.hi
            if cmax > 0.0 and ll > 0.0:
                c = (ly - th * rl) / ll
                c = 0.0 if c < 0.0 else (cmax if c > cmax else c)
        return th, c

    def update(self, x1, p1, p2, u, dt) -> None:
        if self.skip:  # after a gap (a stall): re-anchor at this sample, learn nothing from the gap
            self.skip = False
            self.x1, self.p1, self.p2 = x1, p1, p2
            self.spool = u
            return
        # the spool over the interval: first-order lag of the data sheet, its interval average, the dead band
        s0 = self.spool
        tau = self.tau
        if tau > 0.0:
            if dt != self._dt_a:
                self._dt_a = dt
                self._a = math.exp(-dt / tau)
                self._avg = (tau / dt) * (1.0 - self._a)
            d0 = s0 - u
            self.spool = u + d0 * self._a
            avg = u + d0 * self._avg
        else:
            self.spool = avg = u
        ov = self.ov
        ue = avg - ov if avg > ov else (avg + ov if avg < -ov else 0.0)
        p1o, p2o, x1o = self.p1, self.p2, self.x1
        ps, pt, fl = self.ps, self.pt, self.floor
        if ue >= 0.0:
            d3 = ps - p1o
            d4 = p2o - pt
        else:
            d3 = p1o - pt
            d4 = ps - p2o
        k = self.kqv * ue * dt
        ra = k * math.sqrt(d3 if d3 > fl else fl)
        rb = k * math.sqrt(d4 if d4 > fl else fl)
        la = (ps + pt - 2.0 * p1o) * dt
        lb = -(ps + pt - 2.0 * p2o) * dt
        A1, A2, L = self.A1, self.A2, self.L
        dx = x1 - x1o
        xm = 0.5 * (x1 + x1o)
        xm = 0.0 if xm < 0.0 else (L if xm > L else xm)
        ya = (self.V01 + A1 * xm) * self.ibeta * (p1 - p1o) + A1 * dx
        yb = A2 * dx - (self.V02 + A2 * (L - xm)) * self.ibeta * (p2 - p2o)
        self.x1, self.p1, self.p2 = x1, p1, p2
        g = dt / self.window
        _accumulate(self.Sa, ra, la, ya, g, self.r_ref2)
        _accumulate(self.Sb, rb, lb, yb, g, self.r_ref2)
        self.ka, self.ca = self._solve(self.Sa, self.ka, self.ca)
        self.kb, self.cb = self._solve(self.Sb, self.kb, self.cb)


def _accumulate(S, r, l, y, g, r_ref2):
    """One sample into the weighted sums S = [rr, rl, ll, ry, ly], forgetting g min(1, r^2/r_ref^2) of them."""
    w = r * r / r_ref2
    f = 1.0 - g * (w if w < 1.0 else 1.0)
    S[0] = f * S[0] + r * r
    S[1] = f * S[1] + r * l
    S[2] = f * S[2] + l * l
    S[3] = f * S[3] + r * y
    S[4] = f * S[4] + l * y


__all__ = ["VelocityEstimator", "FlowEstimator", "butterworth2", "group_delay_s", "REDESIGN_AFTER"]
