"""The baseline force loop: PI on the force error with model feed-forward (used by the PID's force variant).

    u = u_ff + Kp (Fd - F) + ui,     u_ff = (f1 x2 + Fd') / (kqv f2)
    dui/dt = Ki (Fd - F)   only while this loop produces the command (conditional integration), |ui| <= limit

F = A1 p1 - A2 p2. The feed-forward is the same model term the EDO's inner loop uses (the flow that the ram's
motion takes plus the flow that the force rate needs), so the comparison with the EDO is about the feedback
only. Kp = w_c / (kqv f2) at the design force (mid-stroke, valve opening towards pressing), Ki = ratio w_c Kp:
with the EDO's c3 = 300 1/s as w_c both loops have the same crossover. Handovers to and from this loop are
min/max selections of continuous commands (:mod:`~presscontrol.control.force`), so ui needs no preset; it
keeps its value while another loop acts.
"""

from __future__ import annotations


class ForcePi:
    __slots__ = ("model", "kp", "ki", "ilim", "ui", "dp_floor")

    def __init__(self, model, force_params, dp_floor_pa: float = 2e5):
        fp = force_params
        self.model = model
        self.dp_floor = float(dp_floor_pa)
        x = 0.5 * model.L
        p1 = min(max((fp.pi_design_force_n + model.A2 * 1e6) / model.A1, 1e6), 0.9 * model.ps)
        kf = model.kqv * model.f2(x, p1, 1e6, True, self.dp_floor)
        self.kp = fp.pi_bandwidth_radps / kf
        self.ki = fp.pi_integral_ratio * fp.pi_bandwidth_radps * self.kp
        self.ilim = float(fp.pi_integral_limit_v)
        self.ui = 0.0

    def u(self, x1, x2, p1, p2, F, fd, fd_dot) -> float:
        m = self.model
        ff = m.f1(x1) * x2 + fd_dot
        uff = ff / (m.kqv * m.f2(x1, p1, p2, ff >= 0.0, self.dp_floor))
        return uff + self.kp * (fd - F) + self.ui

    def integrate(self, F, fd, dt, u, u_max) -> None:
        e = fd - F
        if (u >= u_max and e > 0.0) or (u <= -u_max and e < 0.0):
            return
        ui = self.ui + self.ki * e * (dt if dt < 0.01 else 0.01)
        lim = self.ilim
        self.ui = lim if ui > lim else (-lim if ui < -lim else ui)


__all__ = ["ForcePi"]
