"""References with exact derivatives up to jerk: the paper's sinusoid, jerk-limited moves, holds.

Pure functions of numbers (no clock, no I/O). Every reference answers ``eval(t_s) -> (x_m, v_mps, a_mps2,
j_mps3)`` for the time since the reference started; before 0 it returns its value at 0 (the moves: the start at rest),
after ``duration_s`` the end position at rest (the paper's sine never ends: ``duration_s`` is ``inf``).

* ``paper``: eqs (37)/(38), x = A sin(2 pi t/T + pi/2) + A + offset = A cos(w t) + A + offset. Trajectory II is
  the same formula over 0-6 s (the scenario's duration ends it). The offset keeps the ram off the top end
  stop, which the paper's formula touches at t = 6, 18, ... s.
* ``moves``: point-to-point moves from ``start_m``, each a 7-segment S-curve (piecewise-constant jerk) that
  respects the move's |v| <= v_max, |a| <= a_max, |j| <= j_max, ends exactly at ``to_m`` with v = a = 0, then
  dwells. Short moves lower the peak velocity (and, if needed, the peak acceleration) so that the limits hold.
* ``hold``: ``start_m`` at rest.
* :func:`stop_trajectory`: a smooth stop from a moving state (the cycle's "hold here" when in motion).
"""

from __future__ import annotations

import bisect
import math

from presscontrol.params import Move, TrajectoryParams

_INF = math.inf


class Trajectory:
    """Base of the references. ``eval(t_s)`` returns (x [m], v [m/s], a [m/s^2], j [m/s^3])."""

    __slots__ = ("duration_s", "start_m", "end_m")

    def eval(self, t_s: float) -> tuple[float, float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError


class HoldTrajectory(Trajectory):
    """Stay at ``x_m`` (zero derivatives). ``duration_s`` is 0: the reference has ended at once."""

    __slots__ = ("_x",)

    def __init__(self, x_m: float):
        self._x = float(x_m)
        self.start_m = self.end_m = self._x
        self.duration_s = 0.0

    def eval(self, t_s):
        return self._x, 0.0, 0.0, 0.0


class SineTrajectory(Trajectory):
    """x = A cos(w t) + A + offset (the paper's (37)/(38) with w = 2 pi/T), for t >= 0; start at rest."""

    __slots__ = ("_A", "_w", "_c", "_Aw", "_Aw2", "_Aw3")

    def __init__(self, amplitude_m: float, period_s: float, offset_m: float):
        self._A = float(amplitude_m)
        self._w = 2.0 * math.pi / float(period_s)
        self._c = self._A + float(offset_m)
        self._Aw = self._A * self._w
        self._Aw2 = self._Aw * self._w
        self._Aw3 = self._Aw2 * self._w
        self.start_m = self._c + self._A
        self.end_m = math.nan  # never ends
        self.duration_s = _INF

    def eval(self, t_s):
        if t_s <= 0.0:
            return self._c + self._A, 0.0, -self._Aw2, 0.0
        wt = self._w * t_s
        c = math.cos(wt)
        s = math.sin(wt)
        return self._A * c + self._c, -self._Aw * s, -self._Aw2 * c, self._Aw3 * s


def s_curve_times(distance_m: float, v_max: float, a_max: float, j_max: float) -> tuple[float, float, float, float]:
    """Time-optimal rest-to-rest S-curve for a positive distance under v/a/j limits.

    Returns (Tj, Ta, Tv, v_peak): each acceleration (and deceleration) phase lasts Ta and consists of jerk +j
    for Tj, zero jerk for Ta - 2 Tj, jerk -j for Tj; the cruise at v_peak lasts Tv.
    """
    D = float(distance_m)
    if D <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    v, a, j = float(v_max), float(a_max), float(j_max)

    def accel_time(vp):
        if vp * j >= a * a:  # a_max is reached
            return a / j, vp / a + a / j
        tj = math.sqrt(vp / j)
        return tj, 2.0 * tj

    tj, ta = accel_time(v)
    if v * ta <= D:  # cruise at v_max
        return tj, ta, (D - v * ta) / v, v
    # the move is too short to reach v_max: find the peak velocity with v_p * Ta(v_p) = D
    vp = 0.5 * a * (-a / j + math.sqrt(a * a / (j * j) + 4.0 * D / a))
    if vp * j < a * a:  # a_max is not reached either: 2 v_p^(3/2) / sqrt(j) = D
        vp = (0.5 * D * math.sqrt(j)) ** (2.0 / 3.0)
    tj, ta = accel_time(vp)
    return tj, ta, 0.0, vp


class MovesTrajectory(Trajectory):
    """A sequence of jerk-limited point-to-point moves with dwells, as piecewise-constant-jerk segments.

    Segment k starts at time ``_t[k]`` with state (x, v, a) and has constant jerk; the state at every segment
    boundary is the exact integral of the previous segment, except that each move's last boundary is set to the
    target exactly (v = a = 0), so that rounding never accumulates from one move to the next.
    """

    __slots__ = ("_t", "_x", "_v", "_a", "_j", "_k")

    def __init__(self, start_m: float, moves):
        t = 0.0
        x = float(start_m)
        self._t = []
        self._x = []
        self._v = []
        self._a = []
        self._j = []
        self.start_m = x
        for mv in moves:
            D = float(mv.to_m) - x
            sgn = 1.0 if D >= 0.0 else -1.0
            tj, ta, tv, vp = s_curve_times(abs(D), mv.v_max_mps, mv.a_max_mps2, mv.j_max_mps3)
            jm = sgn * float(mv.j_max_mps3)
            tc = ta - 2.0 * tj  # constant-acceleration part
            pieces = ((tj, jm), (tc, 0.0), (tj, -jm), (tv, 0.0), (tj, -jm), (tc, 0.0), (tj, jm))
            v = a = 0.0
            for dt, jk in pieces:
                if dt <= 0.0:
                    continue
                self._push(t, x, v, a, jk)
                x, v, a = _integrate(x, v, a, jk, dt)
                t += dt
            x = float(mv.to_m)  # exact end position
            dwell = float(mv.dwell_s)
            self._push(t, x, 0.0, 0.0, 0.0)  # dwell (also the final hold)
            t += dwell
        if not self._t:
            self._push(0.0, x, 0.0, 0.0, 0.0)
        self.end_m = x
        self.duration_s = t
        self._k = 0

    def _push(self, t, x, v, a, j):
        self._t.append(t)
        self._x.append(x)
        self._v.append(v)
        self._a.append(a)
        self._j.append(j)

    def eval(self, t_s):
        ts = self._t
        if t_s <= 0.0:
            return self._x[0], 0.0, 0.0, 0.0
        k = self._k  # the cycle moves forward in time: check the cached segment first
        n = len(ts)
        if not (ts[k] <= t_s and (k + 1 == n or t_s < ts[k + 1])):
            k = bisect.bisect_right(ts, t_s) - 1
            self._k = k
        if k + 1 == n:  # the final dwell: exactly at the end position
            return self._x[k], 0.0, 0.0, 0.0
        tau = t_s - ts[k]
        j = self._j[k]
        a0 = self._a[k]
        v0 = self._v[k]
        a = a0 + j * tau
        v = v0 + (a0 + 0.5 * j * tau) * tau
        x = self._x[k] + (v0 + (0.5 * a0 + j * tau / 6.0) * tau) * tau
        return x, v, a, j


class StopTrajectory(Trajectory):
    """A smooth stop from (x0, v0, a0) to rest: v(s) = (1 - s)^3 (v0 + (3 v0 + a0 T) s), s = t/T, so that
    v, a and jerk are 0 at t = T; it then holds the end position ``end_m`` (= x0 + 0.4 v0 T + a0 T^2/20).
    ``stop_trajectory`` picks T from a deceleration limit (peak |a| = 16/9 |v0|/T for a0 = 0)."""

    __slots__ = ("_x0", "_T", "_k")

    def __init__(self, x0: float, v0: float, a0: float, T: float):
        self._x0 = float(x0)
        self._T = float(T)
        c0 = float(v0)
        c1 = a0 * T + 3.0 * v0
        self._k = (c0, c1 - 3.0 * c0, 3.0 * c0 - 3.0 * c1, 3.0 * c1 - c0, -c1)
        self.start_m = self._x0
        self.end_m = self._x0 + self._T * sum(k / (i + 1) for i, k in enumerate(self._k))
        self.duration_s = self._T

    def eval(self, t_s):
        if t_s >= self._T:
            return self.end_m, 0.0, 0.0, 0.0
        T = self._T
        s = t_s / T if t_s > 0.0 else 0.0
        k0, k1, k2, k3, k4 = self._k
        v = k0 + s * (k1 + s * (k2 + s * (k3 + s * k4)))
        x = self._x0 + T * s * (k0 + s * (k1 / 2.0 + s * (k2 / 3.0 + s * (k3 / 4.0 + s * k4 / 5.0))))
        a = (k1 + s * (2.0 * k2 + s * (3.0 * k3 + s * 4.0 * k4))) / T
        j = (2.0 * k2 + s * (6.0 * k3 + s * 12.0 * k4)) / (T * T)
        return x, v, a, j


def stop_trajectory(x0: float, v0: float, a_max: float, t_min: float = 0.02, a0: float = 0.0) -> Trajectory:
    """Bring a reference at (x0, v0, a0) to rest with peak deceleration about ``a_max`` (for a0 = 0; the stop
    lasts at least ``t_min``)."""
    T = max(t_min, 16.0 / 9.0 * abs(v0) / a_max, 3.0 * abs(a0) / a_max)
    return StopTrajectory(x0, v0, a0, T)


def _integrate(x, v, a, j, dt):
    return (x + v * dt + 0.5 * a * dt * dt + j * dt ** 3 / 6.0,
            v + a * dt + 0.5 * j * dt * dt,
            a + j * dt)


def make_trajectory(tp: TrajectoryParams) -> Trajectory:
    """The reference described by a :class:`~presscontrol.params.TrajectoryParams` record."""
    if tp.kind == "paper":
        return SineTrajectory(tp.amplitude_m, tp.period_s, tp.offset_m)
    if tp.kind == "moves":
        return MovesTrajectory(tp.start_m, tp.moves)
    if tp.kind == "hold":
        return HoldTrajectory(tp.start_m)
    raise ValueError(f"unknown trajectory kind {tp.kind!r}")


__all__ = ["Trajectory", "HoldTrajectory", "StopTrajectory", "stop_trajectory", "SineTrajectory", "MovesTrajectory", "make_trajectory", "s_curve_times",
           "Move", "TrajectoryParams"]
