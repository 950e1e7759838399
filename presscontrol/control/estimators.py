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


__all__ = ["VelocityEstimator", "butterworth2", "group_delay_s", "REDESIGN_AFTER"]
