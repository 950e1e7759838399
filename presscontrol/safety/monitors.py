"""Small pure monitors: functions of numbers with a consecutive-cycles time filter, and a fault latch.

Each monitor's ``update(...)`` takes the cycle's inputs as plain floats and returns True while its condition
is PRESENT after the time filter (``delay`` consecutive cycles of the raw condition; ``delay = 1``: at
once). The raw condition going away clears the filter at once, so that a latched fault can be reset as
soon as its cause is gone. No I/O, no clock, no logging, no allocation per call (``__slots__``, floats).
A NaN input never counts as the condition (the plausibility monitors are the ones that catch NaN).
"""

from __future__ import annotations


class HighLimit:
    """``value > limit`` for ``delay`` consecutive cycles (over-pressure, over-speed on ``abs(v)``)."""

    __slots__ = ("limit", "delay", "count")

    def __init__(self, limit: float, delay: int = 1):
        self.limit = float(limit)
        self.delay = max(1, int(delay))
        self.count = 0

    def update(self, value: float) -> bool:
        if value > self.limit:
            self.count += 1
        else:
            self.count = 0
        return self.count >= self.delay

    def reset(self) -> None:
        self.count = 0


class Window:
    """``value`` outside ``[lo, hi]`` (or, with ``nan_is_out``, not a number) for ``delay`` consecutive cycles:
    over-force on A1 p1 - A2 p2, transducer plausibility."""

    __slots__ = ("lo", "hi", "delay", "count", "nan_is_out")

    def __init__(self, lo: float, hi: float, delay: int = 1, nan_is_out: bool = False):
        self.lo = float(lo)
        self.hi = float(hi)
        self.delay = max(1, int(delay))
        self.nan_is_out = bool(nan_is_out)
        self.count = 0

    def update(self, value: float) -> bool:
        if self.lo <= value <= self.hi:
            self.count = 0
        elif value - value == 0.0 or self.nan_is_out:   # out of the window (or NaN/inf when asked)
            self.count += 1
        else:
            self.count = 0
        return self.count >= self.delay

    def reset(self) -> None:
        self.count = 0


class FollowingError:
    """``|e| > e0 + k_v |v_ref|`` for ``delay`` consecutive cycles, counted only while ``enabled``
    (speed-dependent limit: a fast reference is followed with a larger lag)."""

    __slots__ = ("e0", "kv", "delay", "count", "limit")

    def __init__(self, e0_m: float, kv_s: float, delay: int = 1):
        self.e0 = float(e0_m)
        self.kv = float(kv_s)
        self.delay = max(1, int(delay))
        self.count = 0
        self.limit = self.e0      # the last limit used [m] (diagnostic)

    def update(self, e_m: float, v_ref_mps: float, enabled: bool) -> bool:
        if not enabled:
            self.count = 0
            return False
        lim = self.e0 + self.kv * (v_ref_mps if v_ref_mps >= 0.0 else -v_ref_mps)
        self.limit = lim
        if e_m > lim or -e_m > lim:
            self.count += 1
        else:
            self.count = 0
        return self.count >= self.delay

    def reset(self) -> None:
        self.count = 0


class Frozen:
    """A reading that does not change by at least ``lsb`` for ``cycles`` FRESH samples while ``moving``.

    The rule: the reference value is the reading at its last change of >= 1 LSB; each fresh sample that
    stays within 1 LSB of it, while the caller says the ram should move, counts; a change or a cycle that
    should not move resets the count. At standstill a position reading can legitimately be constant, and so
    can a quantised pressure, so nothing is counted there (``moving`` False). Non-fresh samples (the loop
    repeating an old reading) neither count nor reset: staleness is FEEDBACK_LOST's business. ``cycles = 0``
    switches the monitor off.
    """

    __slots__ = ("lsb", "cycles", "count", "ref", "_have")

    def __init__(self, lsb: float, cycles: int):
        self.lsb = float(lsb) * 0.999   # one quantisation step, with float round-off
        self.cycles = int(cycles)
        self.count = 0
        self.ref = 0.0
        self._have = False

    def update(self, value: float, moving: bool, fresh: bool = True) -> bool:
        if self.cycles <= 0:
            return False
        if not fresh:
            return self.count >= self.cycles
        if value - value != 0.0:       # NaN/inf: the plausibility monitors' case
            self.count = 0
            self._have = False
            return False
        d = value - self.ref
        if not self._have or d >= self.lsb or -d >= self.lsb:
            self.ref = value
            self._have = True
            self.count = 0
        elif moving:
            self.count += 1
        else:
            self.count = 0
        if not moving:
            self.count = 0
        return self.count >= self.cycles

    def reset(self) -> None:
        self.count = 0
        self._have = False


class ForceBalance:
    """Analytic redundancy of the two pressure transducers: at rest the chamber forces carry the ram.

    With the ram at rest (x2 = 0, no acceleration) the model's force balance (``presscontrol.hydraulics``,
    +x downwards) is ``A1 p1 - A2 p2 + m g - F_load - F_friction = 0``. The nominal friction law vanishes at
    rest; a real ram's static friction and any unknown load can hold up to ``tol`` [N], the tolerance. A
    transducer offset dp shows as a residual A1 dp (p1) or A2 dp (p2): it is the only redundancy between two
    transducers of which neither can be checked against the other directly.

    The balance is judged only where it is VALID (``residual`` is NaN elsewhere, and the count resets):

    * at rest: ``rest_cycles`` consecutive fresh samples within ``band`` [m] of the first (velocity below
      band / window), and, while the loop is enabled, a reference at rest too (|v1d| <= the same velocity):
      the turning points of a moving reference and the pressure transients after a stop are excluded;
    * clear of the end stop and of any part: ``x_min <= x1 <= x_max`` (a ram resting on a part or the stop
      carries an unknown contact force, indistinguishable from an offset);
    * on plausible, fresh readings (``ok``).

    ``update`` returns True once ``delay`` consecutive judged cycles were outside +-tol. ``tol = 0`` switches
    it off. Pure floats, no allocation.
    """

    __slots__ = ("a1", "a2", "weight", "load", "tol", "x_min", "x_max", "band", "rest_cycles", "v_rest", "delay",
                 "anchor", "rest", "count", "residual")

    def __init__(self, a1_m2, a2_m2, weight_n, sp, period_s: float = 1e-3):
        self.a1 = float(a1_m2)
        self.a2 = float(a2_m2)
        self.weight = float(weight_n)
        self.load = float(sp.plausibility_load_n)
        self.tol = float(sp.plausibility_force_tol_n)
        self.x_min = float(sp.plausibility_x_min_m)
        self.x_max = float(sp.plausibility_x_max_m)
        self.band = float(sp.plausibility_rest_band_m)
        self.rest_cycles = max(1, int(sp.plausibility_rest_cycles))
        self.v_rest = self.band / (self.rest_cycles * float(period_s))
        self.delay = max(1, int(sp.plausibility_delay_cycles))
        self.anchor = float("nan")
        self.rest = 0
        self.count = 0
        self.residual = float("nan")

    def update(self, x1: float, p1: float, p2: float, v1d: float, ok: bool, enabled: bool) -> bool:
        if self.tol <= 0.0:
            return False
        if not ok:
            # a stale or implausible sample: neither judged nor a break of the rest (staleness and broken
            # transducers are the other monitors' business)
            self.count = 0
            self.residual = float("nan")
            return False
        d = x1 - self.anchor
        if not (-self.band <= d <= self.band) or (enabled and not (-self.v_rest <= v1d <= self.v_rest)):
            self.anchor = x1
            self.rest = 0
        else:
            self.rest += 1
        if self.rest < self.rest_cycles or not (self.x_min <= x1 <= self.x_max):
            self.count = 0
            self.residual = float("nan")
            return False
        r = self.a1 * p1 - self.a2 * p2 + self.weight - self.load
        self.residual = r
        if r > self.tol or -r > self.tol:
            self.count += 1
        else:
            self.count = 0
        return self.count >= self.delay

    def reset(self) -> None:
        self.rest = 0
        self.count = 0
        self.anchor = float("nan")
        self.residual = float("nan")


__all__ = ["HighLimit", "Window", "FollowingError", "Frozen", "ForceBalance"]
