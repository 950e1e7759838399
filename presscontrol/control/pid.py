"""PID baselines: the paper's (39) and (40), and (39) with velocity feed-forward (the fair baseline).

    e = x1d - x1 [m],  e' = v1d - x2 [m/s]
    u = sat_{+-u_max}( Kp e + Ki int(e) + Kd e' [+ u_ff] ),   u_ff = v1d / Kv(sign v1d)

Positive error (the ram above, i.e. at smaller x than, the reference) gives a positive command, which opens
supply to the cap side and moves the ram in +x. Anti-windup by conditional integration: the integral does not
move while the output is saturated and the error would drive it further into saturation; the integral term
is also limited to +-``integral_limit_v``. Bumpless enable and switch: the integral term is preset so that the
first command equals the command in force (0 V at enable at rest; the previous controller's command at a switch
in motion, feed-forward included).

The law's e is the paper's x1d - x1; the diagnostic recorded as ``e_m`` is x1 - x1d, the sign ``e_m`` has in
every file and in the pipeline's own column (docs/signals.md).

Kv is the steady velocity per volt of the valve plus cylinder, Kv = kqv sqrt(dp)/A per direction, computed by
default from the nominal model (:func:`model_velocity_gains`): about 0.028 m/s/V extending (+x, cap side fed)
and 0.021 m/s/V retracting, where pressure intensification leaves only ps - p2 ~ 3 MPa across the P-B edge.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from presscontrol.control.base import BASE_DIAG, NO_TERMS, Controller, ModelTerms
from presscontrol.hydraulics import HydraulicModel
from presscontrol.params import param


@dataclass(frozen=True)
class PidGains:
    """PID gains. Defaults: the paper's simulation gains (39); ``PID_40`` is (40), ``PID_FF`` is (39) with
    velocity feed-forward."""

    kp_v_per_m: float = param(2300.0, "V/m", "proportional gain Kp on e = x1d - x1", 0.0, 1e7)
    ki_v_per_m_s: float = param(100.0, "V/(m s)", "integral gain Ki", 0.0, 1e9)
    kd_v_s_per_m: float = param(10.0, "V s/m", "derivative gain Kd on e' = v1d - x2 (x2: the velocity estimate)", 0.0, 1e5)
    feedforward: bool = param(False, "-", "add the velocity feed-forward u_ff = v1d / Kv (not in the paper; the fair baseline)")
    kv_extend_mps_per_v: float | None = param(None, "m/s/V", "velocity gain for v1d > 0 (extending, +x); null: from the model at ff_design_speed_mps", 1e-6, 10.0)
    kv_retract_mps_per_v: float | None = param(None, "m/s/V", "velocity gain for v1d < 0 (retracting); null: from the model at ff_design_speed_mps", 1e-6, 10.0)
    ff_design_speed_mps: float = param(0.0314, "m/s", "speed at which the model's Kv defaults are computed (trajectory I peak: 60 mm * pi/6 1/s)", 1e-5, 10.0)
    integral_limit_v: float = param(10.0, "V", "the integral term Ki int(e) is limited to +- this", 0.0, 100.0)


PID_39 = PidGains()
PID_40 = dataclasses.replace(PID_39, kp_v_per_m=1800.0, ki_v_per_m_s=300.0, kd_v_s_per_m=10.0)
PID_FF = dataclasses.replace(PID_39, feedforward=True)
#: named gain sets, by controller name
PID_SETS = {"pid": PID_39, "pid_e": PID_40, "pid_ff": PID_FF}


def model_velocity_gains(model: HydraulicModel, speed: float) -> tuple[float, float]:
    """(Kv extending, Kv retracting) [m/s/V] of valve plus cylinder in steady motion at ``speed`` [m/s],
    d = 0: Kv = kqv sqrt(dp)/A with the chamber pressures from the model's force balance and pressure
    intensification (:meth:`HydraulicModel.steady_pressures`)."""
    v = abs(speed)
    floor = model.dp_lin
    # extending (u > 0): gravity helps, damping and friction oppose
    p1, _ = model.steady_pressures(1.0, v, model.G - model.b * v - model.friction(v))
    kv_ext = model.kqv * math.sqrt(max(model.ps - p1, floor)) / model.A1
    # retracting (u < 0): gravity, damping and friction all oppose
    _, p2 = model.steady_pressures(-1.0, -v, model.G + model.b * v + model.friction(v))
    kv_ret = model.kqv * math.sqrt(max(model.ps - p2, floor)) / model.A2
    return kv_ext, kv_ret


class PidController(Controller):
    """PID (39)/(40) with conditional-integration anti-windup, optionally with velocity feed-forward."""

    NAME = "pid"
    diag_names = ("e_m", "u_i_v", "u_ff_v") + BASE_DIAG

    __slots__ = ("gains", "kp", "ki", "kd", "ff", "ikv_ext", "ikv_ret", "ilim", "ui", "tau_v", "tau_ff", "ov", "ov_v")

    def __init__(self, model: HydraulicModel, gains: PidGains | None = None, name: str | None = None,
                 terms: ModelTerms = NO_TERMS):
        """``terms`` (base.ModelTerms; with feed-forward only): the velocity-lag correction of the Kd term,
        the valve lead tau_ff a1d / Kv and the overlap compensation of the feed-forward."""
        super().__init__(model, name)
        g = PID_39 if gains is None else gains
        self.gains = g
        self.kp = g.kp_v_per_m
        self.ki = g.ki_v_per_m_s
        self.kd = g.kd_v_s_per_m
        self.ff = bool(g.feedforward)
        kv_ext, kv_ret = model_velocity_gains(model, g.ff_design_speed_mps)
        if g.kv_extend_mps_per_v is not None:
            kv_ext = g.kv_extend_mps_per_v
        if g.kv_retract_mps_per_v is not None:
            kv_ret = g.kv_retract_mps_per_v
        self.ikv_ext = 1.0 / kv_ext
        self.ikv_ret = 1.0 / kv_ret
        self.ilim = g.integral_limit_v
        self.ui = 0.0
        self.tau_v, self.tau_ff, self.ov, self.ov_v = terms if self.ff else NO_TERMS

    @property
    def kv(self) -> tuple[float, float]:
        """(Kv extending, Kv retracting) [m/s/V] in use."""
        return 1.0 / self.ikv_ext, 1.0 / self.ikv_ret

    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        """Bumpless: preset the integral term (within +-integral_limit_v) so that the command right after the
        reset equals the command in force, ``self.last_u`` (``u0`` of reset: 0 V at enable, the previous
        controller's command at a switch):

            ui = u0 - (Kp e + u_ff(x2)),   u_ff(x2) = x2 / Kv(sign x2)  (0 without feed-forward)

        i.e. the velocity terms (Kd v1d and the feed-forward) are counted at the ram's measured velocity x2, not
        at v1d: switching in motion (x2 ~ v1d) the first command equals u0 up to (Kd + 1/Kv)(v1d - x2), a few
        mV of velocity noise; enabling at rest with a moving reference (x2 = 0) the integral does not cancel
        the reference's velocity demand, which would otherwise stay as a following error for Kp/Ki = 23 s, and
        the command steps to Kd v1d + u_ff(v1d) as it must.
        Enabling at rest with the reference at rest gives 0 V (the integral cancels the position term).
        Switching in motion to PID (39) without feed-forward, the integral carries the velocity demand and
        hands it to the P term (the following error) over Kp/Ki = 23 s. Without integral action (Ki = 0)
        there is nothing to preset and the command steps to the PID's own value."""
        e = x1d - x1
        uff = v1d * (self.ikv_ext if v1d > 0.0 else self.ikv_ret) if self.ff else 0.0
        uff_x = x2 * (self.ikv_ext if x2 > 0.0 else self.ikv_ret) if self.ff else 0.0
        self.ui = 0.0
        if self.ki > 0.0:
            ui = self.last_u - (self.kp * e + uff_x)
            lim = self.ilim
            self.ui = lim if ui > lim else (-lim if ui < -lim else ui)
        d = self.diag
        d[0] = -e  # recorded as e_m = x1 - x1d, the sign of every other e_m (the law's e is x1d - x1)
        d[1] = self.ui
        d[2] = uff

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        e = x1d - x1
        if self.ff:
            x2 += self.tau_v * a1d
            uff = (v1d + self.tau_ff * a1d) * (self.ikv_ext if v1d > 0.0 else self.ikv_ret)
            if self.ov != 0.0:
                uff += self.ov * math.tanh(v1d / self.ov_v)
        else:
            uff = 0.0
        up = self.kp * e + self.kd * (v1d - x2) + uff
        ui = self.ui
        umax = self.u_max
        u_old = up + ui
        # conditional integration: not while saturated with the error pushing further out
        if not ((u_old >= umax and e > 0.0) or (u_old <= -umax and e < 0.0)):
            ui += self.ki * e * dt  # a stall's dt is clamped by the pipeline
            lim = self.ilim
            ui = lim if ui > lim else (-lim if ui < -lim else ui)
            self.ui = ui
        d = self.diag
        d[0] = -e  # recorded as e_m = x1 - x1d, the sign of every other e_m (the law's e is x1d - x1)
        d[1] = ui
        d[2] = uff
        return up + ui
