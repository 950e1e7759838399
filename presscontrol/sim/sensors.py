"""Sensor models of the simulated press: the displacement transducer and two 4-20 mA pressure transducers.

Position: ``true + offset + noise`` -> quantised to ``resolution_m`` -> clamped to the transducer range.

Pressure (each chamber): ``true + offset`` -> loop current ``4 mA + 16 mA * p / range_pa`` plus noise (given in
Pa, converted to mA), limited to the transmitter's output span 3.8-20.5 mA (NAMUR NE 43 measuring range; a
transmitter cannot drive more or less while healthy) -> a broken wire forces 0 mA, a short 25 mA -> the
reading ``(i - 4 mA) / 16 mA * range_pa`` quantised with the ADC step ``range_pa / 2**adc_bits``. The ADC is
taken to read the whole 0-25 mA span, so a broken wire gives a negative reading (-range/4) that the
controller's plausibility check sees as out of range.

Noise comes from a seeded :class:`numpy.random.Generator`, drawn in blocks of ``BLOCK`` samples so that the
per-sample path touches only Python floats.

Faults (``inject``/``clear``): ``p1_wire_break``, ``p2_wire_break`` (0 mA), ``p1_short``, ``p2_short``
(25 mA), ``p1_frozen``, ``p2_frozen``, ``x1_frozen`` (the reading stops updating), ``x1_offset``
(``offset_m``, default 1 mm, a jump of the position reading), ``p1_offset``, ``p2_offset`` (``offset_pa``,
default 1 MPa, a zero shift of the transducer).
"""

from __future__ import annotations

import math

import numpy as np

from presscontrol.errors import ConfigError
from presscontrol.params import SensorParams

BLOCK = 1000
I_ZERO_MA = 4.0
I_SPAN_MA = 16.0
I_OUT_MIN_MA = 3.8      # a healthy transmitter's output limits (NAMUR NE 43 measuring range)
I_OUT_MAX_MA = 20.5
I_SHORT_MA = 25.0

FAULTS = {
    "p1_wire_break": {}, "p2_wire_break": {},
    "p1_short": {}, "p2_short": {},
    "p1_frozen": {}, "p2_frozen": {}, "x1_frozen": {},
    "x1_offset": {"offset_m": 1e-3},
    "p1_offset": {"offset_pa": 1e6}, "p2_offset": {"offset_pa": 1e6},
}


class SensorModel:
    """Turns the true state into readings, once per sample. Plain floats; noise pre-drawn in blocks."""

    __slots__ = ("res", "inv_res", "x_noise", "x_off", "x_lo", "x_hi", "p_range", "ma_per_pa", "pa_per_ma",
                 "lsb", "inv_lsb", "p_noise_ma", "p1_off", "p2_off", "_rng", "_nx", "_n1", "_n2", "_k",
                 "x1", "p1", "p2", "i1", "i2", "faults", "_x_fault_off", "_p1_fault_off", "_p2_fault_off",
                 "_i1_force", "_i2_force", "_x_frozen", "_p1_frozen", "_p2_frozen")

    def __init__(self, sensors: SensorParams, seed: int = 1):
        ps, pp = sensors.position, sensors.pressure
        self.res = float(ps.resolution_m)
        self.inv_res = 1.0 / self.res if self.res > 0.0 else 0.0
        self.x_noise = float(ps.noise_rms_m)
        self.x_off = float(ps.offset_m)
        self.x_lo = float(ps.range_min_m)
        self.x_hi = float(ps.range_max_m)
        self.p_range = float(pp.range_pa)
        self.ma_per_pa = I_SPAN_MA / self.p_range
        self.pa_per_ma = self.p_range / I_SPAN_MA
        self.lsb = self.p_range / float(2 ** int(pp.adc_bits))
        self.inv_lsb = 1.0 / self.lsb
        self.p_noise_ma = float(pp.noise_rms_pa) * self.ma_per_pa
        self.p1_off = float(pp.offset_p1_pa)
        self.p2_off = float(pp.offset_p2_pa)
        self._rng = np.random.default_rng(seed)
        self._k = BLOCK
        self._nx = self._n1 = self._n2 = ()
        self.x1 = self.p1 = self.p2 = 0.0
        self.i1 = self.i2 = I_ZERO_MA
        self.faults: dict[str, dict] = {}
        self._apply_faults()

    # ---- noise in blocks
    def _refill(self) -> None:
        z = self._rng.standard_normal((3, BLOCK))
        self._nx = (z[0] * self.x_noise).tolist()
        self._n1 = (z[1] * self.p_noise_ma).tolist()
        self._n2 = (z[2] * self.p_noise_ma).tolist()
        self._k = 0

    def update(self, x1: float, p1: float, p2: float) -> None:
        """Take one sample of the true state (call once per sample)."""
        k = self._k
        if k >= BLOCK:
            self._refill()
            k = 0
        self._k = k + 1
        # position
        if not self._x_frozen:
            x = x1 + self.x_off + self._x_fault_off + self._nx[k]
            if self.inv_res:
                x = math.floor(x * self.inv_res + 0.5) * self.res
            if x < self.x_lo:
                x = self.x_lo
            elif x > self.x_hi:
                x = self.x_hi
            self.x1 = x
        # pressures through the 4-20 mA loops
        i1 = I_ZERO_MA + (p1 + self.p1_off + self._p1_fault_off) * self.ma_per_pa + self._n1[k]
        i1 = I_OUT_MIN_MA if i1 < I_OUT_MIN_MA else (I_OUT_MAX_MA if i1 > I_OUT_MAX_MA else i1)
        if self._i1_force >= 0.0:
            i1 = self._i1_force
        i2 = I_ZERO_MA + (p2 + self.p2_off + self._p2_fault_off) * self.ma_per_pa + self._n2[k]
        i2 = I_OUT_MIN_MA if i2 < I_OUT_MIN_MA else (I_OUT_MAX_MA if i2 > I_OUT_MAX_MA else i2)
        if self._i2_force >= 0.0:
            i2 = self._i2_force
        self.i1 = i1
        self.i2 = i2
        if not self._p1_frozen:
            self.p1 = math.floor((i1 - I_ZERO_MA) * self.pa_per_ma * self.inv_lsb + 0.5) * self.lsb
        if not self._p2_frozen:
            self.p2 = math.floor((i2 - I_ZERO_MA) * self.pa_per_ma * self.inv_lsb + 0.5) * self.lsb

    # ---- faults
    def inject(self, name: str, **kw) -> None:
        if name not in FAULTS:
            raise ConfigError([("fault", name, "one of " + ", ".join(sorted(FAULTS)))])
        allowed = FAULTS[name]
        bad = [k for k in kw if k not in allowed]
        if bad:
            raise ConfigError([(f"fault {name}", bad[0], "one of the options " + (", ".join(allowed) or "(none)"))])
        opts = dict(allowed)
        for k, v in kw.items():
            v = float(v)
            if not math.isfinite(v):
                raise ConfigError([(f"fault {name}.{k}", v, "a finite number")])
            opts[k] = v
        self.faults[name] = opts
        self._apply_faults()

    def clear(self, name: str | None = None) -> None:
        if name is None:
            self.faults.clear()
        else:
            if name not in FAULTS:
                raise ConfigError([("fault", name, "one of " + ", ".join(sorted(FAULTS)))])
            self.faults.pop(name, None)
        self._apply_faults()

    def _apply_faults(self) -> None:
        f = self.faults
        self._x_fault_off = f["x1_offset"]["offset_m"] if "x1_offset" in f else 0.0
        self._p1_fault_off = f["p1_offset"]["offset_pa"] if "p1_offset" in f else 0.0
        self._p2_fault_off = f["p2_offset"]["offset_pa"] if "p2_offset" in f else 0.0
        self._i1_force = 0.0 if "p1_wire_break" in f else (I_SHORT_MA if "p1_short" in f else -1.0)
        self._i2_force = 0.0 if "p2_wire_break" in f else (I_SHORT_MA if "p2_short" in f else -1.0)
        self._x_frozen = "x1_frozen" in f
        self._p1_frozen = "p1_frozen" in f
        self._p2_frozen = "p2_frozen" in f

    # ---- conversions (also what a controller-side reader would use)
    def current_to_pa(self, i_ma: float) -> float:
        return (i_ma - I_ZERO_MA) * self.pa_per_ma
