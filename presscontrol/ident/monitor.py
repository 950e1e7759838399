"""Condition monitoring: leakage and friction estimated from normal cycles, trended against commissioning.

Seals wear: the valve's null leakage and the cylinder's friction grow over months. Both show in what the
controller already computes, so no extra sensor and no test stroke are needed:

* **leakage** (:func:`estimate_leakage`): at rest the controller settles to the command that holds the ram
  still, the leakage-compensating null. With the ram still, the net flow into each chamber is zero:
  ``kA ue R1 + kl (ps + pt - 2 p1) = 0`` and ``-kB ue R2 + kl (ps + pt - 2 p2) = 0`` (the plant's rest
  balance, :meth:`presscontrol.sim.plant.Plant.rest_state`), ``ue`` the spool opening after the overlap.
  Both are solved for ``kl`` in the least-squares sense, using the commissioning values of the edges and
  the overlap (``pressctl identify``);
* **friction** (:func:`estimate_friction`): while moving at steady speed the observer's d-hat carries what
  the model's friction ``Fc tanh(v/v_s) + b_hat v`` lacks, plus direction-independent forces (a gravity
  or load mismatch). The mean of the friction force going down and coming up, ``Fc + b_hat (|v_d| + |v_u|)/2
  + (d_d - d_u)/2``, cancels the latter: the lumped friction at the cycle's speed [N].

:func:`cycle_estimates` takes one cycle's per-cycle rows (a ``pressctl sim``/``pressctl run`` file or a
pressd capture with the EDO's ``d_hat_n``, ``b_hat_nspm`` columns). :class:`ConditionMonitor` keeps the
median of the last ``trend_cycles`` estimates of each and raises a **warning** (never a fault: the press may
go on working) when it exceeds the commissioning value times the declared ratio (:class:`MonitorParams`),
and clears it when the trend falls below the ratio minus the hysteresis.

pressd uses these estimators per interval and per part (:mod:`presscontrol.ident.condition`: the rows in the
results database, the warnings in ``status``, the journal and the metrics; docs/condition-monitoring.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from presscontrol.hydraulics import orifice
from presscontrol.params import param


@dataclass(frozen=True)
class MonitorParams:
    """Condition monitoring: estimate windows and warning thresholds (ratios to the commissioning values)."""

    leakage_warn_ratio: float = param(2.0, "-", "warn when the leakage trend exceeds the commissioning value times this", 1.0, 100.0)
    friction_warn_ratio: float = param(1.5, "-", "warn when the friction trend exceeds the commissioning value times this", 1.0, 100.0)
    hysteresis: float = param(0.1, "-", "a warning clears when the trend is below (ratio - hysteresis) x commissioning", 0.0, 10.0)
    trend_cycles: int = param(5, "cycles", "the trend is the median of the last this many estimates", 1, 10000)
    rest_s: float = param(0.5, "s", "rest window: the last this long of the cycle (a dwell; the ram still)", 0.01, 60.0)
    rest_speed_mps: float = param(2e-4, "m/s", "the rest window counts when the reference is at rest and the position's slope is below this", 1e-6, 0.1)
    move_speed_min_mps: float = param(5e-3, "m/s", "steady motion: constant reference speed of at least this", 1e-5, 1.0)
    move_settle_s: float = param(0.2, "s", "steady motion starts this long after the reference reaches its constant speed", 0.0, 10.0)


@dataclass(frozen=True)
class Warning_:
    """A condition warning: which estimate, its trend, the commissioning value, the ratio and the threshold."""

    name: str
    trend: float
    commissioning: float
    ratio: float
    threshold: float
    cycle: int

    def text(self) -> str:
        what = "null leakage" if self.name == "LEAKAGE_HIGH" else "friction"
        return (f"{self.name}: {what} {self.trend:.4g} is {self.ratio:.2f}x the commissioning value "
                f"{self.commissioning:.4g} (warning above {self.threshold:g}x), cycle {self.cycle}")


def estimate_leakage(u_hold_v: float, p1_pa: float, p2_pa: float, model, gain_a: float = 1.0, gain_b: float = 1.0,
                     overlap_v: float = 0.0, x1_m: float | None = None, dp1_pa_s: float = 0.0, dp2_pa_s: float = 0.0,
                     v_mps: float = 0.0) -> float:
    """Null leakage per edge [m^3/(s Pa)] from the command that holds the ram (nearly) still at the
    pressures p1, p2 (see the module docstring). ``model`` is a :class:`~presscontrol.hydraulics.HydraulicModel`
    of the identified press. After a move the pressures settle for seconds at constant position (the
    leakage's time constant): with the position ``x1_m`` and the slopes ``dp1_pa_s``, ``dp2_pa_s``,
    ``v_mps`` over the rest window the chamber equations are used in full, ``kA ue R1 + kl l1 - A1 v =
    V1/beta p1'`` and ``-kB ue R2 + kl l2 + A2 v = V2/beta p2'``. A hold command inside the overlap gives 0."""
    u = float(u_hold_v)
    ov = float(overlap_v)
    ue = u - ov if u > ov else (u + ov if u < -ov else 0.0)
    ps, pt, dl, il = model.ps, model.pt, model.dp_lin, model.inv_sqrt_lin
    if ue >= 0.0:
        r1, r2 = orifice(ps - p1_pa, dl, il), orifice(p2_pa - pt, dl, il)
    else:
        r1, r2 = orifice(p1_pa - pt, dl, il), orifice(ps - p2_pa, dl, il)
    a1 = model.kqv * gain_a * ue * r1   # valve flow into chamber 1
    a2 = -model.kqv * gain_b * ue * r2  # valve flow into chamber 2
    c1 = c2 = 0.0
    if x1_m is not None:
        V1, V2 = model.volumes(x1_m)
        c1 = V1 / model.beta * dp1_pa_s + model.A1 * v_mps
        c2 = V2 / model.beta * dp2_pa_s - model.A2 * v_mps
    l1 = ps + pt - 2.0 * p1_pa          # leakage flow into chamber i = kl l_i
    l2 = ps + pt - 2.0 * p2_pa
    den = l1 * l1 + l2 * l2
    if den <= 0.0:
        return math.nan
    return max(((c1 - a1) * l1 + (c2 - a2) * l2) / den, 0.0)


def estimate_friction(v_down: float, d_down: float, v_up: float, d_up: float, b_hat: float, coulomb_n: float) -> float:
    """Lumped friction at the cycle's speed [N] from the observer's d-hat going down (v > 0) and up, and
    b-hat (see the module docstring); ``coulomb_n`` is the controller model's Fco."""
    return coulomb_n + b_hat * 0.5 * (abs(v_down) + abs(v_up)) + 0.5 * (d_down - d_up)


def _col(columns, data, *names):
    for n in names:
        if n in columns:
            return data[:, columns.index(n)]
    raise KeyError(f"none of the columns {', '.join(names)}")


def cycle_estimates(columns, data, model, params: MonitorParams = MonitorParams(), gain_a: float = 1.0,
                    gain_b: float = 1.0, overlap_v: float = 0.0) -> dict:
    """``{"leakage": m^3/(s Pa) or nan, "friction_n": N or nan}`` of one cycle's rows: the leakage from the
    last rest window (the end of the last dwell), the friction from the steady down and up phases. An
    estimate the cycle does not allow (no rest, no move both ways) is nan."""
    columns = tuple(columns)
    t = _col(columns, data, "t_s")
    u = _col(columns, data, "u_v")
    p1 = _col(columns, data, "p1_pa")
    p2 = _col(columns, data, "p2_pa")
    v = _col(columns, data, "x2_est_mps")
    vd = _col(columns, data, "v1d_mps")
    ad = _col(columns, data, "a1d_mps2")
    dt = float(np.median(np.diff(t)))
    out = {"leakage": math.nan, "friction_n": math.nan}
    # rest: the last rest_s of the cycle, if the reference is at rest there and the ram (nearly) still
    x = _col(columns, data, "x1_m")
    n_rest = int(round(params.rest_s / dt))
    if n_rest >= 10 and len(t) > n_rest and (vd[-n_rest:] == 0.0).all():
        sl = slice(len(t) - n_rest, len(t))
        tt = t[sl] - t[sl].mean()
        slope = lambda y: float(np.polyfit(tt, y[sl], 1)[0])  # noqa: E731
        vx = slope(x)
        if abs(vx) < params.rest_speed_mps:
            out["leakage"] = estimate_leakage(
                float(np.median(u[sl])), float(np.mean(p1[sl])), float(np.mean(p2[sl])), model, gain_a, gain_b,
                overlap_v, x1_m=float(np.mean(x[sl])), dp1_pa_s=slope(p1), dp2_pa_s=slope(p2), v_mps=vx)
    # steady motion: constant reference speed (a1d == 0), settled
    steady = (ad == 0.0) & (np.abs(vd) >= params.move_speed_min_mps)
    k_settle = int(round(params.move_settle_s / dt))
    if k_settle:
        run = np.convolve(steady.astype(float), np.ones(k_settle), mode="full")[: len(t)]
        steady &= run >= k_settle
    down, up = steady & (vd > 0.0), steady & (vd < 0.0)
    if down.sum() > 10 and up.sum() > 10:
        d = _col(columns, data, "d_hat_n")
        b = _col(columns, data, "b_hat_nspm")
        sel = down | up
        out["friction_n"] = estimate_friction(float(np.mean(v[down])), float(np.mean(d[down])), float(np.mean(v[up])),
                                              float(np.mean(d[up])), float(np.mean(b[sel])), model.Fc)
    return out


@dataclass
class ConditionMonitor:
    """Trends of the per-cycle estimates against the commissioning values; warnings, never faults."""

    commissioning: dict
    params: MonitorParams = field(default_factory=MonitorParams)
    history: dict = field(default_factory=lambda: {"leakage": [], "friction_n": []})
    active: dict = field(default_factory=dict)
    cycles: int = 0

    _RULES = (("leakage", "LEAKAGE_HIGH", "leakage_warn_ratio"), ("friction_n", "FRICTION_HIGH", "friction_warn_ratio"))

    def trend(self, key: str) -> float:
        h = [x for x in self.history[key][-self.params.trend_cycles:] if math.isfinite(x)]
        return float(np.median(h)) if h else math.nan

    def update(self, estimates: dict) -> list:
        """Add one cycle's estimates; return the warnings raised by this cycle (new ones only). ``active``
        holds every warning in force."""
        self.cycles += 1
        raised = []
        for key, name, attr in self._RULES:
            x = estimates.get(key, math.nan)
            self.history[key].append(float(x) if x is not None else math.nan)
            base = self.commissioning.get(key)
            tr = self.trend(key)
            if base is None or not (base > 0.0) or not math.isfinite(tr):
                continue
            ratio = tr / base
            limit = getattr(self.params, attr)
            if name in self.active:
                if ratio < limit - self.params.hysteresis:
                    del self.active[name]
                continue
            if ratio > limit:
                w = Warning_(name, tr, base, ratio, limit, self.cycles)
                self.active[name] = w
                raised.append(w)
        return raised


def commissioning_values(estimates: list) -> dict:
    """Commissioning values from the estimates of the first cycles after commissioning (their medians)."""
    out = {}
    for key in ("leakage", "friction_n"):
        xs = [e[key] for e in estimates if math.isfinite(e.get(key, math.nan))]
        if xs:
            out[key] = float(np.median(xs))
    return out
