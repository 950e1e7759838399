"""The non-I/O stages of one control cycle: estimate -> reference -> control -> limit.

Both the offline runner (:mod:`presscontrol.sim.runner`) and the real-time loop (:mod:`presscontrol.rt`)
call the same :class:`Pipeline`, so what is tuned offline is what runs on the press. Pure numbers: no clock,
no I/O; times and periods come from the caller (the measured period is what is integrated with).

Per cycle, ``step(t_s, dt_s, x1_m, p1_pa, p2_pa) -> u_v`` runs

* ``estimate``: velocity x2 from the displacement (backward difference over the measured dt + 2nd-order
  Butterworth, cutoff ``control.velocity_filter_hz``);
* ``reference``: the trajectory at t - t_reset (x1d, v1d, a1d, j1d);
* ``control``: the controller's update (bumpless reset from the measurement on enable and on a switch);
  the STALL POLICY, the same for every controller: a measured period longer than ``control.dt_max_periods``
  nominal periods (a stall: the loop was late, or samples were lost) is given to the controller as that
  many periods, so no observer, adaptation or integral is integrated over the gap (forward Euler over a
  50 ms gap with a 200 1/s observer pole would kick the command). The velocity estimator still divides by
  the true period (the average velocity over the gap is the right one) and keeps its filter design;
  the controller's ``gap()`` lets estimates that difference the measurements (the EDO's flow estimate)
  re-anchor instead of learning from the gap;
  ``stalls`` counts the clamped periods. Latching a fault after too long a stall is the loop's
  (``loop.overrun_fault_slots``);
* ``limit``: clamp to +-``u_limit_v`` (the valve range unless the caller lowers it), non-finite -> 0 V;
* ``publish(u_ctrl_v, u_v)``: refresh ``values`` (a caller running the stages one by one calls it after limit).

``setpoint`` (a :class:`~presscontrol.control.reference.Setpoint`) says what the reference controls: position
(with force limits) or force; ``controlled_variable`` reads it. For a position controller it is position
control without limits; a force-capable controller (:mod:`presscontrol.control.force`) brings its own, which
the press cycle's sequencer writes.

``columns``/``values`` name and hold every signal of the cycle (values updated in place, no allocation):
the reference, the estimate, the error, the commands, the hold flag, the controller index (into the registered
names) and the union of every registered controller's diagnostics (:mod:`presscontrol.control.registry`; a
column the active controller does not have is NaN), so that the columns stay the same across a controller
switch.
"""

from __future__ import annotations

import math

from presscontrol.control import make_controller, registry
from presscontrol.control.estimators import VelocityEstimator
from presscontrol.control.reference import Setpoint, Variable
from presscontrol.hydraulics import HydraulicModel
from presscontrol.trajectory import Trajectory, make_trajectory, stop_trajectory

BASE_COLUMNS = ("x1d_m", "v1d_mps", "a1d_mps2", "j1d_mps3", "x2_est_mps", "e_m", "u_ctrl_v", "u_v", "hold",
                "controller")
_NAN = math.nan
#: the controller names make_pipeline accepts (a live view of the registry)
CONTROLLERS = registry.NAMES
#: hold() stops the reference from its own state when the ram is within this of it, else from the measurement
HOLD_FROM_REFERENCE_M = 2e-4


class Pipeline:
    """One controller, its velocity estimator and its reference; see the module docstring."""

    __slots__ = ("model", "control_params", "controller", "controller_names", "estimator", "trajectory",
                 "columns", "values", "u_limit_v", "t0", "x1", "x2", "p1", "p2", "x1d", "v1d", "a1d", "j1d",
                 "u", "holding", "_t_last", "_dmap", "_dslice", "_ndiag_cols", "_diag_start", "_ctrl_index",
                 "period_s", "dt_max_s", "stalls", "setpoint")

    def __init__(self, model: HydraulicModel, control_params, controller_name: str, trajectory: Trajectory,
                 period_s: float = 1e-3):
        self.model = model
        self.control_params = control_params
        #: the nominal period [s] and the longest period a controller integrates (the stall policy)
        self.period_s = float(period_s)
        self.dt_max_s = float(control_params.dt_max_periods) * self.period_s
        self.stalls = 0
        #: the registered names when this pipeline was built: the ``controller`` column is an index into them
        self.controller_names = registry.names()
        self.estimator = VelocityEstimator(control_params.velocity_filter_hz, self.period_s)
        self.trajectory = trajectory
        diag_cols = registry.diagnostic_columns(exclude=BASE_COLUMNS)
        self.columns = BASE_COLUMNS + diag_cols
        self._diag_start = len(BASE_COLUMNS)
        self._ndiag_cols = len(diag_cols)
        self.values = [0.0] * len(self.columns)
        self.u_limit_v = float(model.u_max)
        self.t0 = 0.0
        self.x1 = self.x2 = self.p1 = self.p2 = 0.0
        x1d, v1d, a1d, j1d = trajectory.eval(0.0)
        self.x1d, self.v1d, self.a1d, self.j1d = x1d, v1d, a1d, j1d
        self.u = 0.0
        self.holding = False
        self._t_last = 0.0
        self.controller = None
        self._use(make_controller(controller_name, model, control_params, self.period_s))

    # ---- set-up (not per cycle)
    def _use(self, ctrl) -> None:
        self.controller = ctrl
        # what the reference controls: a force-capable controller's own Setpoint (the sequencer writes it),
        # else position control without limits
        sp = getattr(ctrl, "sp", None)
        self.setpoint = sp if isinstance(sp, Setpoint) else Setpoint()
        self._ctrl_index = float(self.controller_names.index(ctrl.name)) if ctrl.name in self.controller_names else -1.0
        cols = self.columns
        dmap = []
        for n in ctrl.diag_names:
            dmap.append(cols.index(n) if n in cols and cols.index(n) >= self._diag_start else -1)
        self._dmap = tuple(dmap)
        k = dmap[0] if dmap else -1
        contiguous = k >= 0 and all(d == k + i for i, d in enumerate(dmap))
        self._dslice = (k, k + len(dmap)) if contiguous else None
        vals = self.values
        for i in range(self._diag_start, len(vals)):
            vals[i] = _NAN

    @property
    def controlled_variable(self) -> Variable:
        """The controlled variable of the present reference (reference.Variable: POSITION or FORCE)."""
        return self.setpoint.variable

    def reset(self, t_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> None:
        """Enable: the reference time starts at ``t_s``; estimator and controller start from the measurement
        (velocity 0: at rest) so that the first command does not jump."""
        self.t0 = t_s
        self.holding = False
        self.estimator.reset(x1_m, 0.0)
        self.x1, self.x2, self.p1, self.p2 = x1_m, 0.0, p1_pa, p2_pa
        self.reference(t_s)
        self.controller.reset(x1_m, 0.0, p1_pa, p2_pa, self.x1d, self.v1d, self.a1d, self.j1d)
        self.u = 0.0
        self.publish(0.0, 0.0)

    def switch_controller(self, name: str) -> None:
        """Bumpless switch: the new controller starts from the present measurement and reference."""
        ctrl = make_controller(name, self.model, self.control_params, self.period_s)
        ctrl.reset(self.x1, self.x2, self.p1, self.p2, self.x1d, self.v1d, self.a1d, self.j1d, self.u)
        self._use(ctrl)

    def hold(self) -> None:
        """Hold the present position: the reference comes to rest smoothly from its present state (x, v, a
        continuous: bumpless) when the ram follows it within HOLD_FROM_REFERENCE_M, otherwise (a large following
        error, e.g. PID's 0.6 mm) from the measured position and estimated velocity; it comes to rest (velocity, acceleration and jerk continuous at the end, peak deceleration
        ``control.hold_decel_mps2``), then holds there. At rest that is the measured position itself; in motion
        the ram travels the shortest smooth stopping distance (0.4 v T, ~0.7 mm from 31 mm/s at 1 m/s^2)
        instead of overshooting a frozen reference. The controller keeps its states (its load estimate)."""
        if abs(self.x1 - self.x1d) <= HOLD_FROM_REFERENCE_M:
            self.trajectory = stop_trajectory(self.x1d, self.v1d, self.control_params.hold_decel_mps2, a0=self.a1d)
        else:
            self.trajectory = stop_trajectory(self.x1, self.x2, self.control_params.hold_decel_mps2)
        self.t0 = self._t_last
        self.holding = True

    def set_trajectory(self, trajectory, t_s: float) -> None:
        """Follow a new reference (a Trajectory or TrajectoryParams) whose time 0 is ``t_s``, keeping the
        controller's states (no reset)."""
        if not isinstance(trajectory, Trajectory):
            trajectory = make_trajectory(trajectory)
        self.trajectory = trajectory
        self.t0 = t_s
        self.holding = False

    def rehearsal_copy(self) -> "Pipeline":
        """An independent copy (nothing mutable shared) for the RT loop's rehearsal (LoopParams.rehearse):
        the loop runs the stages on it in the spin window before a deadline and throws its results away."""
        import copy

        return copy.deepcopy(self)

    # ---- the stages (per cycle)
    def estimate(self, t_s: float, dt_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> float:
        self.x1 = x1_m
        self.p1 = p1_pa
        self.p2 = p2_pa
        v = self.estimator.update(x1_m, dt_s)
        self.x2 = v
        return v

    def reference(self, t_s: float) -> float:
        self._t_last = t_s
        self.x1d, self.v1d, self.a1d, self.j1d = self.trajectory.eval(t_s - self.t0)
        return self.x1d

    def control(self, dt_s: float) -> float:
        if dt_s > self.dt_max_s:  # a stall: integrate one clamped period, not the gap
            dt_s = self.dt_max_s
            self.stalls += 1
            self.controller.gap()
        u = self.controller.update(self.x1, self.x2, self.p1, self.p2, self.x1d, self.v1d, self.a1d, self.j1d, dt_s)
        self.u = u
        return u

    def limit(self, u: float) -> float:
        lim = self.u_limit_v
        if u - u != 0.0:
            return 0.0
        if u > lim:
            return lim
        if u < -lim:
            return -lim
        return u

    def step(self, t_s: float, dt_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> float:
        self.estimate(t_s, dt_s, x1_m, p1_pa, p2_pa)
        self.reference(t_s)
        u = self.control(dt_s)
        uv = self.limit(u)
        self.publish(u, uv)
        return uv

    def publish(self, u_ctrl_v: float, u_v: float) -> None:
        """Refresh ``values`` after the limit stage: the reference, the estimate, the error, the controller's
        command ``u_ctrl_v`` and the limited command ``u_v``, the hold flag, the controller index and the active
        controller's diagnostics. ``step`` calls it; a caller that runs the stages one by one (the RT loop)
        calls it after ``limit``."""
        u = u_ctrl_v
        uv = u_v
        v = self.values
        v[0] = self.x1d
        v[1] = self.v1d
        v[2] = self.a1d
        v[3] = self.j1d
        v[4] = self.x2
        v[5] = self.x1 - self.x1d
        v[6] = u
        v[7] = uv
        v[8] = 1.0 if self.holding else 0.0
        v[9] = self._ctrl_index
        diag = self.controller.diag
        sl = self._dslice
        if sl is not None:
            v[sl[0]:sl[1]] = diag
        else:
            i = 0
            for k in self._dmap:
                if k >= 0:
                    v[k] = diag[i]
                i += 1


def make_pipeline(press_config, controller_name: str | None, trajectory_params) -> Pipeline:
    """The cycle's non-I/O stages for ``press_config`` (a PressConfig; its ``loop.rate_hz`` is the nominal
    period of the stall policy), the controller ``controller_name``
    (None: ``control.default_controller``) and the reference ``trajectory_params`` (TrajectoryParams, or an
    already-built Trajectory)."""
    model = HydraulicModel(press_config.press)
    cp = press_config.control
    name = controller_name or cp.default_controller
    traj = trajectory_params if isinstance(trajectory_params, Trajectory) else make_trajectory(trajectory_params)
    return Pipeline(model, cp, name, traj, period_s=1.0 / press_config.loop.rate_hz)


__all__ = ["Pipeline", "make_pipeline", "BASE_COLUMNS", "CONTROLLERS"]
