"""Force as a controlled variable: force mode, force limits during position moves, speed/position limits
during force mode, all by min/max selection of valve commands (bumpless by construction).

The force is the hydraulic force F = A1 p1 - A2 p2 from the pressure transducers
(:meth:`~presscontrol.hydraulics.HydraulicModel.hydraulic_force_n`, the one formula); +F presses (+x, downwards).

Every force-capable controller is a subclass of a position controller (it keeps that controller's law, states
and gains untouched) with one narrow entry, set by the caller before ``update`` (plain floats, no allocation):

* ``set_force(mode, fd, fd_dot, fmax, fmin)``: ``mode`` MODE_POSITION (the position law, with the force
  limits ``fmax`` >= F >= ``fmin`` as overrides; +-inf = none) or MODE_FORCE (track the force reference
  ``fd`` [N] with its rate ``fd_dot`` [N/s]);
* ``set_limits(active)``: in force mode, let the position law limit the pressing command: it follows the
  caller's reference, which advances at the speed limit, never runs more than a lead ahead of the ram and
  stops at the position limit (:class:`~presscontrol.cycle.sequencer.LeashReference`). While the part
  resists, the ram lags that reference and the position law asks for more than the force loop; when the part
  gives way (breakthrough) the ram catches up and the position law takes over at the speed limit.

Both write the controller's ``sp``, a :class:`~presscontrol.control.reference.Setpoint`: the controlled
variable (MODE_POSITION / MODE_FORCE are ``Variable.POSITION`` / ``Variable.FORCE``) and its limits, explicit,
so that the pipeline (``setpoint``, ``controlled_variable``, the ``ref_variable`` column) reads it instead of
inferring it from the selection.

Per sample (``_law``) the position law runs as usual (its observer/adaptation keep tracking the plant), then

    position mode:  u = max(min(u_pos, u_F(fmax, 0)), u_F(fmin, 0))
    force mode:     u = u_F(fd, fd_dot), or min(u_F(fd, fd_dot), u_pos) with the limits active

``u_F(Fd, Fd')`` is the force loop: for the EDO its own backstepping inner loop (33) with the force command
alpha2 := Fd (:class:`EdoForceController`), for PID the PI force loop with model feed-forward of
:mod:`~presscontrol.control.force_pi`. Because the selected command is the min/max of commands that are each
continuous in time, a handover never steps the command (it changes by one sample's change of the signal
taken over). A force limit looks ahead: the force loop's proportional term c3 (F_lim - F) falls as F
approaches the limit, so it takes over before F reaches it (a 20 kN limit is held within 2 % at 5 mm/s,
tests/sim/test_force_control.py; the overshoot grows with the speed of impact, about k v / c3).

Anti-windup: while another loop is selected, the position law's integral state is frozen (EDO int z1, PID
ui) and the PI force loop's integral does not move; in force mode without limits the position law is fed
the measured state as its reference, so its errors stay 0. Its observer (x2_hat, d_hat: the part's reaction)
keeps tracking either way, which makes the hand-back to position bumpless.

The EDO's d_hat projection bounds are widened to what the press can push against (ps A1 + G down, ps A2 up):
pressing into a part is a disturbance of up to the press's rating for the mechanical observer.

``sel`` (diagnostic ``force_sel``) says which loop produced the command: SEL_POSITION, SEL_FORCE, SEL_FMAX,
SEL_FMIN, SEL_LIMIT (the position law limiting force mode).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import presscontrol.control.registry as registry
from presscontrol.control.base import BASE_DIAG
from presscontrol.control.edo import EdoController
from presscontrol.control.pid import PidController
from presscontrol.control.reference import Setpoint, Variable
from presscontrol.params import param

_INF = math.inf

#: the controlled variable (reference.Variable; the names the sequencer uses)
MODE_POSITION = Variable.POSITION
MODE_FORCE = Variable.FORCE
SEL_POSITION, SEL_FORCE, SEL_FMAX, SEL_FMIN, SEL_LIMIT = range(5)
SEL_NAMES = ("position", "force", "force_max", "force_min", "speed_position_limit")
FORCE_DIAG = ("force_n", "force_cmd_n", "force_sel")


@dataclass(frozen=True)
class ForceParams:
    """Force control (``control.force``): the limit loops of force mode and the PI force loop of the PID
    baseline. The EDO's force loop is its own inner loop (gain c3 of its gain set)."""

    edo_integral_ratio: float = param(0.2, "-", "EDO force loop: an integral of the force error with gain ratio c3^2 (its corner at ratio x c3, as the PI's), against the steady force error of unmodelled valve null leakage and transducer bias; 0 = the paper's inner loop alone", 0.0, 10.0)
    pi_bandwidth_radps: float = param(300.0, "rad/s", "PI force loop (PID baseline): crossover w_c; Kp = w_c / (kqv f2) at the working point (the EDO's c3)", 1.0, 1e4)
    pi_integral_ratio: float = param(0.2, "-", "PI force loop: the integral's corner as a fraction of w_c (Ki = ratio w_c Kp)", 0.0, 10.0)
    pi_design_force_n: float = param(5e4, "N", "PI force loop: the force at which kqv f2 (the loop gain) is computed", 0.0, 1e8)
    pi_integral_limit_v: float = param(2.0, "V", "PI force loop: the integral term is limited to +- this", 0.0, 100.0)
    widen_d_bounds: bool = param(True, "-", "widen the EDO's d_hat projection to what the press can push against (ps A1 + G, ps A2): the part's reaction is a disturbance to the mechanical observer")


class _ForceSelect:
    """The min/max selection shared by the force-capable controllers (slots are declared by each class)."""

    __slots__ = ()

    def _init_force(self, fp: ForceParams):
        #: the controlled variable and its limits (reference.Setpoint): what this controller is told to follow
        #: besides the position trajectory; the pipeline and the sequencer read it, nobody infers it
        self.sp = Setpoint()
        self.sel = SEL_POSITION
        self.fmeas = 0.0
        self.fcmd = 0.0

    # ---- the narrow entry (plain floats; per cycle is fine)
    def set_force(self, mode: int, fd: float = 0.0, fd_dot: float = 0.0, fmax: float = _INF, fmin: float = -_INF) -> None:
        """Force control (MODE_FORCE = Variable.FORCE: track ``fd`` [N], rate ``fd_dot`` [N/s]) or position
        control with the force limits ``fmax``/``fmin`` [N] as overrides (+-inf: none): writes :attr:`sp`."""
        if mode == MODE_FORCE:
            self.sp.force(fd, fd_dot)
        else:
            self.sp.position(fmax, fmin)

    def set_limits(self, active: bool) -> None:
        """Force mode: with ``active`` the position law, following the caller's reference (a speed-limited
        reference that never runs more than a lead ahead of the ram and stops at the position limit:
        :class:`~presscontrol.cycle.sequencer.LeashReference`), limits the pressing command:
        u = min(u_F, u_pos). Without, the position law sees the measured state as its reference."""
        self.sp.position_limited = bool(active)

    # ---- the setpoint's fields under their short names (read-only: write through set_force/set_limits)
    @property
    def fmode(self) -> Variable:
        return self.sp.variable

    @property
    def fmax(self) -> float:
        return self.sp.force_max_n

    @property
    def fmin(self) -> float:
        return self.sp.force_min_n

    def _select(self, u_pos, x1, x2, p1, p2, dt):
        F = self.model.hydraulic_force_n(p1, p2)
        self.fmeas = F
        sp = self.sp
        if sp.variable == MODE_FORCE:
            fd = sp.force_n
            u = self._force_u(x1, x2, p1, p2, F, fd, sp.force_rate_nps)
            sel = SEL_FORCE
            if sp.position_limited and u_pos < u:
                u = u_pos
                sel = SEL_LIMIT
        else:
            u = u_pos
            sel = SEL_POSITION
            fd = sp.force_max_n
            if fd < _INF:
                uf = self._force_u(x1, x2, p1, p2, F, fd, 0.0)
                if u > uf:
                    u = uf
                    sel = SEL_FMAX
            fmin = sp.force_min_n
            if fmin > -_INF:
                uf = self._force_u(x1, x2, p1, p2, F, fmin, 0.0)
                if u < uf:
                    u = uf
                    sel = SEL_FMIN
                    fd = fmin
        self.sel = sel
        self.fcmd = fd if sel != SEL_POSITION else F
        if sel == SEL_FORCE or sel == SEL_FMAX or sel == SEL_FMIN:
            self._force_integrate(F, fd, dt, u)
        return u

    def _force_integrate(self, F, fd, dt, u):  # a force loop with an integral integrates here
        pass

    def _publish_force(self, base):
        d = self.diag
        d[base] = self.fmeas
        d[base + 1] = self.fcmd
        d[base + 2] = float(self.sel)


_FORCE_SLOTS = ("sp", "sel", "fmeas", "fcmd")


class EdoForceController(_ForceSelect, EdoController):
    """The EDO with force mode and force limits; the force loop is its own inner loop (33) with the force
    command alpha2 := Fd, alpha2_dot := Fd', plus an integral of the force error (``edo_integral_ratio``; the
    integral moves only while the force loop commands):

        u = [f1 x2 + Fd' - c3 (F - Fd) - k_i int(F - Fd)] / (kqv f2),   k_i = ratio c3^2"""

    diag_names = EdoController.diag_names[:-2] + FORCE_DIAG + BASE_DIAG
    __slots__ = _FORCE_SLOTS + ("_fbase", "fki", "fiz")

    def __init__(self, model, gains, dp_floor_pa=2e5, name=None, force_params: ForceParams | None = None):
        super().__init__(model, gains, dp_floor_pa=dp_floor_pa, name=name)
        fp = ForceParams() if force_params is None else force_params
        self._init_force(fp)
        self.fki = fp.edo_integral_ratio * self.c3 * self.c3
        self.fiz = 0.0
        self._fbase = len(EdoController.diag_names) - 2
        if fp.widen_d_bounds:
            self.dmax = max(self.dmax, self.ps * self.A1 + self.G)
            self.dmin = min(self.dmin, -self.ps * self.A2)

    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        EdoController._reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d)
        self.fiz = 0.0

    def _force_u(self, x1, x2, p1, p2, F, fd, fd_dot):
        m = self.model
        num = m.f1(x1) * x2 + fd_dot - self.c3 * (F - fd) - self.fki * self.fiz
        return num / (self.kqv * m.f2(x1, p1, p2, num >= 0.0, self.dp_floor))

    def _force_integrate(self, F, fd, dt, u):
        e = F - fd
        um = self.u_max
        if (u >= um and e < 0.0) or (u <= -um and e > 0.0):
            return  # conditional integration: not further into a saturated command
        self.fiz += e * (dt if dt < 0.01 else 0.01)

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        iz = self.iz
        sp = self.sp
        if sp.variable == MODE_FORCE and not sp.position_limited:
            # the observer keeps tracking; the position law sees no error (its output is not used)
            x1d, v1d, a1d, j1d = x1, x2, 0.0, 0.0
        u_pos = EdoController._law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt)
        u = self._select(u_pos, x1, x2, p1, p2, dt)
        if self.sel != SEL_POSITION:
            self.iz = iz  # anti-windup: the position integral does not move while another loop acts
            self.diag[7] = iz
        self._publish_force(self._fbase)
        return u


class PidForceController(_ForceSelect, PidController):
    """PID (39)/(40)/(ff) with force mode and force limits; the force loop is the PI with model feed-forward
    of :class:`~presscontrol.control.force_pi.ForcePi`."""

    diag_names = PidController.diag_names[:-2] + FORCE_DIAG + BASE_DIAG
    __slots__ = _FORCE_SLOTS + ("fpi", "_fbase", "dp_floor")

    def __init__(self, model, gains=None, name=None, force_params: ForceParams | None = None, dp_floor_pa: float = 2e5):
        from presscontrol.control.force_pi import ForcePi

        super().__init__(model, gains, name=name)
        fp = ForceParams() if force_params is None else force_params
        self._init_force(fp)
        self.dp_floor = float(dp_floor_pa)
        self.fpi = ForcePi(model, fp, dp_floor_pa)
        self._fbase = len(PidController.diag_names) - 2

    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        PidController._reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d)
        self.fpi.ui = 0.0

    def _force_u(self, x1, x2, p1, p2, F, fd, fd_dot):
        return self.fpi.u(x1, x2, p1, p2, F, fd, fd_dot)

    def _force_integrate(self, F, fd, dt, u):
        self.fpi.integrate(F, fd, dt, u, self.u_max)

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        ui = self.ui
        sp = self.sp
        if sp.variable == MODE_FORCE and not sp.position_limited:
            x1d, v1d, a1d, j1d = x1, x2, 0.0, 0.0
        u_pos = PidController._law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt)
        u = self._select(u_pos, x1, x2, p1, p2, dt)
        if self.sel != SEL_POSITION:
            self.ui = ui
            self.diag[1] = ui
        self._publish_force(self._fbase)
        return u


#: the registered controllers that have a force-capable variant (a live view of the registry)
FORCE_CONTROLLERS = registry.FORCE_NAMES


def make_force_controller(name: str, model, control_params=None):
    """The force-capable variant of controller ``name`` (gains from ``control_params``, a ControlParams;
    its ``force`` section if it has one). Names without a variant raise ConfigError naming ``controller``."""
    fp = getattr(control_params, "force", None) or ForceParams()
    return registry.get(name, force=True).make_force(model, control_params, fp)


__all__ = ["ForceParams", "EdoForceController", "PidForceController", "make_force_controller", "FORCE_CONTROLLERS",
           "MODE_POSITION", "MODE_FORCE", "SEL_NAMES", "SEL_POSITION", "SEL_FORCE", "SEL_FMAX", "SEL_FMIN",
           "SEL_LIMIT", "FORCE_DIAG"]
