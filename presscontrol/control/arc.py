"""ARC: adaptive robust backstepping control on the load force (Yao's methodology, for this model).

Derivation: ``../shared/notes/control-law.md`` section 4 (docs: the controllers). Everything model-related
comes from :class:`~presscontrol.hydraulics.HydraulicModel` (constants copied into slots, the volume and
orifice expressions inlined for speed). Notation, all SI:

    x3 = A1 p1 - A2 p2                                   hydraulic (load) force [N]
    z1 = x1 - x1d,  z2 = x2 - x2eq = (x2 - v1d) + k1 z1   [m], [m/s]
    alpha2 = m_n x2eq' + b^ x2 + Fc tanh(v1d/v_s) - G_n + d^ - k2s z2      (model compensation + robust)
    z3 = x3 - alpha2                                      [N]
    u  = [f1' x2 + nu_a + nu_s] / (kqv f2'),  f1' = A1^2/V1 + A2^2/V2,  f2' = A1 g3/V1 + A2 g4/V2
    nu_a = (alpha2c' - z2/w3) / beta^,   nu_s = -k3s z3 / beta^
    theta^' = Proj(Gamma tau),  theta = [b, d_n, beta_e],  tau = [-x2 q, -q, w3 nu_a z3]
    q = z2 - w3 z3 (d alpha2/d x2) / m_n                  (the tuning function: essential, see the note)

alpha2c' is analytic: the reference derivatives up to jerk, x1' = x2, the model acceleration x2hat' from the
*measured* pressures and the current estimates, and the (projected) adaptation rates of the same sample.
The valve branch (g3/g4) is chosen from the sign of the numerator (kqv f2' > 0); the square-root arguments
are floored at ``dp_floor_pa``; the command is clamped to +-u_max. No I/O, no clock: a function of numbers.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from presscontrol.control.base import BASE_DIAG, NO_TERMS, Controller, ModelTerms
from presscontrol.control.edo import projection_bounds
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import param

_tanh = math.tanh
_sqrt = math.sqrt


@dataclass(frozen=True)
class ArcGains:
    """ARC gains (control-law note section 4). Defaults: the tuned set, with the same loop bandwidths as the
    tuned EDO (k1 = 150 1/s, k2s = m_n 400 1/s, k3s = 300 1/s, Gamma = diag(1e7, 7e6, 0), w3 = 1e-7).
    ``ARC_SOFT`` is the softer, more robust set (100/300/200)."""

    k1_per_s: float = param(150.0, "1/s", "position error gain k1: z2 = (x2 - v1d) + k1 z1", 0.0, 2000.0, lo_open=True)
    k2_per_s: float = param(400.0, "1/s", "velocity loop rate: the robust gain is k2s = m_n * k2_per_s [N s/m]", 0.0, 5000.0, lo_open=True)
    k3_per_s: float = param(300.0, "1/s", "force loop rate k3s: nu_s = -k3s z3 / beta^ (keep below the valve bandwidth, ~500 rad/s)", 0.0, 5000.0, lo_open=True)
    w3_m_per_n: float = param(1e-7, "m/N", "weight of z3 in the Lyapunov function (1e-6: leakage biases d^; 1e-8: the z2/w3 coupling blows up)", 1e-12, 1e-3)
    gamma_b: float = param(1e7, "N s^2/m^3", "adaptation rate of b^: b^' = -gamma_b x2 q", 0.0, 1e12)
    gamma_d: float = param(7e6, "N/m", "adaptation rate of d^: d^' = -gamma_d q", 0.0, 1e12)
    gamma_beta: float = param(0.0, "Pa/m^3", "adaptation rate of beta^: beta^' = gamma_beta w3 nu_a z3 (0: off; a 0.08 Hz trajectory does not excite it)", 0.0, 1e30)
    b_min_nspm: float | None = param(5e4, "N s/m", "projection bound: lowest b^: 0.5 x the press's b (the declared spread; edo.B_SPREAD); null: 0.5 x press.viscous_damping_nspm", 0.0, 1e8)
    b_max_nspm: float | None = param(2e5, "N s/m", "projection bound: highest b^: 2 x the press's b; null: 2 x press.viscous_damping_nspm", 0.0, 1e8)
    d_min_n: float | None = param(None, "N", "projection bound: lowest d^ (positive d opposes +x; null: from the press, HydraulicModel.disturbance_bounds)", -1e8, 1e8)
    d_max_n: float | None = param(None, "N", "projection bound: highest d^ (null: from the press: A1 ps - A2 pt + G + Fc)", -1e8, 1e8)
    beta_min_pa: float = param(4e8, "Pa", "projection bound: lowest beta^", 1e6, 1e11)
    beta_max_pa: float = param(2.5e9, "Pa", "projection bound: highest beta^", 1e6, 1e11)
    b_init_nspm: float | None = param(None, "N s/m", "b^ at enable (null: the model's b)", 0.0, 1e8)
    beta_init_pa: float | None = param(None, "Pa", "beta^ at enable (null: the model's beta_e)", 1e6, 1e11)
    d_init_from_measurement: bool = param(True, "-", "at enable, preset d^ so that the measured force is explained at zero acceleration (no command jump at rest); false: d^ = 0")
    dp_floor_pa: float = param(2e5, "Pa", "floor of the square-root arguments of g3/g4 (keeps f2' away from 0)", 1.0, 1e7)

    def check(self):
        out = []
        for lo, hi in (("b_min_nspm", "b_max_nspm"), ("d_min_n", "d_max_n"), ("beta_min_pa", "beta_max_pa")):
            if getattr(self, lo) is not None and getattr(self, hi) is not None and getattr(self, lo) >= getattr(self, hi):
                out.append((hi, getattr(self, hi), f"greater than {lo} ({getattr(self, lo):g})"))
        if self.b_init_nspm is not None and ((self.b_min_nspm is not None and self.b_init_nspm < self.b_min_nspm)
                                             or (self.b_max_nspm is not None and self.b_init_nspm > self.b_max_nspm)):
            out.append(("b_init_nspm", self.b_init_nspm, f"within [b_min_nspm, b_max_nspm] = [{self.b_min_nspm:g}, {self.b_max_nspm:g}]"))
        if self.beta_init_pa is not None and not self.beta_min_pa <= self.beta_init_pa <= self.beta_max_pa:
            out.append(("beta_init_pa", self.beta_init_pa, f"within [beta_min_pa, beta_max_pa] = [{self.beta_min_pa:g}, {self.beta_max_pa:g}]"))
        return out


#: the tuned set (the defaults)
ARC_TUNED = ArcGains()
#: the softer set of the note: robust down to a 25 Hz valve, about 20 um on trajectory I
ARC_SOFT = dataclasses.replace(ARC_TUNED, k1_per_s=100.0, k2_per_s=300.0, k3_per_s=200.0)
#: named gain sets, by controller name
ARC_SETS = {"arc": ARC_TUNED, "arc_soft": ARC_SOFT}


class ArcController(Controller):
    """Adaptive robust backstepping controller (see the module docstring for the law).

    States: the estimates b^, d^, beta^ (forward Euler at the measured period, discontinuous projection,
    clamped to the bounds after each step). ``reset`` starts b^, beta^ from their initial values and presets
    d^ so that the measured force is explained at zero acceleration: enabling at rest, with the reference at
    the measured position, gives z3 = 0 and u ~ 0 V."""

    NAME = "arc"
    diag_names = ("b_hat_nspm", "d_hat_n", "beta_hat_pa", "z2_mps", "z3_n", "alpha2_n", "alpha2_dot_nps") + BASE_DIAG

    __slots__ = ("gains",
                 # model constants (copied from HydraulicModel)
                 "m", "A1", "A2", "L", "V01", "V02", "ps", "pt", "kqv", "Fc", "vs", "G", "v_min",
                 # gains
                 "k1", "k2s", "k3s", "w3", "gb", "gd", "gbeta", "bmin", "bmax", "dmin", "dmax",
                 "betamin", "betamax", "dp_floor", "b0", "beta0", "d_preset",
                 # states
                 "b_hat", "d_hat", "beta_hat",
                 # declared model terms (base.ModelTerms)
                 "tau_v", "tau_ff", "ov", "ov_v")

    def __init__(self, model: HydraulicModel, gains: ArcGains | None = None, name: str | None = None,
                 terms: ModelTerms = NO_TERMS):
        """``terms``: the declared model terms beyond the law (base.ModelTerms): velocity-lag correction,
        valve lead, overlap compensation, as in the EDO."""
        super().__init__(model, name)
        self.tau_v, self.tau_ff, self.ov, self.ov_v = terms
        g = ARC_TUNED if gains is None else gains
        self.gains = g
        self.m = model.m
        self.A1 = model.A1
        self.A2 = model.A2
        self.L = model.L
        self.V01 = model.V01
        self.V02 = model.V02
        self.ps = model.ps
        self.pt = model.pt
        self.kqv = model.kqv
        self.Fc = model.Fc
        self.vs = model.vs
        self.G = model.G
        self.v_min = 1e-6  # the volume floor of HydraulicModel.h
        self.k1 = g.k1_per_s
        self.k2s = model.m * g.k2_per_s
        self.k3s = g.k3_per_s
        self.w3 = g.w3_m_per_n
        self.gb = g.gamma_b
        self.gd = g.gamma_d
        self.gbeta = g.gamma_beta
        self.bmin, self.bmax, self.dmin, self.dmax = projection_bounds(model, g.b_min_nspm, g.b_max_nspm, g.d_min_n, g.d_max_n)
        self.betamin, self.betamax = g.beta_min_pa, g.beta_max_pa
        self.dp_floor = g.dp_floor_pa
        self.b0 = _clamp(model.b if g.b_init_nspm is None else g.b_init_nspm, self.bmin, self.bmax)
        self.beta0 = _clamp(model.beta if g.beta_init_pa is None else g.beta_init_pa, self.betamin, self.betamax)
        self.d_preset = g.d_init_from_measurement
        self.b_hat = self.b0
        self.d_hat = 0.0
        self.beta_hat = self.beta0
        self._write_diag(0.0, 0.0, 0.0)

    # ------------------------------------------------------------------------------------------------
    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        self.b_hat = self.b0
        self.beta_hat = self.beta0
        self.d_hat = 0.0
        if self.d_preset:
            # the measured force explained by the model with zero actual acceleration (the ram is taken as
            # not accelerating at enable; static friction is whatever the pressures show): x2hat' = 0 with
            # the friction form that alpha2 compensates. Then z3 at enable is only the real tracking demand
            # -m_n (a1d - k1 (x2 - v1d)) + k2s z2, which is 0 at rest with the reference at the measurement.
            x3 = self.A1 * p1 - self.A2 * p2
            self.d_hat = _clamp(x3 + self.G - self.b_hat * x2 - self.Fc * _tanh(v1d / self.vs), self.dmin, self.dmax)
        z2 = (x2 - v1d) + self.k1 * (x1 - x1d)
        alpha2 = (self.m * (a1d - self.k1 * (x2 - v1d)) + self.b_hat * x2 + self.Fc * _tanh(v1d / self.vs)
                  - self.G + self.d_hat - self.k2s * z2)
        self._write_diag(0.0, 0.0, alpha2)

    def _write_diag(self, z2, z3, alpha2):
        d = self.diag
        d[0] = self.b_hat
        d[1] = self.d_hat
        d[2] = self.beta_hat
        d[3] = z2
        d[4] = z3
        d[5] = alpha2
        d[6] = 0.0

    # ------------------------------------------------------------------------------------------------
    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        m = self.m
        x2 += self.tau_v * a1d  # the velocity estimate's own lag, along the reference acceleration
        A1 = self.A1
        A2 = self.A2
        k1 = self.k1
        k2s = self.k2s
        w3 = self.w3
        vs = self.vs
        Fc = self.Fc
        bh = self.b_hat
        dh = self.d_hat
        betah = self.beta_hat

        # volumes (HydraulicModel.h without beta: x1 clamped to the stroke, volumes floored)
        L = self.L
        x = 0.0 if x1 < 0.0 else (L if x1 > L else x1)
        V1 = self.V01 + A1 * x
        V2 = self.V02 + A2 * (L - x)
        vmin = self.v_min
        iV1 = 1.0 / (V1 if V1 > vmin else vmin)
        iV2 = 1.0 / (V2 if V2 > vmin else vmin)

        x3 = A1 * p1 - A2 * p2
        z1 = x1 - x1d
        ev = x2 - v1d
        z2 = ev + k1 * z1
        th = _tanh(v1d / vs)
        alpha2 = m * (a1d - k1 * ev) + bh * x2 + Fc * th - self.G + dh - k2s * z2
        z3 = x3 - alpha2
        da_dx2 = bh - m * k1 - k2s
        q = z2 - w3 * z3 * da_dx2 / m

        # adaptation rates, discontinuous projection (the rates that are applied enter alpha2c')
        rb = -self.gb * x2 * q
        if (bh >= self.bmax and rb > 0.0) or (bh <= self.bmin and rb < 0.0):
            rb = 0.0
        rd = -self.gd * q
        if (dh >= self.dmax and rd > 0.0) or (dh <= self.dmin and rd < 0.0):
            rd = 0.0

        # model acceleration from the measured pressures and the current estimates (no differentiation)
        x2hat_dot = (x3 - bh * x2 - Fc * _tanh(x2 / vs) + self.G - dh) / m
        alpha2_dot_c = (m * (j1d + k1 * a1d) + Fc * (1.0 - th * th) * a1d / vs
                        + k2s * (a1d - k1 * ev) + da_dx2 * x2hat_dot + x2 * rb + rd)

        nu_a = (alpha2_dot_c - z2 / w3) / betah
        f1p = A1 * A1 * iV1 + A2 * A2 * iV2
        # the feed-forward's valve lead: tau (d/dt of the command's reference part) ~ tau (f1' a1d + b^ j1d / beta^)
        num = f1p * x2 + nu_a - self.k3s * z3 / betah + self.tau_ff * (f1p * a1d + bh * j1d / betah)

        # valve branch from the sign of the numerator (kqv f2' > 0), floored square-root arguments
        fl = self.dp_floor
        if num >= 0.0:
            d3 = self.ps - p1
            d4 = p2 - self.pt
        else:
            d3 = p1 - self.pt
            d4 = self.ps - p2
        f2 = A1 * _sqrt(d3 if d3 > fl else fl) * iV1 + A2 * _sqrt(d4 if d4 > fl else fl) * iV2
        u = num / (self.kqv * f2)
        if self.ov != 0.0:
            u += self.ov * _tanh(v1d / self.ov_v)
        if u - u != 0.0:  # only from overflowing extreme inputs: leave the states alone (base reports it)
            return u

        # integrate the estimates (forward Euler), clamp to the bounds (a stall's period is clamped by the
        # pipeline's stall policy, the same for every controller)
        self.b_hat = _clamp_keep(bh + rb * dt, self.bmin, self.bmax, bh)
        self.d_hat = _clamp_keep(dh + rd * dt, self.dmin, self.dmax, dh)
        gbeta = self.gbeta
        if gbeta != 0.0:
            rbeta = gbeta * w3 * nu_a * z3
            if not ((betah >= self.betamax and rbeta > 0.0) or (betah <= self.betamin and rbeta < 0.0)):
                self.beta_hat = _clamp_keep(betah + rbeta * dt, self.betamin, self.betamax, betah)

        diag = self.diag
        diag[0] = self.b_hat
        diag[1] = self.d_hat
        diag[2] = self.beta_hat
        diag[3] = z2
        diag[4] = z3
        diag[5] = alpha2
        diag[6] = alpha2_dot_c
        return u


def _clamp(v, lo, hi):
    return lo if v < lo else (hi if v > hi else v)


def _clamp_keep(v, lo, hi, old):
    """Clamp ``v`` to [lo, hi]; a NaN (only from overflowing extreme inputs) keeps ``old``."""
    if v > hi:
        return hi
    if v >= lo:
        return v
    if v < lo:
        return lo
    return old
