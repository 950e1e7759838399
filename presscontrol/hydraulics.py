"""The hydraulic model of the paper, eqs (1)-(7), written once.

Shared by the simulated plant (:mod:`presscontrol.sim.plant`, which adds only what a controller cannot know)
and the model-based controllers (:mod:`presscontrol.control`). Pure functions of numbers: no I/O, no clock,
no numpy in the per-sample path (plain floats are faster for scalars).

State ``x = [x1, x2, x3, x4] = [position, velocity, p1, p2]`` in m, m/s, Pa, Pa; +x is downwards, x1 = 0 at
the top end stop; chamber 1 is the cap side (area A1), chamber 2 the rod side (A2); the valve command
``u`` is in volts, u > 0 connects supply to chamber 1 and chamber 2 to tank (the ram moves down).

    m x2' = A1 p1 - A2 p2 - b x2 - Fc tanh(x2/v_s) + G - d                      (1), (6)
    V1/beta p1' = -A1 x2 + Q1,    V2/beta p2' = A2 x2 - Q2                        (2)
    V1 = V01 + A1 x1,             V2 = V02 + A2 (L - x1)                          (3)
    Q1 = kqv u [s(u) R(ps - p1) + s(-u) R(p1 - pt)]
    Q2 = kqv u [s(u) R(p2 - pt) + s(-u) R(ps - p2)]                              (4), (5)

R(dp) is the orifice law: sqrt(dp) for dp >= dp_lin, linear (laminar) below so that dQ/dp stays finite, and
odd (reverse flow, -sqrt(-dp)) when the pressure drop reverses. The controllers instead use g3/g4 of (7)
with the square-root argument floored, which keeps f2 > 0 (docs/model.md).
"""

from __future__ import annotations

import math

from presscontrol.params import PressParams

_sqrt = math.sqrt
_tanh = math.tanh


def hydraulic_force_n(p1_pa, p2_pa, area_cap_m2, area_rod_m2):
    """F = A1 p1 - A2 p2 [N]: the force of the oil on the piston, + pressing (+x, downwards); the paper's pL.
    Floats or numpy arrays. The one place the formula is written for the signal ``force_n`` (the pipeline's
    recorded column, the status, ``pressctl watch``/``plot``/``compare``, the metrics, the press cycle)."""
    return area_cap_m2 * p1_pa - area_rod_m2 * p2_pa


def orifice(dp: float, dp_lin: float, inv_sqrt_lin: float) -> float:
    """R(dp): signed square root with a laminar region for |dp| < dp_lin. ``inv_sqrt_lin`` = 1/sqrt(dp_lin)."""
    if dp >= dp_lin:
        return _sqrt(dp)
    if dp <= -dp_lin:
        return -_sqrt(-dp)
    return dp * inv_sqrt_lin


class HydraulicModel:
    """Eqs (1)-(7) with the parameters copied into plain float attributes.

    Build it from the nominal :class:`~presscontrol.params.PressParams` (controllers) or from the plant's
    deviated parameters (simulator, :meth:`with_factors`). Every method is a pure function of its arguments
    and these constants.
    """

    __slots__ = ("m", "A1", "A2", "L", "V01", "V02", "ps", "pt", "beta", "kqv", "b", "Fc", "vs", "g", "G",
                 "dp_lin", "inv_sqrt_lin", "u_max", "valve_wn", "valve_zeta", "valve_lag_s", "overlap_v", "null_leakage")

    def __init__(self, p: PressParams, *, mass_factor=1.0, damping_factor=1.0, bulk_modulus_factor=1.0,
                 coulomb_factor=1.0, flow_gain_factor=1.0, supply_pressure_factor=1.0):
        self.m = p.mass_kg * mass_factor
        self.A1 = p.area_cap_m2
        self.A2 = p.area_rod_m2
        self.L = p.stroke_m
        self.V01 = p.dead_volume_cap_m3
        self.V02 = p.dead_volume_rod_m3
        self.ps = p.supply_pressure_pa * supply_pressure_factor
        self.pt = p.tank_pressure_pa
        self.beta = p.bulk_modulus_pa * bulk_modulus_factor
        self.kqv = p.flow_gain * flow_gain_factor
        self.b = p.viscous_damping_nspm * damping_factor
        self.Fc = p.coulomb_friction_n * coulomb_factor
        self.vs = p.friction_velocity_mps
        self.g = p.gravity_mps2
        self.G = self.m * self.g
        self.dp_lin = p.laminar_dp_pa
        self.inv_sqrt_lin = 1.0 / math.sqrt(p.laminar_dp_pa)
        self.u_max = p.valve_max_v
        # the valve's data sheet (the controllers' knowledge; the simulated valve has its own, plant.valve)
        self.valve_wn = 2.0 * math.pi * p.valve_bandwidth_hz
        self.valve_zeta = p.valve_damping
        self.valve_lag_s = 2.0 * p.valve_damping / self.valve_wn  # low-frequency lag of the 2nd-order spool
        self.overlap_v = p.valve_overlap_v
        self.null_leakage = p.valve_null_leakage

    @classmethod
    def with_factors(cls, p: PressParams, dev) -> "HydraulicModel":
        """The plant's model: nominal parameters times a :class:`~presscontrol.params.Deviations` record."""
        return cls(p, mass_factor=dev.mass_factor, damping_factor=dev.damping_factor,
                   bulk_modulus_factor=dev.bulk_modulus_factor, coulomb_factor=dev.coulomb_factor,
                   flow_gain_factor=dev.flow_gain_factor, supply_pressure_factor=dev.supply_pressure_factor)

    # ---- eq (3)
    def volumes(self, x1: float) -> tuple[float, float]:
        return self.V01 + self.A1 * x1, self.V02 + self.A2 * (self.L - x1)

    # ---- eq (4)/(5): the flows of the plant (orifice law with laminar region and reverse flow)
    def flows(self, u: float, p1: float, p2: float, gain_a: float = 1.0, gain_b: float = 1.0) -> tuple[float, float]:
        """(Q1 into chamber 1, Q2 out of chamber 2) [m^3/s] for spool opening ``u`` [V]."""
        k = self.kqv * u
        dl = self.dp_lin
        il = self.inv_sqrt_lin
        if u >= 0.0:
            return k * gain_a * orifice(self.ps - p1, dl, il), k * gain_b * orifice(p2 - self.pt, dl, il)
        return k * gain_a * orifice(p1 - self.pt, dl, il), k * gain_b * orifice(self.ps - p2, dl, il)

    # ---- eq (1)
    def friction(self, x2: float) -> float:
        """Fc tanh(x2/v_s) [N], the nominal friction law (opposes motion)."""
        return self.Fc * _tanh(x2 / self.vs)

    def hydraulic_force_n(self, p1: float, p2: float) -> float:
        """pL = A1 p1 - A2 p2 [N], the hydraulic force (the paper's virtual control): :func:`hydraulic_force_n`
        with this press's areas."""
        return hydraulic_force_n(p1, p2, self.A1, self.A2)

    # ---- eq (6): the state derivative
    def derivative(self, x1: float, x2: float, p1: float, p2: float, u: float, d: float,
                   friction_n: float | None = None, q1_extra: float = 0.0, q2_extra: float = 0.0,
                   gain_a: float = 1.0, gain_b: float = 1.0) -> tuple[float, float, float, float]:
        """dx/dt of eq (6).

        ``d`` [N] is the lumped disturbance (positive opposes +x). ``friction_n`` [N] is the friction
        magnitude multiplying tanh(x2/v_s) (default the nominal Fc; the plant passes Stribeck/seal friction).
        ``q1_extra``/``q2_extra`` [m^3/s] are flows *into* chambers 1/2 that the nominal model lacks
        (leakage, relief); ``gain_a``/``gain_b`` scale the valve edges of each chamber.
        """
        fc = self.Fc if friction_n is None else friction_n
        V1 = self.V01 + self.A1 * x1
        V2 = self.V02 + self.A2 * (self.L - x1)
        k = self.kqv * u
        dl = self.dp_lin
        il = self.inv_sqrt_lin
        if u >= 0.0:
            q1 = k * gain_a * orifice(self.ps - p1, dl, il)
            q2 = k * gain_b * orifice(p2 - self.pt, dl, il)
        else:
            q1 = k * gain_a * orifice(p1 - self.pt, dl, il)
            q2 = k * gain_b * orifice(self.ps - p2, dl, il)
        a = (self.A1 * p1 - self.A2 * p2 - self.b * x2 - fc * _tanh(x2 / self.vs) + self.G - d) / self.m
        dp1 = self.beta / V1 * (q1 + q1_extra - self.A1 * x2)
        dp2 = self.beta / V2 * (self.A2 * x2 - q2 + q2_extra)
        return x2, a, dp1, dp2

    # ---- eq (7), (29): the controllers' terms, with floored square-root arguments
    def g3(self, positive: bool, p1: float, dp_floor: float) -> float:
        dp = (self.ps - p1) if positive else (p1 - self.pt)
        return _sqrt(dp if dp > dp_floor else dp_floor)

    def g4(self, positive: bool, p2: float, dp_floor: float) -> float:
        dp = (p2 - self.pt) if positive else (self.ps - p2)
        return _sqrt(dp if dp > dp_floor else dp_floor)

    def h(self, x1: float, v_min: float = 1e-6) -> tuple[float, float]:
        """(h1, h2) = (beta/V1, beta/V2) [Pa/m^3], x1 clamped to the stroke and volumes floored at ``v_min``."""
        x = 0.0 if x1 < 0.0 else (self.L if x1 > self.L else x1)
        V1 = self.V01 + self.A1 * x
        V2 = self.V02 + self.A2 * (self.L - x)
        return self.beta / (V1 if V1 > v_min else v_min), self.beta / (V2 if V2 > v_min else v_min)

    def f1(self, x1: float) -> float:
        """f1 = A1^2 h1 + A2^2 h2 [N/m] (eq 29)."""
        h1, h2 = self.h(x1)
        return self.A1 * self.A1 * h1 + self.A2 * self.A2 * h2

    def f2(self, x1: float, p1: float, p2: float, positive: bool, dp_floor: float) -> float:
        """f2 = A1 h1 g3 + A2 h2 g4 [N/(m^3/s)/sqrt(Pa)... i.e. dpL/dt per kqv u] (eq 29), branch by sign of u."""
        h1, h2 = self.h(x1)
        return self.A1 * h1 * self.g3(positive, p1, dp_floor) + self.A2 * h2 * self.g4(positive, p2, dp_floor)

    # ---- bounds of what the press can do (projection bounds of the model-based controllers)
    def force_range(self) -> tuple[float, float]:
        """(lowest, highest) hydraulic force pL = A1 p1 - A2 p2 [N] the press can make: one chamber at supply,
        the other at tank (a relief valve only narrows it)."""
        return self.A1 * self.pt - self.A2 * self.ps, self.A1 * self.ps - self.A2 * self.pt

    def disturbance_bounds(self) -> tuple[float, float]:
        """(d_min, d_max) [N]: the lumped disturbance d of eq (1) (positive opposes +x) that the press can
        balance at rest, pL + G - d = 0 over the force range, widened by the Coulomb friction Fc that can hold
        a load as well. A load outside it cannot be held by the press at all, so a disturbance estimate
        projected onto this range never clips a legitimate load (a pressing force, a workpiece)."""
        lo, hi = self.force_range()
        return lo + self.G - self.Fc, hi + self.G + self.Fc

    # ---- facts used by tests, docs and tuning
    def natural_frequency(self, x1: float) -> float:
        """Hydraulic natural frequency omega_h = sqrt(beta (A1^2/V1 + A2^2/V2) / m) [rad/s]."""
        V1, V2 = self.volumes(x1)
        return math.sqrt(self.beta * (self.A1 ** 2 / V1 + self.A2 ** 2 / V2) / self.m)

    def steady_pressures(self, u: float, v: float, external_n: float = 0.0) -> tuple[float, float]:
        """Chamber pressures in steady motion at velocity ``v`` [m/s] with the valve open at ``u`` (sign only
        matters), from the force balance and the pressure-intensification relation of equal flow gains:
        u > 0: ps - p1 = (A1/A2)^2 (p2 - pt);  u < 0: p1 - pt = (A1/A2)^2 (ps - p2). ``external_n`` is the sum
        of forces other than pressure (gravity, friction, load) acting in +x."""
        r2 = (self.A1 / self.A2) ** 2
        # force balance: A1 p1 - A2 p2 + external = 0
        if u >= 0.0:
            # p1 = ps - r2 (p2 - pt)  ->  A1 (ps - r2 p2 + r2 pt) - A2 p2 + F = 0
            p2 = (self.A1 * (self.ps + r2 * self.pt) + external_n) / (self.A1 * r2 + self.A2)
            p1 = self.ps - r2 * (p2 - self.pt)
        else:
            # p1 = pt + r2 (ps - p2)  ->  A1 (pt + r2 ps - r2 p2) - A2 p2 + F = 0
            p2 = (self.A1 * (self.pt + r2 * self.ps) + external_n) / (self.A1 * r2 + self.A2)
            p1 = self.pt + r2 * (self.ps - p2)
        return p1, p2
