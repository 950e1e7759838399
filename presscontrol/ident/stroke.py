"""The identification stroke: steps, ramps and chirps of the valve command, guarded to a position window.

A recipe file (``config/recipes/identify.yaml``) holds one mapping ``identify:`` (:class:`IdentStroke`):

* the window ``centre_m +- window_m`` the ram must stay in (checked against the soft limits of the press
  configuration, ``service.soft_limit_margin_m``);
* ``segments``: the excitation, in order: ``step`` (a constant command level), ``ramp`` (a linear sweep of the
  command), ``chirp`` (a sine sweeping ``f0_hz`` -> ``f1_hz``, exponential in frequency, with an offset) and
  ``hold`` (no excitation);
* a light position loop ``u_fb = -guard_gain (x - centre)``, limited to ``+-guard_limit_v``, added to the
  excitation so that leakage, gravity and the asymmetry of the cylinder do not walk the ram out of the window;
* the guard: when the ram leaves the window the excitation is suspended (its clock stops) and the position
  loop, at ``return_gain_v_per_m``, brings the ram back; once it is within half the window the excitation
  resumes where it stopped. The command never exceeds ``max_command_v``, chosen at load time from the
  model's velocity per volt so that the ram stays below ``max_speed_mps`` (and the operator's move speed).

:class:`StrokeGenerator` has the pipeline interface of :mod:`presscontrol.sim.runner` (``columns``,
``values``, ``reset``, ``step``) so the same object runs offline (``pressctl sim`` on a scenario with
``identify:``) and in a 1 kHz loop: plain floats, no allocation in ``step``. The safety monitors of the loop
(velocity, pressure, following error off: there is no reference to follow) stay what they are.

The recorded signals the fit uses are those a real press records: the measured position and pressures and
the command (``pressctl identify``, :mod:`presscontrol.ident.fit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from presscontrol.errors import ConfigError
from presscontrol.params import from_mapping, param, section

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class StepSegment:
    """A constant command level for a while (a step from the previous segment's last command)."""

    TYPE = "step"
    level_v: float = param(0.5, "V", "command level (positive moves the ram down)", -10.0, 10.0)
    duration_s: float = param(0.4, "s", "how long the level is held", 1e-3, 60.0)


@dataclass(frozen=True)
class RampSegment:
    """A linear sweep of the command from ``from_v`` to ``to_v`` (slow ramps through null show the overlap)."""

    TYPE = "ramp"
    from_v: float = param(-0.3, "V", "command at the start", -10.0, 10.0)
    to_v: float = param(0.3, "V", "command at the end", -10.0, 10.0)
    duration_s: float = param(2.0, "s", "sweep time", 1e-3, 60.0)


@dataclass(frozen=True)
class ChirpSegment:
    """``offset_v + amplitude_v sin(phase(t))`` with the frequency sweeping exponentially from f0 to f1."""

    TYPE = "chirp"
    amplitude_v: float = param(0.8, "V", "amplitude", 0.0, 10.0)
    offset_v: float = param(0.0, "V", "constant part", -10.0, 10.0)
    f0_hz: float = param(0.5, "Hz", "start frequency", 1e-3, 200.0)
    f1_hz: float = param(20.0, "Hz", "end frequency", 1e-3, 200.0)
    duration_s: float = param(5.0, "s", "sweep time", 1e-3, 60.0)


@dataclass(frozen=True)
class HoldSegment:
    """No excitation: the light position loop alone (lets the ram and the pressures settle)."""

    TYPE = "hold"
    duration_s: float = param(0.3, "s", "hold time", 1e-3, 60.0)


Segment = StepSegment | RampSegment | ChirpSegment | HoldSegment


@dataclass(frozen=True)
class IdentStroke:
    """The identification stroke (``identify:`` of a recipe): an excitation of the valve command in both
    directions at low speed, guarded to a position window (presscontrol/ident/stroke.py)."""

    description: str = param("", "-", "one line shown in reports")
    centre_m: float = param(0.105, "m", "centre of the position window; the ram is brought here first", 0.0, 10.0)
    window_m: float = param(0.04, "m", "half-width of the window: outside centre +- window the excitation pauses", 1e-3, 5.0)
    settle_s: float = param(0.5, "s", "position loop only, before the first segment and after the last", 0.0, 60.0)
    guard_gain_v_per_m: float = param(20.0, "V/m", "light position loop around the centre, added to the excitation", 0.0, 1e5)
    guard_limit_v: float = param(0.3, "V", "limit of that loop's share of the command", 0.0, 10.0)
    return_gain_v_per_m: float = param(100.0, "V/m", "position loop gain while outside the window (bringing the ram back)", 0.0, 1e5)
    max_command_v: float = param(1.0, "V", "no command beyond +- this (checked against max_speed_mps)", 1e-3, 10.0)
    max_speed_mps: float = param(0.05, "m/s", "the ram's speed the excitation may reach at most (estimated from the model at load time)", 1e-4, 1.0)
    segments: tuple[Segment, ...] = param([], "-", "the excitation, in order; each item has a 'type' (at least one)")

    def check(self):
        out = []
        if not self.segments:
            out.append(("segments", [], "at least one segment"))
        for i, s in enumerate(self.segments):
            peak = _segment_peak(s)
            if peak > self.max_command_v:
                out.append((f"segments[{i}]", round(peak, 6), f"a command within +-max_command_v ({self.max_command_v:g} V)"))
            if isinstance(s, ChirpSegment) and s.f1_hz == s.f0_hz:
                out.append((f"segments[{i}].f1_hz", s.f1_hz, "a frequency different from f0_hz (a sweep)"))
        return out

    @property
    def duration_s(self) -> float:
        """Settle + every segment + settle [s] (the guard's pauses come on top)."""
        return 2.0 * self.settle_s + sum(s.duration_s for s in self.segments)


@dataclass(frozen=True)
class IdentRecipe:
    """config/recipes/identify.yaml: the identification stroke."""

    identify: IdentStroke = section(IdentStroke, "the identification stroke")


def _segment_peak(s) -> float:
    if isinstance(s, StepSegment):
        return abs(s.level_v)
    if isinstance(s, RampSegment):
        return max(abs(s.from_v), abs(s.to_v))
    if isinstance(s, ChirpSegment):
        return abs(s.offset_v) + s.amplitude_v
    return 0.0


def speed_per_volt(press) -> float:
    """Upper estimate of the ram's steady speed per volt of command [m/s/V], both directions, with 30 % on the
    model's flow gain (a real valve's edges spread): the orifice drop from the steady pressures with gravity."""
    from presscontrol.hydraulics import HydraulicModel

    m = HydraulicModel(press)
    out = 0.0
    for sign in (1.0, -1.0):
        p1, p2 = m.steady_pressures(sign, 0.0, m.G)
        if sign > 0:
            v = m.kqv * math.sqrt(max(m.ps - p1, 0.0)) / m.A1
        else:
            v = m.kqv * math.sqrt(max(m.ps - p2, 0.0)) / m.A2
        out = max(out, v)
    return 1.3 * out


def check_stroke_against_press(stroke: IdentStroke, config) -> list:
    """Cross-file checks: the window inside the soft limits, the speed within the stroke's and the operator's
    limits. ``config`` is a loaded press configuration."""
    out = []
    press = config.press
    margin = config.service.soft_limit_margin_m
    lo, hi = stroke.centre_m - stroke.window_m, stroke.centre_m + stroke.window_m
    if lo < margin or hi > press.stroke_m - margin:
        out.append(("identify.window_m", stroke.window_m,
                    f"a window centre_m +- window_m ({lo:g}..{hi:g} m) inside the soft limits "
                    f"[{margin:g}, {press.stroke_m - margin:g}] m (service.soft_limit_margin_m)"))
    vmax = config.service.move_speed_max_mps
    if stroke.max_speed_mps > vmax:
        out.append(("identify.max_speed_mps", stroke.max_speed_mps,
                    f"a speed within service.move_speed_max_mps ({vmax:g} m/s)"))
    kv = speed_per_volt(press)
    if stroke.max_command_v * kv > stroke.max_speed_mps:
        out.append(("identify.max_command_v", stroke.max_command_v,
                    f"at most {stroke.max_speed_mps / kv:.3g} V: the press moves up to {kv * 1e3:.1f} mm/s per volt "
                    f"(flow gain + 30 %), max_speed_mps is {stroke.max_speed_mps:g} m/s"))
    return out


def load_stroke(path, config=None) -> IdentStroke:
    """Load and validate a recipe with ``identify:``; with ``config`` (a press configuration) also check it
    against the press. Every problem names the file and the key."""
    from presscontrol.yamlio import read_yaml

    path = Path(path)
    data = read_yaml(path)
    if "identify" not in data:
        raise ConfigError([("identify", None, "a mapping 'identify:' (an identification stroke)")], source=str(path))
    try:
        rec = from_mapping(IdentRecipe, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    if config is not None:
        problems = check_stroke_against_press(rec.identify, config)
        if problems:
            raise ConfigError(problems, source=str(path))
    return rec.identify


# ---------------------------------------------------------------------------------------------- generator
_K_STEP, _K_RAMP, _K_CHIRP, _K_HOLD = 0, 1, 2, 3


class StrokeGenerator:
    """The excitation of an :class:`IdentStroke` with the pipeline interface (see the module docstring).

    ``values``: ``x1d_m`` (the window centre), ``u_exc_v`` (excitation), ``u_fb_v`` (position loop),
    ``u_v`` (their sum, limited), ``ident_active`` (1 while the excitation runs, 0 while settling or
    guarding), ``ident_segment`` (index, -1 before, len(segments) after), ``ident_guard`` (1 while outside the
    window). ``done`` is True once the last settle is over.
    """

    __slots__ = ("stroke", "values", "done", "_seg", "_starts", "_end", "_tau", "_t_prev", "_t0",
                 "_guard", "_c", "_w", "_kg", "_lim", "_kr", "_umax", "_settle", "_first")
    columns = ("x1d_m", "u_exc_v", "u_fb_v", "u_v", "ident_active", "ident_segment", "ident_guard")

    def __init__(self, stroke: IdentStroke):
        self.stroke = stroke
        segs = []
        start = 0.0
        starts = []
        for s in stroke.segments:
            starts.append(start)
            if isinstance(s, StepSegment):
                segs.append((_K_STEP, s.duration_s, s.level_v, 0.0, 0.0, 0.0))
            elif isinstance(s, RampSegment):
                segs.append((_K_RAMP, s.duration_s, s.from_v, (s.to_v - s.from_v) / s.duration_s, 0.0, 0.0))
            elif isinstance(s, ChirpSegment):
                # exponential sweep: f(t) = f0 k^t, phase = 2 pi f0 (k^t - 1)/ln k, k = (f1/f0)^(1/T)
                lnk = math.log(s.f1_hz / s.f0_hz) / s.duration_s
                segs.append((_K_CHIRP, s.duration_s, s.offset_v, s.amplitude_v, s.f0_hz, lnk))
            else:
                segs.append((_K_HOLD, s.duration_s, 0.0, 0.0, 0.0, 0.0))
            start += s.duration_s
        self._seg = tuple(segs)
        self._starts = tuple(starts)
        self._end = start
        self._c = float(stroke.centre_m)
        self._w = float(stroke.window_m)
        self._kg = float(stroke.guard_gain_v_per_m)
        self._lim = float(stroke.guard_limit_v)
        self._kr = float(stroke.return_gain_v_per_m)
        self._umax = float(stroke.max_command_v)
        self._settle = float(stroke.settle_s)
        self.values = [0.0] * len(self.columns)
        self.reset(0.0, self._c, 0.0, 0.0)

    def reset(self, t_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> None:
        self._t0 = float(t_s)
        self._t_prev = float(t_s)
        self._tau = -self._settle  # excitation clock: < 0 settling, [0, end) segments, >= end final settle
        self._guard = False
        self._first = True
        self.done = False
        v = self.values
        v[0] = self._c
        v[1] = v[2] = v[3] = v[4] = 0.0
        v[5] = -1.0
        v[6] = 0.0

    def excitation(self, tau: float) -> tuple[float, int]:
        """(command [V], segment index) of the excitation at excitation time ``tau`` [s]."""
        if tau < 0.0:
            return 0.0, -1
        starts = self._starts
        n = len(starts)
        if tau >= self._end:
            return 0.0, n
        # segments are few (tens): a linear scan is cheaper than bisect's call overhead
        i = n - 1
        while starts[i] > tau:
            i -= 1
        kind, dur, a, b, f0, lnk = self._seg[i]
        r = tau - starts[i]
        if kind == _K_STEP:
            return a, i
        if kind == _K_RAMP:
            return a + b * r, i
        if kind == _K_CHIRP:
            return a + b * math.sin(_TWO_PI * f0 * math.expm1(lnk * r) / lnk), i
        return 0.0, i

    def step(self, t_s: float, dt_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> float:
        v = self.values
        if not math.isfinite(x1_m):
            v[1] = v[2] = v[3] = v[4] = 0.0
            return 0.0
        if self._first:
            dt = 0.0
            self._first = False
        else:
            dt = t_s - self._t_prev
            if dt < 0.0:
                dt = 0.0
        self._t_prev = t_s
        e = x1_m - self._c
        ae = -e if e < 0.0 else e
        if self._guard:
            if ae < 0.5 * self._w:
                self._guard = False
        elif ae > self._w:
            self._guard = True
        if self._guard:
            u_exc = 0.0
            u_fb = -self._kr * e
            active = 0.0
            seg = v[5]
        else:
            self._tau += dt
            u_exc, iseg = self.excitation(self._tau)
            seg = float(iseg)
            u_fb = -self._kg * e
            lim = self._lim
            u_fb = lim if u_fb > lim else (-lim if u_fb < -lim else u_fb)
            active = 1.0 if 0.0 <= self._tau < self._end else 0.0
            if self._tau >= self._end + self._settle:
                self.done = True
        u = u_exc + u_fb
        um = self._umax
        u = um if u > um else (-um if u < -um else u)
        v[1] = u_exc
        v[2] = u_fb
        v[3] = u
        v[4] = active
        v[5] = seg
        v[6] = 1.0 if self._guard else 0.0
        return u
