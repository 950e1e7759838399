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


class FaultLatch:
    """Latched fault bits: ``latch(cond)`` ORs in the present conditions; ``reset()`` clears only the bits
    whose condition is gone (not in the last ``cond``) and returns what is still latched. The RT loop keeps
    its own latch with the same semantics (``RtLoop.fault_bits``/``reset_faults``)."""

    __slots__ = ("bits", "active")

    def __init__(self) -> None:
        self.bits = 0
        self.active = 0

    def latch(self, cond: int) -> int:
        self.active = cond
        self.bits |= cond
        return self.bits

    def reset(self) -> int:
        self.bits &= self.active
        return self.bits


__all__ = ["HighLimit", "Window", "FollowingError", "Frozen", "FaultLatch"]
