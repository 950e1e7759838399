"""Clocks for the loop: the real monotonic clock with an absolute-deadline sleep, and a fake one for tests.

Both answer ``now() -> float`` [s] and ``sleep_until(deadline_s) -> float`` (the time at wake-up).

:class:`MonotonicClock` sleeps with ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` called through ctypes
on a preallocated ``timespec`` (an absolute deadline has no now-then-sleep race, unlike ``time.sleep``),
wakes ``spin_s`` early and busy-waits the rest (the kernel's wake-up lateness on these VMs is 35-100 us at
p50; the spin brings it to well under a microsecond at the price of spin/period of one CPU). Without a
usable libc it falls back to ``time.sleep``. ``time.monotonic`` reads the same CLOCK_MONOTONIC.

:class:`FakeClock` is deterministic: time moves only when the loop sleeps, when a test calls
:meth:`FakeClock.advance`, by ``tick_s`` per ``now()`` call (a stand-in for computation time), or by a
stall scheduled with :meth:`FakeClock.stall_at`. Tests never assert wall-clock timing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import time

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
#: ``before_spin`` runs only when at least this much of the spin window is left after the wake-up [s]
BEFORE_SPIN_MIN_S = 30e-6


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


class MonotonicClock:
    """CLOCK_MONOTONIC; ``sleep_until`` = absolute clock_nanosleep to (deadline - spin), then spin."""

    def __init__(self, spin_s: float = 100e-6, use_clock_nanosleep: bool = True):
        self.spin_s = max(0.0, float(spin_s))
        self.now = time.monotonic  # a bound builtin: no Python frame per call
        self._ts = _Timespec()
        self._ts_ptr = ctypes.pointer(self._ts)
        self._nanosleep = _load_clock_nanosleep() if use_clock_nanosleep else None
        self.method = "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)" if self._nanosleep else "time.sleep"
        if self.spin_s > 0.0:
            self.method += f" + spin {self.spin_s * 1e6:g} us"

    def sleep_until(self, deadline_s: float, before_spin=None) -> float:
        """Sleep to ``deadline_s - spin_s``, call ``before_spin()`` (if given, and at least BEFORE_SPIN_MIN_S
        of the spin window is left after the wake-up: work done in the spin window, the loop's rehearsal),
        then spin to ``deadline_s``. Returns the time at wake-up."""
        now = self.now
        target = deadline_s - self.spin_s
        if now() < target:
            fn = self._nanosleep
            if fn is not None:
                ts = self._ts
                sec = int(target)
                ts.tv_sec = sec
                ts.tv_nsec = int((target - sec) * 1e9)
                # EINTR (a signal handler ran, e.g. SIGINT -> loop.stop()): sleep again to the same deadline;
                # the loop checks its stop flag after this cycle.
                while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, self._ts_ptr, None) == errno.EINTR:
                    pass
            else:
                dt = target - now()
                if dt > 0.0:
                    time.sleep(dt)
            # only when the wake-up left room for it (the kernel's wake-up lateness eats into the window)
            if before_spin is not None and now() < deadline_s - BEFORE_SPIN_MIN_S:
                before_spin()
        t = now()
        while t < deadline_s:
            t = now()
        return t


class FakeClock:
    """Deterministic time for tests.

    ``tick_s``: time added by every ``now()`` call (so stages take a known, nonzero time).
    ``stall_at(t_s, duration_s)``: the first ``sleep_until`` whose deadline is at or after ``t_s`` wakes
    ``duration_s`` late (a machine stall during the sleep). ``advance(dt)``: a stall inside a stage.
    """

    method = "fake"

    def __init__(self, start_s: float = 0.0, tick_s: float = 0.0):
        self.t = float(start_s)
        self.tick_s = float(tick_s)
        self.sleeps = 0
        self._stalls: list[tuple[float, float]] = []

    def now(self) -> float:
        self.t += self.tick_s
        return self.t

    def advance(self, dt_s: float) -> None:
        self.t += float(dt_s)

    def stall_at(self, t_s: float, duration_s: float) -> None:
        self._stalls.append((float(t_s), float(duration_s)))
        self._stalls.sort()

    def sleep_until(self, deadline_s: float, before_spin=None) -> float:
        self.sleeps += 1
        if before_spin is not None:
            before_spin()  # no time passes in it: the fake clock moves only as the docstring says
        if deadline_s > self.t:
            self.t = deadline_s
        if self._stalls and deadline_s >= self._stalls[0][0]:
            self.t += self._stalls.pop(0)[1]
        return self.t


class NoSleepClock:
    """The monotonic clock, but ``sleep_until`` returns at once: cycles run back to back (cost benchmarks)."""

    method = "no sleep"

    def __init__(self):
        self.now = time.monotonic

    def sleep_until(self, deadline_s: float, before_spin=None) -> float:  # noqa: ARG002 - never waits
        if before_spin is not None:
            before_spin()
        return self.now()


__all__ = ["MonotonicClock", "FakeClock", "NoSleepClock", "CLOCK_MONOTONIC", "TIMER_ABSTIME"]
