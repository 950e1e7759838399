"""Condition monitoring inside pressd: the supervisor's trend of leakage and friction (issue 13 item 4).

The RT child publishes every cycle in its shared ring (position, pressures, command, reference, the velocity
estimate and the observer's ``d_hat_n``, ``b_hat_nspm``); the 1 kHz path computes nothing for this.
:class:`ConditionTracker` runs in the supervisor (its tick, about every 20 ms, reads the rows the ring got since
the last tick) and cuts them into **chunks** of ``condition.rest_window_s``:

* a chunk at **rest** (the axis enabled, the reference at rest, the ram's slope below ``rest_speed_mps``)
  gives one leakage estimate, :func:`presscontrol.ident.monitor.estimate_leakage` from the median command
  (the leakage-compensating null the controller holds with), the mean pressures and their slopes, with the
  commissioning valve (``valve_gain_a_factor``, ``valve_gain_b_factor``, ``valve_overlap_v``), and the
  observer's mean d-hat at rest;
* rows of **steady motion** (constant reference speed of at least ``move_speed_min_mps``, settled for
  ``move_settle_s``) add to the down/up sums of speed and d-hat and to b-hat's; the interval's friction is
  :func:`presscontrol.ident.monitor.estimate_friction` once it saw both directions.

Chunks the supervisor marks busy (a fault, a disable, the identification stroke: open loop) count for
nothing. Every ``interval_s`` of loop time one row: the median of the rest estimates, the friction, d-hat at
rest, b-hat, seconds at rest and in steady motion (NaN where the interval did not allow an estimate). The rows
go to the results database (table ``condition``, :mod:`presscontrol.cycle.store`); each finite estimate goes
into :class:`presscontrol.ident.monitor.ConditionMonitor`, whose trend (median of the last ``trend_points``)
against the commissioning value raises a **warning** (never a fault) above the declared ratio and clears it
below the ratio minus the hysteresis.

Commissioning values: ``commissioning_leakage`` / ``commissioning_friction_n`` when configured (the identified
``plant.valve.null_leakage`` of ``pressctl identify``, the friction at the working speed), otherwise learned as
the median of the first ``learn_points`` estimates after the start with an empty database, and kept in the
database (``meta``), so a restart compares with the same values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from presscontrol.ident.monitor import ConditionMonitor, MonitorParams, estimate_friction, estimate_leakage
from presscontrol.params import param

#: the least configured commissioning values (0: learned): 1/3000 of the model's null leakage, 1 N of friction
COMMISSIONING_LEAKAGE_MIN = 1e-16
COMMISSIONING_FRICTION_MIN_N = 1.0
KEYS = ("leakage", "friction_n")
WARNINGS = ("LEAKAGE_HIGH", "FRICTION_HIGH")


@dataclass(frozen=True)
class ConditionParams:
    """condition: the daemon's condition monitoring (leakage and friction trends against commissioning)."""

    enabled: bool = param(True, "-", "record the condition estimates (results database, table condition) and warn on their trends")
    interval_s: float = param(60.0, "s", "one condition row per this much loop time (the trend's sample)", 1.0, 86400.0)
    rest_window_s: float = param(1.0, "s", "a leakage estimate per this long at rest (the axis holding, the ram still)", 0.05, 60.0)
    rest_speed_mps: float = param(2e-4, "m/s", "at rest: the position's slope over the window below this", 1e-6, 0.1)
    move_speed_min_mps: float = param(5e-3, "m/s", "steady motion: constant reference speed of at least this", 1e-5, 1.0)
    move_settle_s: float = param(0.2, "s", "steady motion starts this long after the reference reaches its constant speed", 0.0, 10.0)
    valve_gain_a_factor: float = param(1.0, "-", "commissioning valve: flow gain of edges P->A, A->T / press.flow_gain (pressctl identify: plant.valve.gain_a_factor)", 0.1, 10.0)
    valve_gain_b_factor: float = param(1.0, "-", "commissioning valve: flow gain of edges P->B, B->T / press.flow_gain (plant.valve.gain_b_factor)", 0.1, 10.0)
    valve_overlap_v: float = param(0.0, "V", "commissioning valve: spool overlap (plant.valve.overlap_v)", 0.0, 2.0)
    commissioning_leakage: float = param(0.0, "m^3/(s Pa)", "null leakage per edge at commissioning (pressctl identify: plant.valve.null_leakage); 0: learned from the first learn_points estimates", 0.0, 1e-9)
    commissioning_friction_n: float = param(0.0, "N", "lumped friction at the working speed at commissioning; 0: learned from the first learn_points estimates", 0.0, 1e6)
    learn_points: int = param(5, "rows", "commissioning values not configured: the median of this many first estimates", 1, 10000)
    trend_points: int = param(5, "rows", "the trend is the median of the last this many estimates", 1, 10000)
    leakage_warn_ratio: float = param(2.0, "-", "warn when the leakage trend exceeds the commissioning value times this", 1.0, 100.0)
    friction_warn_ratio: float = param(1.5, "-", "warn when the friction trend exceeds the commissioning value times this", 1.0, 100.0)
    hysteresis: float = param(0.1, "-", "a warning clears when the trend falls below (ratio - hysteresis) x commissioning", 0.0, 10.0)

    def check(self):
        out = []
        for key in ("leakage_warn_ratio", "friction_warn_ratio"):
            r = getattr(self, key)
            if r - self.hysteresis < 1.0:
                out.append(("hysteresis", self.hysteresis, f"less than {key} - 1 ({r - 1.0:g}): a warning must clear "
                                                           "above the commissioning value"))
        # a configured commissioning value is a divisor of every trend: one near zero (1e-300) would raise its
        # warning for ever; 0 means learned, anything else at least a physical floor far below any real valve/seal
        for key, floor, unit in (("commissioning_leakage", COMMISSIONING_LEAKAGE_MIN, "m^3/(s Pa)"),
                                 ("commissioning_friction_n", COMMISSIONING_FRICTION_MIN_N, "N")):
            v = getattr(self, key)
            if 0.0 < v < floor:
                out.append((key, v, f"0 (learned) or at least {floor:g} {unit} (a commissioning value this small "
                                    f"would keep its warning raised for ever)"))
        if self.rest_window_s > self.interval_s:
            out.append(("rest_window_s", self.rest_window_s, f"at most interval_s ({self.interval_s:g} s)"))
        return out


def _floored(key: str, value: float) -> float:
    """A learned commissioning value (the first estimates, or the database's meta) at least the configured
    value's floor: a value near zero (a press with almost no leakage, a hand-edited database) would otherwise be
    the divisor of every later trend and keep its warning raised for ever."""
    floor = COMMISSIONING_LEAKAGE_MIN if key == "leakage" else COMMISSIONING_FRICTION_MIN_N
    return max(float(value), floor)


def _nanmedian(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return float(np.median(xs)) if xs else math.nan


class ConditionTracker:
    """The supervisor's condition monitoring (module docstring). ``tick(view, busy)`` with the ring's view
    returns the interval rows completed since the last call (dicts); ``warnings_raised`` / ``warnings_cleared``
    of each row say what changed."""

    NEEDED = ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "v1d_mps", "a1d_mps2", "x2_est_mps", "d_hat_n", "b_hat_nspm")

    def __init__(self, params: ConditionParams, press, rate_hz: float, commissioning: dict | None = None):
        from presscontrol.hydraulics import HydraulicModel

        self.p = params
        self.model = HydraulicModel(press)
        self.rate_hz = float(rate_hz)
        self.commissioning = {}
        self.source = {}
        learned = commissioning or {}
        for key, cfg_key in (("leakage", "commissioning_leakage"), ("friction_n", "commissioning_friction_n")):
            v = float(getattr(params, cfg_key))
            if v > 0.0:
                self.commissioning[key], self.source[key] = v, "config"
            elif key in learned and math.isfinite(learned[key]) and learned[key] > 0.0:
                self.commissioning[key], self.source[key] = _floored(key, learned[key]), "learned"
            else:
                self.source[key] = "learning"
        self._learn = {k: [] for k in KEYS}
        self.monitor = ConditionMonitor(dict(self.commissioning), MonitorParams(
            leakage_warn_ratio=params.leakage_warn_ratio, friction_warn_ratio=params.friction_warn_ratio,
            hysteresis=params.hysteresis, trend_cycles=params.trend_points))
        self.next_gen = None
        self.chunk: list[np.ndarray] = []
        self.chunk_n = 0
        self.chunk_busy = False
        self.chunk_rows = max(10, int(round(params.rest_window_s * self.rate_hz)))
        self.settle_rows = int(round(params.move_settle_s * self.rate_hz))
        self.missing: tuple = ()
        self.intervals = 0
        self.last: dict | None = None
        self._reset_interval(None)

    # ---------------------------------------------------------------------------------------- interval
    def _reset_interval(self, t0) -> None:
        self.t0 = t0
        self.rest_est: list[float] = []
        self.rest_u: list[float] = []
        self.rest_d: list[float] = []
        self.rest_rows = 0
        self.move = {"down": [0, 0.0, 0.0], "up": [0, 0.0, 0.0]}  # rows, sum v, sum d-hat
        self.b_sum = 0.0
        self.b_n = 0
        self.busy_rows = 0

    def tick(self, view, busy: bool) -> list[dict]:
        """Read the ring's new rows (``view``: a RingView with ``count``, ``index``, ``snapshot``); ``busy``:
        the supervisor saw the axis not holding under the controller (fault, disabled, identification)."""
        idx = view.index
        if self.missing or any(c not in idx for c in self.NEEDED):
            self.missing = tuple(c for c in self.NEEDED if c not in idx)
            return []
        count = view.count
        if self.next_gen is None or count < self.next_gen:
            self.next_gen = max(0, count - 1)
        want = count - self.next_gen
        if want <= 0:
            return []
        lo, rows = view.snapshot(last=want)
        self.next_gen = lo + rows.shape[0]
        if rows.shape[0] == 0:
            return []
        self.chunk_busy |= bool(busy)
        self.chunk.append(rows)
        self.chunk_n += rows.shape[0]
        out = []
        while self.chunk_n >= self.chunk_rows:
            allrows = np.concatenate(self.chunk) if len(self.chunk) > 1 else self.chunk[0]
            c, rest = allrows[: self.chunk_rows], allrows[self.chunk_rows:]
            self.chunk = [rest] if rest.shape[0] else []
            self.chunk_n = rest.shape[0]
            row = self._chunk(idx, c, self.chunk_busy)
            self.chunk_busy = bool(busy) and self.chunk_n > 0
            if row is not None:
                out.append(row)
        return out

    def _chunk(self, idx, c, busy) -> dict | None:
        t = c[:, idx["t_s"]]
        if self.t0 is None:
            self.t0 = float(t[0])
        en = c[:, idx["enabled"]] > 0.5 if "enabled" in idx else np.ones(len(t), bool)
        faults = c[:, idx["fault_bits"]] != 0.0 if "fault_bits" in idx else np.zeros(len(t), bool)
        if busy or not en.all() or faults.any():
            self.busy_rows += len(t)
        else:
            self._use(idx, c, t)
        if t[-1] - self.t0 >= self.p.interval_s - 0.5 / self.rate_hz:
            return self._close(float(t[-1]))
        return None

    def _use(self, idx, c, t) -> None:
        vd, ad = c[:, idx["v1d_mps"]], c[:, idx["a1d_mps2"]]
        x = c[:, idx["x1_m"]]
        if (vd == 0.0).all() and (ad == 0.0).all():
            tt = t - t.mean()
            p1, p2 = c[:, idx["p1_pa"]], c[:, idx["p2_pa"]]
            vx = float(np.polyfit(tt, x, 1)[0])
            if abs(vx) < self.p.rest_speed_mps:
                u = float(np.median(c[:, idx["u_v"]]))
                est = estimate_leakage(u, float(p1.mean()), float(p2.mean()), self.model, self.p.valve_gain_a_factor,
                                       self.p.valve_gain_b_factor, self.p.valve_overlap_v, x1_m=float(x.mean()),
                                       dp1_pa_s=float(np.polyfit(tt, p1, 1)[0]), dp2_pa_s=float(np.polyfit(tt, p2, 1)[0]),
                                       v_mps=vx)
                self.rest_est.append(est)
                self.rest_u.append(u)
                d = c[:, idx["d_hat_n"]]
                self.rest_d.append(float(d.mean()) if np.isfinite(d).all() else math.nan)
                self.rest_rows += len(t)
            return
        steady = (ad == 0.0) & (np.abs(vd) >= self.p.move_speed_min_mps)
        k = self.settle_rows
        if k:
            run = np.convolve(steady.astype(float), np.ones(k), mode="full")[: len(t)]
            steady &= run >= k
        v, d, b = c[:, idx["x2_est_mps"]], c[:, idx["d_hat_n"]], c[:, idx["b_hat_nspm"]]
        ok = steady & np.isfinite(d) & np.isfinite(b)
        for name, m in (("down", ok & (vd > 0.0)), ("up", ok & (vd < 0.0))):
            n = int(m.sum())
            if n:
                acc = self.move[name]
                acc[0] += n
                acc[1] += float(v[m].sum())
                acc[2] += float(d[m].sum())
        n = int(ok.sum())
        if n:
            self.b_sum += float(b[ok].sum())
            self.b_n += n

    def _close(self, t_end: float) -> dict:
        dn, up = self.move["down"], self.move["up"]
        b_hat = self.b_sum / self.b_n if self.b_n else math.nan
        friction = math.nan
        if dn[0] > 10 and up[0] > 10 and math.isfinite(b_hat):
            friction = estimate_friction(dn[1] / dn[0], dn[2] / dn[0], up[1] / up[0], up[2] / up[0], b_hat, self.model.Fc)
        row = {"t_s": t_end, "kind": "interval", "cycle": None, "leakage": _nanmedian(self.rest_est),
               "u_hold_v": _nanmedian(self.rest_u), "d_hat_rest_n": _nanmedian(self.rest_d), "b_hat_nspm": b_hat,
               "friction_n": friction, "rest_s": self.rest_rows / self.rate_hz,
               "move_s": (dn[0] + up[0]) / self.rate_hz, "busy_s": self.busy_rows / self.rate_hz}
        self._reset_interval(t_end)
        self.intervals += 1
        return self.add(row)

    # ---------------------------------------------------------------------------------------- trend
    def add(self, row: dict) -> dict:
        """Learn or trend one row's estimates (an interval's, or a part cycle's); the row gets its trends,
        the warnings in force, and ``warnings_raised`` / ``warnings_cleared`` / ``learned``."""
        learned = {}
        for key in KEYS:
            x = row.get(key)
            if self.source[key] == "learning" and x is not None and math.isfinite(x) and x > 0.0:
                self._learn[key].append(float(x))
                if len(self._learn[key]) >= self.p.learn_points:
                    self.commissioning[key] = learned[key] = _floored(key, float(np.median(self._learn[key])))
                    self.source[key] = "learned"
                    self.monitor.commissioning[key] = self.commissioning[key]
        before = set(self.monitor.active)
        est = {}
        for k in KEYS:  # (a value learned from is not also the trend's first point)
            x = row.get(k)
            ok = x is not None and math.isfinite(x) and self.source[k] != "learning" and k not in learned
            est[k] = float(x) if ok else math.nan
        raised = self.monitor.update(est)
        after = set(self.monitor.active)
        row["leakage_trend"] = self.monitor.trend("leakage")
        row["friction_trend"] = self.monitor.trend("friction_n")
        row["warnings"] = sorted(after)
        row["warnings_raised"] = [{"name": w.name, "text": w.text(), "trend": w.trend, "commissioning": w.commissioning,
                                   "ratio": round(w.ratio, 4), "threshold": w.threshold} for w in raised]
        row["warnings_cleared"] = sorted(before - after)
        row["learned"] = learned
        self.last = row
        return row

    def status(self) -> dict:
        active = self.monitor.active
        return {"enabled": True, "interval_s": self.p.interval_s, "intervals": self.intervals,
                "commissioning": {k: self.commissioning.get(k) for k in KEYS}, "source": dict(self.source),
                "trend": {k: _finite(self.monitor.trend(k)) for k in KEYS},
                "warnings": [{"name": w.name, "text": w.text(), "ratio": round(w.ratio, 4), "threshold": w.threshold}
                             for w in active.values()],
                "missing_columns": list(self.missing),
                "last": None if self.last is None else {k: _finite(v) if isinstance(v, float) else v
                                                        for k, v in self.last.items()
                                                        if k not in ("warnings_raised", "warnings_cleared", "learned")}}


def _finite(v):
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None


__all__ = ["ConditionParams", "ConditionTracker", "KEYS", "WARNINGS"]
