"""The press-cycle step sequencer: a plain per-cycle state machine over a recipe's steps.

``update(t_s, x1_m, x2_mps, force_n)`` runs once per control cycle, after the estimate and before the
reference (``presscontrol.cycle.pipeline.CyclePipeline`` calls it; so does the RT loop through the same
pipeline). It decides, from the measurement, whether the present step has ended, and sets what the
controller follows through the force-capable controller's narrow entry (``set_force``/``set_limits``,
:mod:`presscontrol.control.force`) and the pipeline's reference (``set_trajectory``). Nothing per cycle
allocates beyond the floats of the arithmetic: the statistics are plain floats, the force-displacement curve
goes into preallocated ``array('d')`` buffers; a step transition builds one reference object (at most a few
per press cycle).

Steps and their phases (docs/cycle.md has the whole story):

* ``approach``: a jerk-limited move with the force limit as an override; ends when the move has arrived,
  or early on contact (force above the free-motion model force by ``contact_force_n`` with the speed below
  ``contact_speed_ratio`` of the reference's, looked for only while the reference runs at
  ``contact_min_speed_ratio`` x ``speed_mps`` or faster, and held ``contact_confirm_s`` without a break).
* ``press`` (force): force mode. SEARCH: the force loop aims at the contact level (free-motion force +
  contact_force_n) and the speed-limit loop (ramped up from the present speed at ``accel_mps2``) moves the
  ram at ``speed_mps``; contact = the force loop has taken over and the speed has dropped, for
  ``contact_confirm_s`` without a break. RAMP: the force
  reference ramps to ``force_n`` (sin2 or linear, peak rate ``ramp_nps``). SETTLE: ends when |F - force_n|
  <= force_tolerance_n ("force reached": the hold starts). The position limit ``to_m`` is a limit loop; held
  there 50 ms short of the force, the part is NOK.
* ``press`` (position): a move to ``to_m`` at ``speed_mps`` with ``force_n`` as the force limit.
* ``hold``: force mode at the hold force (the press step's limits stay), or position hold; for ``dwell_s``.
* ``decompress``: the force reference ramps from the present force down to ``to_force_n``; ends once the ramp
  is done and F <= to_force_n + tolerance_n.
* ``return``: a move with the force limits.

Faults of the cycle (a step's timeout, the position limit in force mode, a position move held by its force
limit for LIMIT_NOK_S) make the part NOK and end the cycle safe: decompress (the recipe's next decompress step, or an implicit one at 2e5 N/s), then the recipe's
return step if there is one. A return (after a fault or after a decompress step's timeout) starts only if the
MEASURED force is at most RETURN_FORCE_MAX_N; otherwise (a stuck or offset sensor, NaN) the cycle ends NOK
holding the position. A non-finite force ends the cycle NOK at once, holding the position (from force mode at
the ram; a position move comes to rest smoothly). ``stop()`` (the operator) decompresses, then holds the
position: no return. When the cycle has ended (``done``) the pipeline holds the last position.
"""

from __future__ import annotations

import math
from array import array

from presscontrol.control.force import (
    MODE_FORCE,
    MODE_POSITION,
    SEL_FORCE,
    SEL_FMAX,
    SEL_FMIN,
    SEL_LIMIT,
)
from presscontrol.control.pipeline import Pipeline
from presscontrol.cycle.recipe import (
    RETURN_FORCE_MAX_N,
    ApproachStep,
    DecompressStep,
    HoldStep,
    PressStep,
    ReturnStep,
)
from presscontrol.params import Move
from presscontrol.trajectory import HoldTrajectory, MovesTrajectory, Trajectory

_INF = math.inf
_NAN = math.nan
_pi = math.pi
_sin = math.sin

IDLE, RUNNING, DONE = 0, 1, 2
PH_MOVE, PH_SEARCH, PH_RAMP, PH_SETTLE, PH_DWELL, PH_HOLD_END = range(6)
PHASE_NAMES = ("move", "search", "ramp", "settle", "dwell", "held")
#: a force-mode step held at its position limit this long without reaching its force makes the part NOK
XLIMIT_NOK_S = 0.05
#: a position move held by its force limit this long makes the part NOK (press to position: the force limit
#: was reached first) and ends the cycle safe
LIMIT_NOK_S = 0.1
#: force mode: the limiting position reference runs at most this far ahead of the ram
LEAD_M = 5e-4
#: slack on the contact confirmation time (float sums of the cycle period)
_CONFIRM_EPS_S = 1e-6


class ForceRamp:
    """A force reference from f0 to f1: sin2 (rate-continuous, peak rate ``rate``) or linear (rate ``rate``)."""

    __slots__ = ("f0", "df", "T", "t0", "sin2")

    def __init__(self):
        self.f0 = self.df = self.t0 = 0.0
        self.T = 0.0
        self.sin2 = True

    def start(self, t0, f0, f1, rate, sin2=True):
        self.t0 = t0
        self.f0 = f0
        self.df = f1 - f0
        self.sin2 = bool(sin2)
        d = abs(self.df)
        self.T = (0.5 * _pi * d / rate) if sin2 else d / rate

    def done(self, t) -> bool:
        return t - self.t0 >= self.T

    def value(self, t):
        """(f [N], df/dt [N/s]) at ``t``."""
        tau = t - self.t0
        T = self.T
        if tau >= T or T <= 0.0:
            return self.f0 + self.df, 0.0
        if tau <= 0.0:
            return self.f0, 0.0
        if self.sin2:
            s = _sin(0.5 * _pi * tau / T)
            return self.f0 + self.df * s * s, self.df * 0.5 * _pi / T * _sin(_pi * tau / T)
        return self.f0 + self.df * tau / T, self.df / T


class LeashReference(Trajectory):
    """Force mode's position reference for the speed/position limit: it advances at up to ``v_max`` (its
    speed ramping up from the ram's speed at the start with acceleration up to ``a_max`` and jerk ``j_max``:
    no acceleration step for the position law), never more than ``lead`` ahead of the ram and never past
    ``x_max``. ``advance`` runs once per cycle (plain floats); ``eval`` returns the state. While pinned to the
    ram (the part resists) its velocity is the ram's, bounded by the speed limit."""

    __slots__ = ("x", "v", "a", "j", "vr", "ar", "v_max", "a_max", "j_max", "x_max", "lead", "at_max")

    def __init__(self):
        self.start(0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)

    def start(self, x1, x2, v_max, a_max, j_max, x_max, lead):
        self.x = x1
        self.vr = x2 if 0.0 < x2 < v_max else (v_max if x2 >= v_max else 0.0)
        self.v = self.vr
        self.ar = self.a = self.j = 0.0
        self.v_max = v_max
        self.a_max = a_max
        self.j_max = j_max
        self.x_max = x_max
        self.lead = lead
        self.at_max = False
        self.start_m = x1
        self.end_m = x_max
        self.duration_s = _INF

    def advance(self, dt, x1, x2):
        vr = self.vr
        ar = self.ar
        jm = self.j_max
        j = 0.0
        if vr < self.v_max:
            if self.v_max - vr <= 0.5 * ar * ar / jm + ar * dt:  # bring the acceleration down to 0 at v_max
                j = -jm
            elif ar < self.a_max:
                j = jm
            ar += j * dt
            if ar > self.a_max:
                ar = self.a_max
            if ar < 0.0:
                ar = 0.0
            vr += ar * dt
            if vr >= self.v_max:
                vr = self.v_max
                ar = 0.0
        self.vr = vr
        self.ar = ar
        x = self.x + vr * dt
        v = vr
        a = ar
        cap = x1 + self.lead
        if x > cap:  # pinned to the ram
            x = cap
            v = x2 if x2 < vr else vr
            if v < 0.0:
                v = 0.0
            a = j = 0.0
        if x >= self.x_max:
            x = self.x_max
            v = a = j = 0.0
            self.at_max = True
        else:
            self.at_max = False
        self.x = x
        self.v = v
        self.a = a
        self.j = j

    def eval(self, t_s):
        return self.x, self.v, self.a, self.j


class Sequencer:
    """The per-cycle state machine of one recipe, acting on a CyclePipeline (``pipe``): its force-capable
    controller (``pipe.controller``), its reference (``pipe.set_trajectory``) and its model (free-motion
    force for contact detection). See the module docstring."""

    def __init__(self, recipe, pipe, curve_points: int | None = None):
        self.recipe = recipe
        self.pipe = pipe
        self.model = pipe.model
        self.steps = tuple(recipe.steps)
        n = len(self.steps)
        self.t_start = [_NAN] * n
        self.t_end = [_NAN] * n
        self._implicit_dec = DecompressStep(name="decompress (abort)")
        cap = int(recipe.curve_max_points if curve_points is None else curve_points)
        self.curve_cap = cap
        self.curve_t = array("d", bytes(8 * cap))
        self.curve_x = array("d", bytes(8 * cap))
        self.curve_f = array("d", bytes(8 * cap))
        self.curve_step = array("b", bytes(cap))
        self.every = int(recipe.curve_every_cycles)
        self.ramp = ForceRamp()
        self._press_force = _NAN
        self.leash = LeashReference()
        self._clear()

    def _clear(self):
        self.state = IDLE
        self.k = -1
        self.step = None
        self.phase = PH_MOVE
        self.t0_step = 0.0
        self.t_cycle0 = 0.0
        self.t_cycle1 = _NAN
        self.stopping = False
        self.aborting = False
        self._allow_return = True
        self._k_abort = -1
        self.nok_reason = ""
        self.n_curve = 0
        self.curve_truncated = False
        self._cyc = 0
        self.peak_force = -_INF
        self.peak_x = _NAN
        self.contact_x = self.contact_f = self.contact_t = _NAN
        self.hold_n = 0
        self.hold_sum = 0.0
        self.hold_min = _INF
        self.hold_max = -_INF
        self.hold_t0 = self.hold_t1 = _NAN
        self.hold_set = _NAN
        self.hold_err_max = 0.0
        self.final_x = _NAN
        self.fd = 0.0
        self.f_contact_level = 0.0
        self._press_step = None
        self.handback = False
        self._leash_on = False
        self._t_prev = _NAN
        self.t_xlim = _NAN
        self._tc = self._xc = self._fc = _NAN
        for i in range(len(self.t_start)):
            self.t_start[i] = _NAN
            self.t_end[i] = _NAN
        self._press_force = _NAN

    # ---- commands
    def start(self, t_s, x1_m, x2_mps, force_n) -> None:
        """Begin the cycle at its first step (at ``t_s``, from the measured state)."""
        self._clear()
        self.state = RUNNING
        self.t_cycle0 = t_s
        self._begin(0, t_s, x1_m, x2_mps, force_n)

    def stop(self, t_s, x1_m, x2_mps, force_n) -> None:
        """The operator's stop: decompress (if pressing), then hold the position; the part is NOK."""
        if self.state != RUNNING or self.stopping:
            return
        self.stopping = True
        self._fail("stopped by the operator")
        self._to_decompress(t_s, x1_m, x2_mps, force_n, allow_return=False)
        self._allow_return = False  # also when a fault had already started the way down

    @property
    def done(self) -> bool:
        return self.state == DONE

    @property
    def ok(self) -> bool:
        return self.state == DONE and not self.nok_reason

    # ---- transitions (allocate at most a reference; not per cycle)
    def _fail(self, reason):
        if not self.nok_reason:
            self.nok_reason = reason

    def _move(self, t, x1, to, v, a, j):
        self.pipe.set_trajectory(MovesTrajectory(x1, (Move(to_m=to, v_max_mps=v, a_max_mps2=a, j_max_mps3=j, dwell_s=0.0),)), t)

    def _hold_here(self, t, x1):
        self.pipe.set_trajectory(HoldTrajectory(x1), t)

    def _end_step(self, t):
        k = self.k
        if 0 <= k < len(self.t_end) and self.t_end[k] != self.t_end[k]:
            self.t_end[k] = t

    def _begin(self, k, t, x1, x2, F):
        self._end_step(t)
        if k >= len(self.steps):
            self.k = k
            self._finish(t, x1)
            return
        self.k = k
        self.t_start[k] = t
        self._enter(self.steps[k], t, x1, x2, F)

    def _position_mode(self, t, x1, fmax=_INF, fmin=-_INF, hold=True):
        c = self.pipe.controller
        if c.fmode == MODE_FORCE:
            c.set_force(MODE_POSITION, fmax=fmax, fmin=fmin)
            if hold:
                self._hold_here(t, x1)
            self.handback = True  # the pipeline restarts the position law from the measurement (bumpless)
        c.set_limits(False)
        self._leash_on = False
        c.set_force(MODE_POSITION, fmax=fmax, fmin=fmin)

    def _force_mode(self, t, x1, x2, fd):
        """Enter (or stay in) force mode at the force reference ``fd``, with the last press step's speed and
        position limits (the leash) when there was one."""
        c = self.pipe.controller
        if c.fmode != MODE_FORCE or not self._leash_on:
            ps = self._press_step
            if ps is not None:
                self.leash.start(x1, x2, ps.speed_mps, ps.accel_mps2, ps.jerk_mps3, ps.to_m, LEAD_M)
                self.pipe.set_trajectory(self.leash, t)
                self._leash_on = True
                c.set_limits(True)
            else:
                self._hold_here(t, x1)
                c.set_limits(False)
        self.fd = fd
        c.set_force(MODE_FORCE, fd, 0.0)

    def _enter(self, s, t, x1, x2, F):
        c = self.pipe.controller
        self.step = s
        self.t0_step = t
        self.t_xlim = _NAN
        self._tc = _NAN
        if isinstance(s, (ApproachStep, ReturnStep)):
            self.phase = PH_MOVE
            self._position_mode(t, x1, s.force_limit_n, s.pull_limit_n, hold=False)
            self._move(t, x1, s.to_m, s.speed_mps, s.accel_mps2, s.jerk_mps3)
        elif isinstance(s, PressStep):
            self._press_force = s.force_n
            if s.mode == "position":
                self.phase = PH_MOVE
                self._position_mode(t, x1, s.force_n, s.pull_limit_n, hold=False)
                self._move(t, x1, s.to_m, s.speed_mps, s.accel_mps2, s.jerk_mps3)
            else:
                self.phase = PH_SEARCH
                self._press_step = s
                self._leash_on = False  # a new press step: new limits
                free = self._free(s.speed_mps)
                self.f_contact_level = (free if free > F else F) + s.contact_force_n
                self._force_mode(t, x1, x2, self.f_contact_level)
        elif isinstance(s, HoldStep):
            self.phase = PH_DWELL
            self.hold_t0 = t
            if s.mode == "force":
                f = s.force_n if s.force_n is not None else self._press_force
                self.hold_set = f
                f0 = self.fd if c.fmode == MODE_FORCE else F
                self._force_mode(t, x1, x2, f0)
                self.ramp.start(t, f0, f, 1e5)  # a change of level within the hold (none if equal)
            else:
                self.hold_set = _NAN
                lim = s.force_limit_n if s.force_limit_n is not None else (
                    self._press_force if self._press_force == self._press_force else _INF)
                self._position_mode(t, x1, lim)
        elif isinstance(s, DecompressStep):
            self.phase = PH_RAMP
            f0 = self.fd if c.fmode == MODE_FORCE else F
            self._force_mode(t, x1, x2, f0)
            self.ramp.start(t, f0, s.to_force_n, s.rate_nps, s.profile == "sin2")

    def _to_decompress(self, t, x1, x2, F, allow_return=True):
        """End the cycle safe: the recipe's next decompress step (or an implicit one) if pressing, then the
        recipe's return step after the abort point (if allowed), else hold the position."""
        if self.aborting:
            return
        self.aborting = True
        self._allow_return = allow_return
        k0 = self.k
        self._k_abort = k0
        self._end_step(t)
        if isinstance(self.step, DecompressStep):
            return  # already on the way down; its end decides what follows
        imp = self._implicit_dec
        if self.pipe.controller.fmode == MODE_FORCE or F > imp.to_force_n + imp.tolerance_n:
            for i in range(k0 + 1, len(self.steps)):
                if isinstance(self.steps[i], DecompressStep):
                    self.k = i
                    self.t_start[i] = t
                    self._enter(self.steps[i], t, x1, x2, F)
                    return
            self.k = -2  # the implicit step is not one of the recipe's
            self._enter(imp, t, x1, x2, F)
            return
        self._after_decompress(t, x1, x2, F)

    def _after_decompress(self, t, x1, x2, F):
        self._end_step(t)
        if self._allow_return and F <= RETURN_FORCE_MAX_N:  # NaN: not known to be unloaded, no return
            for i in range(self._k_abort + 1, len(self.steps)):
                if isinstance(self.steps[i], ReturnStep):
                    self.k = i
                    self.t_start[i] = t
                    self._enter(self.steps[i], t, x1, x2, F)
                    self._allow_return = False  # a failing return then holds
                    return
        self._position_mode(t, x1)
        self._hold_here(t, x1)
        self._finish(t, x1)

    def _hold_end(self, t, x1):
        """End the cycle at once holding the position (the force is not known): from force mode a position
        hold at the ram (bumpless hand-back); in a position move the reference comes to rest smoothly."""
        self._end_step(t)
        if self.pipe.controller.fmode == MODE_FORCE:
            self._position_mode(t, x1)
        else:
            self._position_mode(t, x1)
            Pipeline.hold(self.pipe)
            self.pipe.t0 = t
        self._finish(t, x1)

    def _finish(self, t, x1):
        self.state = DONE
        self.t_cycle1 = t
        self.final_x = x1
        self.phase = PH_HOLD_END
        self._position_mode(t, x1)

    # ---- the cycle
    def update(self, t, x1, x2, F) -> None:
        """One control cycle (see the module docstring)."""
        if self.state != RUNNING:
            return
        # statistics and the curve
        if F > self.peak_force:
            self.peak_force = F
            self.peak_x = x1
        cyc = self._cyc
        self._cyc = cyc + 1
        if cyc % self.every == 0:
            n = self.n_curve
            if n < self.curve_cap:
                self.curve_t[n] = t
                self.curve_x[n] = x1
                self.curve_f[n] = F
                self.curve_step[n] = self.k if self.k < len(self.steps) else -1
                self.n_curve = n + 1
            else:
                self.curve_truncated = True
        if self._leash_on:
            tp = self._t_prev
            self.leash.advance(t - tp if t > tp else 0.0, x1, x2)
        self._t_prev = t
        if not (-_INF < F < _INF):
            # NaN or infinite force (a transducer fault): no decision of the cycle can be taken on it
            self._fail(f"force measurement not finite ({F}) in step {self.step.name}: the position is held")
            self._hold_end(t, x1)
            return
        s = self.step
        c = self.pipe.controller
        tau = t - self.t0_step
        timeout = getattr(s, "timeout_s", _INF)
        if tau > timeout and not isinstance(s, HoldStep):
            if isinstance(s, DecompressStep):
                self._fail(f"timeout in step {s.name} ({timeout:g} s) at {F:.0f} N"
                           + ("" if F <= RETURN_FORCE_MAX_N else ": the position is held, no return"))
            else:
                self._fail(f"timeout in step {s.name} ({timeout:g} s)")
            if self.aborting or isinstance(s, (ReturnStep, DecompressStep)):
                if isinstance(s, ReturnStep):
                    self._allow_return = False
                if not self.aborting:  # the recipe's own decompress step: what follows it
                    self.aborting = True
                    self._k_abort = self.k
                self._after_decompress(t, x1, x2, F)
            else:
                self._to_decompress(t, x1, x2, F, allow_return=not self.stopping)
            return
        if isinstance(s, ApproachStep):
            if s.contact_force_n is not None:
                p = self.pipe
                m = self.model
                free = m.m * p.a1d - m.G + m.b * p.v1d + m.friction(p.v1d)
                if (p.v1d >= s.contact_min_speed_ratio * s.speed_mps and F - free > s.contact_force_n
                        and x2 < s.contact_speed_ratio * p.v1d):
                    if self._confirmed(t, x1, F, s.contact_confirm_s):
                        self._contact(self._tc, self._xc, self._fc)
                        self._begin(self.k + 1, t, x1, x2, F)
                        return
                else:
                    self._tc = _NAN
            if self._arrived(t, x1, s.to_m, s.position_tolerance_m):
                self._begin(self.k + 1, t, x1, x2, F)
            else:
                self._limit_held(t, c, s, x1, x2, F)
        elif isinstance(s, ReturnStep):
            if self._arrived(t, x1, s.to_m, s.position_tolerance_m):
                self.final_x = x1
                self._begin(self.k + 1, t, x1, x2, F)
            elif self._limit_held(t, c, s, x1, x2, F):
                pass
        elif isinstance(s, PressStep):
            if s.mode == "position":
                if self.contact_t != self.contact_t and F - self._free(x2) > s.contact_force_n:
                    self._contact(t, x1, F)
                if self._arrived(t, x1, s.to_m, s.position_tolerance_m):
                    self._begin(self.k + 1, t, x1, x2, F)
                else:
                    self._limit_held(t, c, s, x1, x2, F)
                return
            ph = self.phase
            if ph == PH_SEARCH:
                if (c.sel == SEL_FORCE and F > self.f_contact_level - 0.5 * s.contact_force_n
                        and x2 < s.contact_speed_ratio * s.speed_mps):
                    if self._confirmed(t, x1, F, s.contact_confirm_s):
                        self._contact(self._tc, self._xc, self._fc)
                        self.phase = PH_RAMP
                        self.ramp.start(t, self.fd, s.force_n, s.ramp_nps, s.profile == "sin2")
                else:
                    self._tc = _NAN
            elif ph == PH_RAMP:
                f, fdot = self.ramp.value(t)
                self.fd = f
                c.set_force(MODE_FORCE, f, fdot)
                if self.ramp.done(t):
                    self.phase = PH_SETTLE
            elif ph == PH_SETTLE:
                if abs(F - s.force_n) <= s.force_tolerance_n:
                    self._begin(self.k + 1, t, x1, x2, F)
                    return
            if c.sel == SEL_LIMIT and self.leash.at_max and F < s.force_n - s.force_tolerance_n:
                if self.t_xlim != self.t_xlim:
                    self.t_xlim = t
                elif t - self.t_xlim >= XLIMIT_NOK_S:
                    self._fail(f"position limit {s.to_m:g} m reached at {F:.0f} N in step {s.name}")
                    self._to_decompress(t, x1, x2, F)
            else:
                self.t_xlim = _NAN
        elif isinstance(s, HoldStep):
            self.hold_n += 1
            self.hold_sum += F
            if F < self.hold_min:
                self.hold_min = F
            if F > self.hold_max:
                self.hold_max = F
            if s.mode == "force":
                f, fdot = self.ramp.value(t)
                self.fd = f
                c.set_force(MODE_FORCE, f, fdot)
                if tau >= self.recipe.evaluation.hold_settle_s:
                    e = F - self.hold_set
                    e = -e if e < 0.0 else e
                    if e > self.hold_err_max:
                        self.hold_err_max = e
            if tau >= s.dwell_s:
                self.hold_t1 = t
                self._begin(self.k + 1, t, x1, x2, F)
        elif isinstance(s, DecompressStep):
            f, fdot = self.ramp.value(t)
            self.fd = f
            c.set_force(MODE_FORCE, f, fdot)
            if self.ramp.done(t) and F <= s.to_force_n + s.tolerance_n and -s.settle_speed_mps <= x2 <= s.settle_speed_mps:
                if self.aborting:
                    self._after_decompress(t, x1, x2, F)
                else:
                    self._begin(self.k + 1, t, x1, x2, F)

    def _limit_held(self, t, c, s, x1, x2, F) -> bool:
        """A position move held by its force limit for LIMIT_NOK_S: the part is NOK and the cycle ends safe
        (the reference would otherwise run away from the ram, into the following-error monitor)."""
        if c.sel == SEL_FMAX or c.sel == SEL_FMIN:
            if self.t_xlim != self.t_xlim:
                self.t_xlim = t
            elif t - self.t_xlim >= LIMIT_NOK_S:
                lim = c.fmax if c.sel == SEL_FMAX else c.fmin
                self._fail(f"force limit {lim:.0f} N held the ram at {x1 * 1e3:.3f} mm in step {s.name}")
                if isinstance(s, ReturnStep):
                    self._allow_return = False
                    self._after_decompress(t, x1, x2, F)
                else:
                    self._to_decompress(t, x1, x2, F, allow_return=not self.stopping)
                return True
        else:
            self.t_xlim = _NAN
        return False

    def _free(self, v):
        m = self.model
        return -m.G + m.b * v + m.friction(v)

    def _confirmed(self, t, x1, F, confirm_s) -> bool:
        """The contact condition holds in this cycle: True once it has held for ``confirm_s`` without a break
        (its first cycle's time, position and force are kept in _tc, _xc, _fc; the caller resets _tc on a
        break)."""
        if self._tc != self._tc:
            self._tc = t
            self._xc = x1
            self._fc = F
        return t - self._tc >= confirm_s - _CONFIRM_EPS_S

    def _contact(self, t, x1, F):
        if self.contact_t != self.contact_t:
            self.contact_t = t
            self.contact_x = x1
            self.contact_f = F

    def _arrived(self, t, x1, to, tol):
        p = self.pipe
        return t - p.t0 >= p.trajectory.duration_s and abs(x1 - to) <= tol

    # ---- after the cycle (allocates: not for the 1 kHz path)
    def step_times(self) -> list[dict]:
        out = []
        for s, a, b in zip(self.steps, self.t_start, self.t_end):
            if a == a:
                out.append({"name": s.name, "type": s.TYPE, "t_start_s": a, "t_end_s": b if b == b else None})
        return out

    def curve(self):
        """(t, x, F, step index) of the recorded points, as lists."""
        n = self.n_curve
        return (self.curve_t[:n].tolist(), self.curve_x[:n].tolist(), self.curve_f[:n].tolist(),
                self.curve_step[:n].tolist())

    def key_values(self) -> dict:
        nan = None
        hn = self.hold_n
        dwell = (self.hold_t1 - self.hold_t0) if (self.hold_t1 == self.hold_t1 and self.hold_t0 == self.hold_t0) else nan
        return {
            "peak_force_n": _num(self.peak_force),
            "peak_position_m": _num(self.peak_x),
            "contact_position_m": _num(self.contact_x),
            "contact_force_n": _num(self.contact_f),
            "final_position_m": _num(self.final_x),
            "hold_force_mean_n": (self.hold_sum / hn) if hn else nan,
            "hold_force_min_n": _num(self.hold_min) if hn else nan,
            "hold_force_max_n": _num(self.hold_max) if hn else nan,
            "hold_force_error_max_n": self.hold_err_max if hn and self.hold_set == self.hold_set else nan,
            "hold_setpoint_n": _num(self.hold_set),
            "dwell_s": dwell,
            "hold_start_s": _num(self.hold_t0),
            "cycle_time_s": (self.t_cycle1 - self.t_cycle0) if self.t_cycle1 == self.t_cycle1 else nan,
        }


def _num(v):
    return v if (v == v and v not in (_INF, -_INF)) else None


__all__ = ["Sequencer", "ForceRamp", "IDLE", "RUNNING", "DONE", "PHASE_NAMES"]
