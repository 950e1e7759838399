"""The simulated press: the hydraulic model of eqs (1)-(7) plus what a controller cannot know.

The physics of eqs (1)-(7) is :meth:`presscontrol.hydraulics.HydraulicModel.derivative`, called in every RK4
stage. This module adds, around that call:

* the valve spool: a 2nd-order lag (``valve.bandwidth_hz``, ``valve.damping``) driven by the held command.
  It is linear and independent of the hydraulics, so it is solved *exactly* over each sub-step (2x2 matrix
  exponential, precomputed for h/2 and h) and the RK4 stages see the exact spool position at t, t+h/2, t+h;
* spool overlap (dead band ``valve.overlap_v``), per-chamber edge gain factors;
* laminar null leakage on each of the four metering edges (present at null: the ram drifts slowly);
* the holding valve (a leak-free 2/2 poppet in the rod-side line): closed, no valve flow and no valve leakage
  to or from chamber 2, so the ram is held by trapped oil;
* the valve's enable (``valve_enabled``, wired to the I/O node): removed, the valve takes its fail-safe
  position BY ITSELF (``valve.fail_safe``). 'center': the spool goes to null. 'vent': the spool goes to null
  and a fail-safe travel ``fail_safe_pos`` (0 = operating range, 1 = fail-safe position) follows the same
  2nd-order dynamics to 1, opening A->T and B->T (``valve.fail_safe_opening`` of the full opening, the
  orifice law of :mod:`presscontrol.hydraulics`) and covering the P edges (their null leakage goes to zero);
* the relief valve on the cap side, the rod side, both or none (linear flow above the cracking pressure),
  connected at the cylinder port (it works whether or not the holding valve is closed);
* the cavitation floor: a chamber pressure never goes below ``plant.cavitation_pa``;
* hard end stops at 0 and L: no penetration, velocity into the stop is zeroed (a plastic impact), pressure
  builds against the stop;
* Stribeck and pressure-dependent seal friction on top of the nominal Fco tanh(v/v_s);
* external loads (:mod:`presscontrol.sim.loads`) and plant/model mismatch (``plant.deviations``);
* the sensors (:mod:`presscontrol.sim.sensors`) and a computation delay (a delay line on the command).

Integration: fixed-step RK4, ``n = round(dt / plant.substep_s)`` sub-steps per sample, the command held over
the sample (zero-order hold). Accuracy against scipy's Radau: docs/model.md.

Per-sample path: plain floats, ``__slots__``, no logging, no allocation beyond the RK4 stage tuples.
"""

from __future__ import annotations

import bisect
import math

from presscontrol.errors import ConfigError
from presscontrol.hydraulics import HydraulicModel, orifice
from presscontrol.params import PlantParams, PressParams, SensorParams
from presscontrol.sim.loads import build_loads
from presscontrol.sim.sensors import FAULTS, SensorModel

_exp = math.exp
_isfinite = math.isfinite
#: a sample with an event inside (docs/model.md) is integrated again with this many times finer sub-steps
EVENT_REFINE = 8
#: ... and this many where the right-hand side jumps (a workpiece's contact onset with the ram moving into it)
EVENT_REFINE_JUMP = 64
#: time margin [s] of the one-sided load evaluations at sub-step boundaries (far below any step, far above rounding)
_T_EPS = 1e-9
_bisect_right = bisect.bisect_right


def expm2(a11: float, a12: float, a21: float, a22: float, tau: float) -> tuple[float, float, float, float]:
    """exp(A tau) of a 2x2 matrix by scaling and squaring with a Taylor series (exact to rounding)."""
    norm = max(abs(a11) + abs(a12), abs(a21) + abs(a22)) * tau
    s = 0
    while norm > 0.5:
        norm *= 0.5
        s += 1
    sc = tau / (2 ** s)
    b11, b12, b21, b22 = a11 * sc, a12 * sc, a21 * sc, a22 * sc
    # Taylor: I + B + B^2/2! + ... (20 terms is far beyond double precision for |B| <= 0.5)
    r11, r12, r21, r22 = 1.0, 0.0, 0.0, 1.0
    t11, t12, t21, t22 = 1.0, 0.0, 0.0, 1.0
    for k in range(1, 21):
        t11, t12, t21, t22 = ((t11 * b11 + t12 * b21) / k, (t11 * b12 + t12 * b22) / k,
                              (t21 * b11 + t22 * b21) / k, (t21 * b12 + t22 * b22) / k)
        r11 += t11
        r12 += t12
        r21 += t21
        r22 += t22
    for _ in range(s):
        r11, r12, r21, r22 = (r11 * r11 + r12 * r21, r11 * r12 + r12 * r22,
                              r21 * r11 + r22 * r21, r21 * r12 + r22 * r22)
    return r11, r12, r21, r22


class Plant:
    """The simulated press axis. SI units; state attributes are the TRUE state at time ``t_s``.

    ``step(u_v, holding_valve_open=True)`` advances one sample ``dt_s`` with the command held; ``measure()`` returns the
    sensor readings ``(x1_m, p1_pa, p2_pa)`` at ``t_s`` (one noise draw per sample, repeated calls in the same
    sample return the same reading).

    ``valve_enabled`` (default True) is the valve's enable input, wired to the I/O node: set it False (or pass
    ``step(..., valve_enabled=False)``) and the valve ignores its command and moves to its fail-safe position
    (``params.valve.fail_safe``) with its own spool dynamics; True again and it follows the command. It is
    not part of the state that :meth:`reset` puts at rest: it stays as it is. A null command with the holding
    valve closed is NOT a disabled valve (the controller's own safe output keeps the enable on).
    """

    __slots__ = (
        "model", "press", "params", "dt_s", "n_sub", "h", "t_s", "x1_m", "x2_mps", "p1_pa", "p2_pa", "spool_v",
        "spool_vps", "load_n", "u_applied_v", "holding_valve_open", "rest_command_v", "bad_commands", "_k", "_meas_k",
        "sensors", "_phi_h", "_phi_f", "_ov", "_ga", "_gb", "_kl", "_pspt", "_pr", "_kr", "_rel1", "_rel2",
        "_cav", "_fc", "_strib", "_strib_d", "_inv_vst", "_seal", "_A1", "_A2", "_L", "_u_max", "_time_loads",
        "_state_loads", "_all_loads", "_delay", "_di", "_wn", "_zeta", "step_edges", "valve_enabled",
        "fail_safe_pos", "fail_safe_vps", "_fs_vent", "_fsk", "_pt", "_dl", "_il", "_refine", "_phi_k",
        "refined_samples", "_onsets", "_ev_v", "_ev_dv", "_tl_steps",
    )

    def __init__(self, press: PressParams, plant: PlantParams | None = None, sensors: SensorParams | None = None,
                 loads=(), seed: int = 1, dt_s: float = 1e-3, base_dir=".", computation_delay_samples: int = 0):
        plant = plant if plant is not None else PlantParams()
        sensors = sensors if sensors is not None else SensorParams()
        if not (dt_s > 0.0 and _isfinite(dt_s)):
            raise ConfigError([("dt_s", dt_s, "a positive sample period in s")])
        if int(computation_delay_samples) != computation_delay_samples or computation_delay_samples < 0:
            raise ConfigError([("computation_delay_samples", computation_delay_samples, "an integer >= 0")])
        self.press = press
        self.params = plant
        m = HydraulicModel.with_factors(press, plant.deviations)
        self.model = m
        self.dt_s = float(dt_s)
        self.n_sub = max(1, int(round(self.dt_s / plant.substep_s)))
        self.h = self.dt_s / self.n_sub
        v = plant.valve
        self._wn = 2.0 * math.pi * v.bandwidth_hz
        self._zeta = v.damping
        wn, z = self._wn, self._zeta
        # spool error e = xv - u obeys e'' = -wn^2 e - 2 z wn e'
        self._phi_h = expm2(0.0, 1.0, -wn * wn, -2.0 * z * wn, 0.5 * self.h)
        self._phi_f = expm2(0.0, 1.0, -wn * wn, -2.0 * z * wn, self.h)
        self._refine = EVENT_REFINE
        self._phi_k = {}
        self.refined_samples = 0
        fx = plant.friction
        self._ev_v = (m.vs, fx.stribeck_velocity_mps) if fx.stribeck_ratio != 1.0 else (m.vs,)
        self._ev_dv = 0.1 * m.vs
        self._ov = float(v.overlap_v)
        self._ga = float(v.gain_a_factor)
        self._gb = float(v.gain_b_factor)
        self._kl = float(v.null_leakage)
        self._fs_vent = v.fail_safe == "vent"
        # conductance of each fail-safe edge (A->T, B->T) at full fail-safe travel [m^3/(s Pa^0.5)]
        self._fsk = m.kqv * float(v.fail_safe_opening) * m.u_max
        self._pt = m.pt
        self._dl, self._il = m.dp_lin, m.inv_sqrt_lin
        self.valve_enabled = True
        self.fail_safe_pos = 0.0
        self.fail_safe_vps = 0.0
        self._pspt = m.ps + m.pt
        r = plant.relief
        self._pr = float(r.pressure_pa)
        self._kr = float(r.flow_gain)
        self._rel1 = r.chamber in ("cap", "both")
        self._rel2 = r.chamber in ("rod", "both")
        self._cav = float(plant.cavitation_pa)
        f = plant.friction
        self._fc = m.Fc
        self._strib = f.stribeck_ratio != 1.0
        self._strib_d = m.Fc * (f.stribeck_ratio - 1.0)
        self._inv_vst = 1.0 / f.stribeck_velocity_mps
        self._seal = float(f.seal_coefficient)
        self._A1, self._A2, self._L = m.A1, m.A2, m.L
        self._u_max = m.u_max
        built = build_loads(loads, base_dir)
        self._all_loads = built
        self._time_loads = tuple(ld for ld in built if ld.time_only)
        self._state_loads = tuple(ld for ld in built if not ld.time_only)
        self.step_edges = tuple(sorted(e for ld in built if hasattr(ld, "edges") for e in ld.edges()))
        self._tl_steps = any(hasattr(ld, "edges") for ld in self._time_loads)
        self._onsets = tuple(float(ld.onset) for ld in self._state_loads if hasattr(ld, "onset"))
        self.sensors = SensorModel(sensors, seed)
        n = int(computation_delay_samples)
        self._delay = [0.0] * n
        self._di = 0
        self.bad_commands = 0
        self.holding_valve_open = True
        self.rest_command_v = 0.0
        x0 = plant.initial_position_m
        self.reset(0.1 * m.L if x0 is None else min(max(x0, 0.0), m.L))

    @classmethod
    def from_scenario(cls, loaded, dt_s: float = 1e-3, x1_m: float | None = None) -> "Plant":
        """The plant of a :class:`~presscontrol.config.LoadedScenario`, reset at rest at the scenario's
        initial position (``plant.initial_position_m``, else ``x1_m``, else the reference's start)."""
        scn = loaded.scenario
        plant = cls(loaded.config.press, scn.plant, scn.sensors, scn.loads, seed=scn.seed, dt_s=dt_s,
                    base_dir=loaded.path.parent, computation_delay_samples=scn.computation_delay_samples)
        x0 = scn.plant.initial_position_m
        if x0 is None:
            x0 = x1_m if x1_m is not None else reference_start(scn.trajectory)
        plant.reset(x0)
        return plant

    # ------------------------------------------------------------------------------------------ set-up
    def reset(self, x1_m: float, p1_pa: float | None = None, p2_pa: float | None = None, t_s: float = 0.0) -> None:
        """At rest at ``x1_m``. Pressures not given are put in static equilibrium against gravity and the
        loads at ``t_s``: with both missing, the pair that a leakage-compensating null holds (the spool sits at
        ``rest_command_v``, the small command that balances the null leakage), so the ram really stays at
        rest; with one given, the other from the force balance. The command delay line is filled with the
        spool's rest command. With the valve disabled (``valve_enabled`` False) the spool starts in its
        fail-safe position instead: 'vent' puts the cap side at tank (the rod side carries the ram), so the
        ram is at rest again; 'center' keeps the null-leakage pressures with the spool at null."""
        m = self.model
        if not (_isfinite(x1_m) and 0.0 <= x1_m <= m.L):
            raise ConfigError([("x1_m", x1_m, f"a position within the stroke [0, {m.L:g}] m")])
        for name, p in (("p1_pa", p1_pa), ("p2_pa", p2_pa)):
            if p is not None and not _isfinite(p):
                raise ConfigError([(name, p, "a finite pressure in Pa")])
        self._k = 0
        self._meas_k = -1
        self.t_s = float(t_s)
        self.x1_m = float(x1_m)
        self.x2_mps = 0.0
        d = self._load_total(self.t_s, self.x1_m, 0.0)
        u_rest = 0.0
        vented = not self.valve_enabled and self._fs_vent
        if p1_pa is None and p2_pa is None and vented:
            p1 = max(m.pt, self._cav)
            p2 = (m.A1 * p1 + m.G - d) / m.A2
        elif p1_pa is None and p2_pa is None:
            p1, p2, u_rest = self.rest_state(self.x1_m, d)
            if not self.valve_enabled:
                u_rest = 0.0
        elif p1_pa is None:
            p2 = float(p2_pa)
            p1 = (m.A2 * p2 - m.G + d) / m.A1
        elif p2_pa is None:
            p1 = float(p1_pa)
            p2 = (m.A1 * p1 + m.G - d) / m.A2
        else:
            p1, p2 = float(p1_pa), float(p2_pa)
        self.p1_pa = max(p1, self._cav)
        self.p2_pa = max(p2, self._cav)
        self.rest_command_v = u_rest
        self.spool_v = u_rest
        self.spool_vps = 0.0
        self.u_applied_v = u_rest
        self.load_n = d
        self._delay = [u_rest] * len(self._delay)
        self._di = 0
        self.holding_valve_open = True
        self.fail_safe_pos = 1.0 if vented else 0.0
        self.fail_safe_vps = 0.0

    def rest_state(self, x1: float, d: float = 0.0) -> tuple[float, float, float]:
        """(p1, p2, spool command) at which the ram stays at rest at ``x1`` with the static load ``d`` [N]:
        the force balance A1 p1 - A2 p2 + G - d = 0 and zero net flow into each chamber (valve flow at the
        spool opening balancing the laminar null leakage). Without leakage the limit of vanishing leakage is
        used (the pressures are then those a real valve's tiny leakage would settle to)."""
        m = self.model
        A1, A2, G = m.A1, m.A2, m.G
        kl = self._kl if self._kl > 0.0 else 1e-16
        ps, pt = m.ps, m.pt
        mid = self._pspt
        ka, kb = m.kqv * self._ga, m.kqv * self._gb
        dl, il = m.dp_lin, m.inv_sqrt_lin
        from presscontrol.hydraulics import orifice

        def ue1(p1):  # opening that makes chamber 1's net flow zero
            leak = kl * (mid - 2.0 * p1)
            if leak > 0.0:
                return -leak / (ka * orifice(p1 - pt, dl, il))
            return -leak / (ka * orifice(ps - p1, dl, il))

        def ue2(p2):
            leak = kl * (mid - 2.0 * p2)
            if leak > 0.0:
                return leak / (kb * orifice(p2 - pt, dl, il))
            return leak / (kb * orifice(ps - p2, dl, il))

        eps = 1.0
        lo = max(pt, (A1 * pt + G - d) / A2) + eps
        hi = min(ps, (A1 * ps + G - d) / A2) - eps
        if not lo < hi:
            # the press cannot hold this load statically with the valve: one chamber at a limit
            p2 = min(max((A1 * pt + G - d) / A2, pt), ps)
            return (A2 * p2 - G + d) / A1, p2, 0.0

        def g(p2):
            return ue1((A2 * p2 - G + d) / A1) - ue2(p2)

        glo, ghi = g(lo), g(hi)
        if glo > 0.0 or ghi < 0.0:  # no sign change (extreme loads): take the better end
            p2 = lo if abs(glo) < abs(ghi) else hi
        else:
            for _ in range(200):
                mid_p = 0.5 * (lo + hi)
                if g(mid_p) > 0.0:
                    hi = mid_p
                else:
                    lo = mid_p
                if hi - lo < 1e-6:
                    break
            p2 = 0.5 * (lo + hi)
        p1 = (A2 * p2 - G + d) / A1
        ue = 0.5 * (ue1(p1) + ue2(p2))
        if self._kl <= 0.0:
            ue = 0.0
        u = ue + self._ov if ue > 0.0 else (ue - self._ov if ue < 0.0 else 0.0)
        return p1, p2, u

    # ------------------------------------------------------------------------------------------ physics
    def _load_total(self, t: float, x1: float, x2: float) -> float:
        d = 0.0
        for ld in self._all_loads:
            d += ld.force(t, x1, x2)
        return d

    def _time_load(self, t: float) -> float:
        d = 0.0
        for ld in self._time_loads:
            d += ld.force(t)
        return d

    def _f(self, x1, x2, p1, p2, xv, d, gb, kl2, fs):
        """dx/dt = (x1', x2', p1', p2') at spool position ``xv`` [V] and fail-safe travel ``fs`` (0 in the
        operating range) with the time-dependent load ``d`` [N]."""
        ov = self._ov
        if ov:
            ue = xv - ov if xv > ov else (xv + ov if xv < -ov else 0.0)
        else:
            ue = xv
        if self._state_loads:
            for ld in self._state_loads:
                d += ld.force(0.0, x1, x2)
        fr = self._fc
        if self._strib:
            q = x2 * self._inv_vst
            fr += self._strib_d * _exp(-q * q)
        if self._seal:
            s = self._A1 * p1 + self._A2 * p2
            if s > 0.0:
                fr += self._seal * s
        kl = self._kl
        q1 = kl * (self._pspt - p1 - p1)
        q2 = kl2 * (self._pspt - p2 - p2)
        if fs:
            # fail-safe position: P edges covered (their leakage goes), A->T and B->T open
            c = 1.0 if fs > 1.0 else (0.0 if fs < 0.0 else fs)
            pt = self._pt
            k = self._fsk * c
            q1 -= kl * c * (self._pspt - pt - p1) + k * self._ga * orifice(p1 - pt, self._dl, self._il)
            if gb:
                q2 -= kl2 * c * (self._pspt - pt - p2) + k * gb * orifice(p2 - pt, self._dl, self._il)
        if self._rel1 and p1 > self._pr:
            q1 -= self._kr * (p1 - self._pr)
        if self._rel2 and p2 > self._pr:
            q2 -= self._kr * (p2 - self._pr)
        # end stops: against a stop and moving into it, the ram is still
        stop = 0
        if x1 <= 0.0:
            if x2 <= 0.0:
                x2 = 0.0
                stop = -1
        elif x1 >= self._L and x2 >= 0.0:
            x2 = 0.0
            stop = 1
        dx1, a, dp1, dp2 = self.model.derivative(x1, x2, p1, p2, ue, d, fr, q1, q2, self._ga, gb)
        if stop:
            if (stop < 0 and a < 0.0) or (stop > 0 and a > 0.0):
                a = 0.0
        if p1 <= self._cav and dp1 < 0.0:
            dp1 = 0.0
        if p2 <= self._cav and dp2 < 0.0:
            dp2 = 0.0
        return dx1, a, dp1, dp2

    def rhs(self, t: float, y, u: float, holding_valve_open: bool = True, valve_enabled: bool = True) -> list[float]:
        """The full continuous-time right-hand side, state ``y = [x1, x2, p1, p2, xv, xv']`` or, with the
        fail-safe travel, ``[..., fs, fs']``, for a reference integrator (tests compare RK4 against scipy's
        Radau with this). ``u`` is the spool command [V] (ignored with ``valve_enabled`` False)."""
        x1, x2, p1, p2, xv, vv = (float(v) for v in y[:6])
        fs, fv = (float(y[6]), float(y[7])) if len(y) > 6 else (0.0, 0.0)
        gb = self._gb if holding_valve_open else 0.0
        kl2 = self._kl if holding_valve_open else 0.0
        if not valve_enabled:
            u = 0.0
        fs_target = 1.0 if (not valve_enabled and self._fs_vent) else 0.0
        dx1, a, dp1, dp2 = self._f(x1, x2, p1, p2, xv, self._time_load(t), gb, kl2, fs)
        wn = self._wn
        out = [dx1, a, dp1, dp2, vv, -wn * wn * (xv - u) - 2.0 * self._zeta * wn * vv]
        if len(y) > 6:
            out += [fv, -wn * wn * (fs - fs_target) - 2.0 * self._zeta * wn * fv]
        return out

    def step(self, u_v: float, holding_valve_open: bool = True, valve_enabled: bool | None = None) -> None:
        """Advance one sample with the valve command ``u_v`` [V] held (ZOH), after the computation delay.
        A non-finite command is taken as 0 V (counted in ``bad_commands``); the command is limited to
        +-valve_max_v. ``holding_valve_open=False`` closes the holding valve for this sample. ``valve_enabled``
        (None: leave :attr:`valve_enabled` as it is) sets the valve's enable from this sample on; disabled,
        the valve ignores the command (it still runs through the delay line) and takes its fail-safe
        position."""
        u = u_v
        if not _isfinite(u):
            u = 0.0
            self.bad_commands += 1
        um = self._u_max
        if u > um:
            u = um
        elif u < -um:
            u = -um
        if self._delay:
            dl = self._delay
            i = self._di
            u, dl[i] = dl[i], u
            i += 1
            self._di = 0 if i == len(dl) else i
        if valve_enabled is not None:
            self.valve_enabled = bool(valve_enabled)
        fs_t = 0.0
        if not self.valve_enabled:
            u = 0.0
            if self._fs_vent:
                fs_t = 1.0
        self.u_applied_v = u
        self.holding_valve_open = holding_valve_open
        gb = self._gb if holding_valve_open else 0.0
        kl2 = self._kl if holding_valve_open else 0.0
        # fail-safe travel: same dynamics as the spool, error es = fs - target; exactly 0 in normal operation
        es = self.fail_safe_pos - fs_t
        esv = self.fail_safe_vps
        fsa = fs_t != 0.0 or es != 0.0 or esv != 0.0
        x1, x2, p1, p2 = self.x1_m, self.x2_mps, self.p1_pa, self.p2_pa
        e0 = self.spool_v - u
        ev0 = self.spool_vps
        t0 = self.t_s
        r = self._advance(self.n_sub, self.h, self._phi_h, self._phi_f, t0, u, gb, kl2, fs_t, fsa,
                          x1, x2, p1, p2, e0, ev0, es, esv)
        # an event inside the sample (the spool opening crossed a flow-law kink, the ram reversed, a relief
        # valve opened or closed): integrate the sample again with EVENT_REFINE times finer sub-steps
        if self._refine > 1:
            pr = self._pr
            k = 0
            if self._onsets and self._onset_crossed(x1, r[0]):
                k = EVENT_REFINE_JUMP
            elif (r[8] or (self._rel1 and (p1 > pr) != (r[2] > pr)) or (self._rel2 and (p2 > pr) != (r[3] > pr))
                    or self._friction_event(x2, r[1]) or (self._tl_steps and self._edge_inside(t0))):
                k = self._refine
            if k:
                self.refined_samples += 1
                ph, pf = self._phis(k)
                r = self._advance(self.n_sub * k, self.h / k, ph, pf, t0, u, gb, kl2, fs_t, fsa, x1, x2, p1, p2,
                                  e0, ev0, es, esv)
        x1, x2, p1, p2, e, ev, es, esv, _, df = r
        self.x1_m, self.x2_mps, self.p1_pa, self.p2_pa = x1, x2, p1, p2
        self.spool_v = e + u
        self.spool_vps = ev
        if fsa:
            # back in the operating range for good once the travel has decayed below any effect (1e-12 of the
            # fail-safe opening): the per-step cost returns to that of a valve that never left it
            if fs_t == 0.0 and abs(es) < 1e-12 and abs(esv) < 1e-9:
                es = esv = 0.0
            self.fail_safe_pos = es + fs_t
            self.fail_safe_vps = esv
        self._k += 1
        self.t_s = t = t0 + self.dt_s
        if self._state_loads:
            self.load_n = self._load_total(t, x1, x2)
        elif self._time_loads:
            self.load_n = self._time_load(t) if self._tl_steps else df
        else:
            self.load_n = 0.0

    def _phis(self, k: int):
        """The spool's transition matrices for sub-steps h/k (cached)."""
        got = self._phi_k.get(k)
        if got is None:
            wn, z = self._wn, self._zeta
            got = (expm2(0.0, 1.0, -wn * wn, -2.0 * z * wn, 0.5 * self.h / k),
                   expm2(0.0, 1.0, -wn * wn, -2.0 * z * wn, self.h / k))
            self._phi_k[k] = got
        return got

    def _onset_crossed(self, xa: float, xb: float) -> bool:
        """True if the ram passed a workpiece's onset (a contact load's force jumps there by its damping term)."""
        for on in self._onsets:
            if (xa - on) * (xb - on) < 0.0 or (xa != xb and (xa == on or xb == on)):
                return True
        return False

    def _edge_inside(self, t0: float) -> bool:
        """True if a load step's edge lies strictly inside the sample starting at ``t0``."""
        edges = self.step_edges
        i = _bisect_right(edges, t0 + _T_EPS)
        return i < len(edges) and edges[i] < t0 + self.dt_s - _T_EPS

    def _friction_event(self, va: float, vb: float) -> bool:
        """True if the velocity went from ``va`` to ``vb`` [m/s] through the steep part of the friction law
        (0, or |v| = v_s, or |v| = v_st with Stribeck friction) quickly enough to matter: by more than a tenth
        of v_s in the sample (a slow reversal, a hold, is integrated accurately at the normal step)."""
        dv = vb - va
        if -self._ev_dv < dv < self._ev_dv:
            return False
        if va * vb <= 0.0:
            return True
        a, b = abs(va), abs(vb)
        for vt in self._ev_v:
            if (a - vt) * (b - vt) < 0.0:
                return True
        return False

    def _advance(self, n, h, phi_h, phi_f, t0, u, gb, kl2, fs_t, fsa, x1, x2, p1, p2, e, ev, es, esv):
        """``n`` RK4 sub-steps of ``h`` from the given state (spool error e = xv - u, its rate ev; fail-safe travel
        error es, rate esv; the spool solved exactly with ``phi_h`` = exp(A h/2), ``phi_f`` = exp(A h)).
        Returns (x1, x2, p1, p2, e, ev, es, esv, crossed, d_end): ``crossed`` is True if the spool opening
        passed a kink of the flow law (0 V, or the overlap edges +-overlap_v) inside the sample."""
        fs0 = fsh = fsf = 0.0
        f = self._f
        h2 = 0.5 * h
        h6 = h / 6.0
        a11, a12, a21, a22 = phi_h
        b11, b12, b21, b22 = phi_f
        L = self._L
        cav = self._cav
        tl = self._time_loads
        # a load that steps (StepForce edges) is evaluated at one-sided limits inside each sub-step, so that an
        # edge on a sub-step boundary acts from that boundary on, not over the sub-step before it
        eps = _T_EPS if self._tl_steps else 0.0
        ov = self._ov
        d0 = self._time_load(t0 + eps) if tl else 0.0
        dh = df = d0
        lo = hi = e + u
        for i in range(n):
            t = t0 + i * h
            xv0 = e + u
            xvh = a11 * e + a12 * ev + u
            ef = b11 * e + b12 * ev
            ev = b21 * e + b22 * ev
            e = ef
            xvf = ef + u
            if xvh < lo:
                lo = xvh
            elif xvh > hi:
                hi = xvh
            if xvf < lo:
                lo = xvf
            elif xvf > hi:
                hi = xvf
            if fsa:
                fs0 = es + fs_t
                fsh = a11 * es + a12 * esv + fs_t
                esf = b11 * es + b12 * esv
                esv = b21 * es + b22 * esv
                es = esf
                fsf = esf + fs_t
            if tl:
                if eps and i:
                    d0 = self._time_load(t + eps)
                dh = self._time_load(t + h2)
                df = self._time_load(t + h - eps)
            k1x, k1v, k1p, k1q = f(x1, x2, p1, p2, xv0, d0, gb, kl2, fs0)
            k2x, k2v, k2p, k2q = f(x1 + h2 * k1x, x2 + h2 * k1v, p1 + h2 * k1p, p2 + h2 * k1q, xvh, dh, gb, kl2, fsh)
            k3x, k3v, k3p, k3q = f(x1 + h2 * k2x, x2 + h2 * k2v, p1 + h2 * k2p, p2 + h2 * k2q, xvh, dh, gb, kl2, fsh)
            k4x, k4v, k4p, k4q = f(x1 + h * k3x, x2 + h * k3v, p1 + h * k3p, p2 + h * k3q, xvf, df, gb, kl2, fsf)
            x1 += h6 * (k1x + 2.0 * (k2x + k3x) + k4x)
            x2 += h6 * (k1v + 2.0 * (k2v + k3v) + k4v)
            p1 += h6 * (k1p + 2.0 * (k2p + k3p) + k4p)
            p2 += h6 * (k1q + 2.0 * (k2q + k3q) + k4q)
            if x1 < 0.0:
                x1 = 0.0
                if x2 < 0.0:
                    x2 = 0.0
            elif x1 > L:
                x1 = L
                if x2 > 0.0:
                    x2 = 0.0
            if p1 < cav:
                p1 = cav
            if p2 < cav:
                p2 = cav
            d0 = df
        if ov:
            crossed = (lo < ov < hi) or (lo < -ov < hi)
        else:
            crossed = lo < 0.0 < hi
        return x1, x2, p1, p2, e, ev, es, esv, crossed, df

    # ------------------------------------------------------------------------------------------ sensors
    def measure(self) -> tuple[float, float, float]:
        """The sensor readings (x1_m, p1_pa, p2_pa) at ``t_s``."""
        s = self.sensors
        if self._meas_k != self._k:
            s.update(self.x1_m, self.p1_pa, self.p2_pa)
            self._meas_k = self._k
        return s.x1, s.p1, s.p2

    def currents_ma(self) -> tuple[float, float]:
        """The pressure transducers' loop currents (i_p1, i_p2) [mA] at ``t_s``."""
        if self._meas_k != self._k:
            self.measure()
        return self.sensors.i1, self.sensors.i2

    def inject_fault(self, name: str, **kw) -> None:
        """Inject a sensor fault (see :data:`presscontrol.sim.sensors.FAULTS`); takes effect at the next
        reading (the current sample's reading is re-taken)."""
        self.sensors.inject(name, **kw)
        self._meas_k = -1

    def clear_fault(self, name: str | None = None) -> None:
        """Clear one sensor fault (or all with ``None``)."""
        self.sensors.clear(name)
        self._meas_k = -1

    @property
    def faults(self) -> tuple[str, ...]:
        return tuple(self.sensors.faults)

    FAULT_NAMES = tuple(FAULTS)

    # ------------------------------------------------------------------------------------------ facts
    def chamber_volumes(self) -> tuple[float, float]:
        return self.model.volumes(self.x1_m)

    def net_flows(self, holding_valve_open: bool | None = None) -> tuple[float, float]:
        """Total oil flows INTO chambers 1 and 2 [m^3/s] at the present state and spool position: valve
        edges, null leakage and relief (what the pressure equations integrate besides A x2)."""
        hold = self.holding_valve_open if holding_valve_open is None else holding_valve_open
        m = self.model
        xv, ov = self.spool_v, self._ov
        ue = xv - ov if xv > ov else (xv + ov if xv < -ov else 0.0) if ov else xv
        q1v, q2v = m.flows(ue, self.p1_pa, self.p2_pa, self._ga, self._gb if hold else 0.0)
        l1, l2 = self.leakage_flows(hold)
        s1, s2 = self.fail_safe_flows(hold)
        p1, p2, pr = self.p1_pa, self.p2_pa, self._pr
        r1 = -self._kr * (p1 - pr) if self._rel1 and p1 > pr else 0.0
        r2 = -self._kr * (p2 - pr) if self._rel2 and p2 > pr else 0.0
        return q1v + l1 + s1 + r1, -q2v + l2 + s2 + r2

    def _fs_cover(self) -> float:
        fs = self.fail_safe_pos
        return 1.0 if fs > 1.0 else (0.0 if fs < 0.0 else fs)

    def leakage_flows(self, holding_valve_open: bool = True) -> tuple[float, float]:
        """Null-leakage flows into chambers 1 and 2 at the present pressures [m^3/s] (the P edges' part
        goes as the spool travels into the fail-safe position, which covers them)."""
        kl = self._kl
        kl2 = kl if holding_valve_open else 0.0
        pt = self._pt
        keep = 1.0 - self._fs_cover()
        p1, p2 = self.p1_pa, self.p2_pa
        return kl * (keep * (self._pspt - pt - p1) - (p1 - pt)), kl2 * (keep * (self._pspt - pt - p2) - (p2 - pt))

    def fail_safe_flows(self, holding_valve_open: bool = True) -> tuple[float, float]:
        """Flows into chambers 1 and 2 through the fail-safe edges A->T, B->T at the present travel [m^3/s]
        (zero in the operating range; B->T is behind the holding valve)."""
        c = self._fs_cover()
        if not c:
            return 0.0, 0.0
        k = self._fsk * c
        pt, dl, il = self._pt, self._dl, self._il
        q1 = -k * self._ga * orifice(self.p1_pa - pt, dl, il)
        q2 = -k * self._gb * orifice(self.p2_pa - pt, dl, il) if holding_valve_open else 0.0
        return q1, q2


def reference_start(tp) -> float:
    """Where a trajectory starts (used for the plant's initial position when the scenario gives none)."""
    from presscontrol.trajectory import make_trajectory

    return float(make_trajectory(tp).eval(0.0)[0])
