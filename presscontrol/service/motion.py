"""References the daemon needs beyond :mod:`presscontrol.trajectory`: a hold whose position can be moved
without allocating (bumpless enable), and an online jerk-limited velocity profile (jog, controlled stop).

Pure numbers: no clock, no I/O. Both follow the Trajectory interface ``eval(t_s) -> (x, v, a, j)``.
"""

from __future__ import annotations

import math

from presscontrol.trajectory import Trajectory


class MutableHold(Trajectory):
    """Hold at ``x`` (set the attribute in place; no allocation). While the axis is disabled the daemon sets
    ``x`` to the measured position every cycle, so that the enable starts holding exactly where the ram is."""

    __slots__ = ("x",)

    def __init__(self, x_m: float = 0.0):
        self.x = float(x_m)
        self.start_m = self.end_m = self.x
        self.duration_s = 0.0

    def eval(self, t_s):
        return self.x, 0.0, 0.0, 0.0


class VelocityProfile(Trajectory):
    """Follows a target velocity with |a| <= a_max and |j| <= j_max, integrated once per ``eval`` (the loop
    calls it once per cycle with increasing time). The acceleration asked for is the largest one from which
    the target velocity can still be reached without overshoot under the jerk limit,
    ``a = sign(dv') min(a_max, sqrt(2 j_max |dv'|))`` with ``dv' = dv - a|a|/(2 j_max)`` (what the present
    acceleration still adds while it is brought to zero); the jerk is what brings the acceleration there within
    one step, clamped to j_max. With target 0 it is a jerk-limited controlled stop, after which it holds.
    """

    __slots__ = ("x", "v", "a", "j", "target_v", "a_max", "j_max", "t_last")

    def __init__(self, x_m: float, v_mps: float, a_mps2: float, a_max: float, j_max: float):
        self.x = float(x_m)
        self.v = float(v_mps)
        self.a = float(a_mps2)
        self.j = 0.0
        self.target_v = 0.0
        self.a_max = float(a_max)
        self.j_max = float(j_max)
        self.t_last = 0.0
        self.start_m = self.end_m = self.x
        self.duration_s = math.inf

    @property
    def at_rest(self) -> bool:
        return self.v == 0.0 and self.a == 0.0 and self.target_v == 0.0

    def braking_distance(self) -> float:
        """An upper bound of the distance [m] to stand still from the present state (target 0)."""
        v = abs(self.v)
        A = self.a_max
        J = self.j_max
        a_t = self.a if self.v >= 0.0 else -self.a  # acceleration along the motion
        d = 0.0
        if a_t > 0.0:  # first the acceleration must die out: v grows by a^2/(2J) meanwhile
            t1 = a_t / J
            v += a_t * a_t / (2.0 * J)
            d = v * t1
        return d + v * v / (2.0 * A) + v * A / J + v * 0.002 + 1e-6

    def eval(self, t_s):
        dt = t_s - self.t_last
        if dt <= 0.0:
            return self.x, self.v, self.a, self.j
        self.t_last = t_s
        if dt > 0.05:  # a stall: do not leap
            dt = 0.05
        v, a = self.v, self.a
        J, A = self.j_max, self.a_max
        dv = self.target_v - v
        if abs(dv) <= J * dt * dt and abs(a) <= 2.0 * J * dt:
            # arrived: exactly at the target velocity, no acceleration
            self.x += (v + 0.5 * dv) * dt
            self.v = self.target_v
            self.a = 0.0
            self.j = 0.0
            return self.x, self.v, 0.0, 0.0
        # the velocity still gained while the present acceleration is brought to 0 at full jerk
        dve = dv - a * abs(a) / (2.0 * J)
        a_des = math.sqrt(2.0 * J * abs(dve))
        if a_des > A:
            a_des = A
        if dve < 0.0:
            a_des = -a_des
        j = (a_des - a) / dt
        if j > J:
            j = J
        elif j < -J:
            j = -J
        self.x += v * dt + 0.5 * a * dt * dt + j * dt * dt * dt / 6.0
        self.v = v + a * dt + 0.5 * j * dt * dt
        self.a = a + j * dt
        self.j = j
        return self.x, self.v, self.a, j


__all__ = ["MutableHold", "VelocityProfile"]
