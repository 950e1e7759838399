"""Offline runs of a scenario on the simulated press: closed loop with a pipeline, or open loop from a file.

``simulate(loaded_scenario, pipeline)`` runs the 1 kHz cycle in simulated time, in this order each cycle:
the sensors are read at t_k (``plant.measure()``), the pipeline computes the command from the readings, the
row of signals at t_k is recorded (TRUE state ``x1_true_m, x2_true_mps, p1_true_pa, p2_true_pa``, command,
readings ``x1_m, p1_pa, p2_pa`` -- the names the RT loop and the captures give the measurement --, the
hydraulic force ``force_n`` of the readings (the configured areas), load, spool, then the pipeline's columns),
and the plant advances to t_k+1 with the command held.

``open_loop(loaded_scenario, valve_csv)`` drives the plant with a recorded ``t_s,u_v`` command sequence
(previous-value hold at the 1 ms samples). If the file also carries the position ``x1_m`` (and ``p1_pa``,
``p2_pa``), as the per-cycle files of ``pressctl run`` and the captures do, the plant starts from the
recorded state and the summary's errors are the model's (true) position minus the recorded one: how a user
checks the model against a recorded run. A file of a simulation (``pressctl sim``, an in-process ``pressctl
run``) also has the simulator's truth ``x1_true_m``, ``p1_true_pa``, ``p2_true_pa``; that is the recorded
state then (free of sensor noise).

``PController`` is a plain proportional position controller with the pipeline interface, the stand-in until
``presscontrol.control.pipeline`` exists (and always available as controller ``p``).
"""

from __future__ import annotations

import os
import csv
import math
import operator
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from presscontrol.errors import ConfigError
from presscontrol.hydraulics import hydraulic_force_n
from presscontrol.record import legacy_problem, write_csv as _write_csv
from presscontrol.sim.plant import Plant

BASE_COLUMNS = ("t_s", "x1_true_m", "x2_true_mps", "p1_true_pa", "p2_true_pa", "u_v",
                "x1_m", "p1_pa", "p2_pa", "force_n", "load_n", "spool_v")
_CHUNK = 1000
_STATE_MEASURED = ("x1_m", "p1_pa", "p2_pa")
_STATE_TRUE = ("x1_true_m", "p1_true_pa", "p2_true_pa")


# ------------------------------------------------------------------------------------------------ stand-in
class PController:
    """u = kp (x1d - x1_m) [V], limited to +-u_max, on the scenario's reference (presscontrol.trajectory).

    The pipeline interface: ``columns``, ``values`` (updated in place), ``reset(t, x1, p1, p2)``,
    ``step(t, dt, x1, p1, p2) -> u``. Columns: ``x1d_m, v1d_mps, x2_est_mps, e_m, u_v``. ``kp`` 1000 V/m
    gives a position loop of about 30 rad/s with this valve (0.03 m/s per V): the following error on the
    paper's trajectory I is about 1 mm, a P controller's honest result.
    """

    __slots__ = ("kp", "u_max", "traj", "values", "t0", "_xp", "_tp", "_first")
    columns = ("x1d_m", "v1d_mps", "x2_est_mps", "e_m", "u_v")

    def __init__(self, trajectory_params=None, kp_vpm: float = 1000.0, u_max_v: float = 10.0, hold_m: float | None = None):
        if not (kp_vpm >= 0.0 and math.isfinite(kp_vpm)):
            raise ConfigError([("kp_vpm", kp_vpm, "a finite gain >= 0 V/m")])
        self.kp = float(kp_vpm)
        self.u_max = float(u_max_v)
        from presscontrol.trajectory import HoldTrajectory, make_trajectory

        if trajectory_params is None:
            self.traj = HoldTrajectory(0.0 if hold_m is None else hold_m)
        else:
            self.traj = make_trajectory(trajectory_params)
        self.values = [0.0] * len(self.columns)
        self.t0 = 0.0
        self._xp = 0.0
        self._tp = 0.0
        self._first = True

    def reset(self, t_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> None:
        self.t0 = t_s
        self._xp = x1_m
        self._tp = t_s
        self._first = True
        v = self.values
        v[0] = self.traj.eval(0.0)[0]
        v[1] = 0.0
        v[2] = 0.0
        v[3] = x1_m - v[0]
        v[4] = 0.0

    def step(self, t_s: float, dt_s: float, x1_m: float, p1_pa: float, p2_pa: float) -> float:
        xd, vd, _, _ = self.traj.eval(t_s - self.t0)
        v = self.values
        if not math.isfinite(x1_m):
            v[4] = 0.0
            return 0.0
        if self._first or dt_s <= 0.0:
            vel = 0.0
            self._first = False
        else:
            vel = (x1_m - self._xp) / dt_s
        self._xp = x1_m
        e = x1_m - xd
        u = -self.kp * e
        um = self.u_max
        u = um if u > um else (-um if u < -um else u)
        v[0] = xd
        v[1] = vd
        v[2] = vel
        v[3] = e
        v[4] = u
        return u


#: the simulator's own proportional stand-in, accepted besides the registered controllers
STAND_IN = "p"


def controller_names() -> tuple[str, ...]:
    """Controllers ``pressctl sim --controller`` accepts: the registered ones
    (:mod:`presscontrol.control.registry`), and ``p`` (the stand-in)."""
    from presscontrol.control import registry

    return registry.names() + (STAND_IN,)


def default_controller(loaded=None) -> str:
    """The controller of a run that names none: the scenario's press configuration's
    ``control.default_controller`` (no scenario: the declared default)."""
    if loaded is not None:
        return loaded.config.control.default_controller
    from presscontrol.control.gains import ControlParams

    return ControlParams().default_controller


def make_controller(loaded, name: str):
    """The pipeline called ``name`` for a loaded scenario (``p``: the stand-in); with a ``recipe:`` the press
    cycle's pipeline (:mod:`presscontrol.cycle.pipeline`). A name that is neither raises ConfigError naming
    ``--controller`` and listing the registered names."""
    from presscontrol.control import registry

    cycle = loaded.scenario.recipe is not None  # a press cycle needs force control
    bad = registry.problems([name], "--controller", force=cycle, extra=(STAND_IN,))
    if bad:
        raise ConfigError(bad)
    if cycle:
        from presscontrol.cycle.pipeline import scenario_cycle_pipeline

        return scenario_cycle_pipeline(loaded, loaded.config, None if name == STAND_IN else name)
    if name == STAND_IN:
        return PController(loaded.scenario.trajectory, u_max_v=loaded.config.press.valve_max_v)
    from presscontrol.control.pipeline import make_pipeline

    return make_pipeline(loaded.config, name, loaded.scenario.trajectory)


# ------------------------------------------------------------------------------------------------ result
@dataclass
class SimResult:
    """One run: every signal of every cycle (``data``, one row per cycle, columns ``columns``)."""

    name: str
    columns: tuple
    data: np.ndarray
    metric_start_s: float = 0.5
    step_edges: tuple = ()
    step_window_s: float = 0.3
    wall_s: float = 0.0
    controller: str = ""
    reference_column: str = "x1d_m"
    extra: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"no column {name!r}; columns: {', '.join(self.columns)}") from None

    def write_csv(self, path) -> None:
        _write_csv(path, self.columns, self.data)

    def error(self) -> np.ndarray | None:
        """``e_true_m``: TRUE x1 minus the reference (or, open loop, minus the recorded position) at the sample
        instants; the summary's ``*_error_true_m`` (``*_error_m`` are of the measured ``e_m``)."""
        if self.reference_column not in self.columns:
            return None
        return self.column("x1_true_m") - self.column(self.reference_column)

    def summary(self) -> dict:
        t = self.column("t_s")
        n = len(t)
        dt = float(t[1] - t[0]) if n > 1 else 0.0
        duration = float(t[-1] - t[0] + dt) if n else 0.0
        u = self.column("u_v")
        mask = t >= self.metric_start_s - 1e-9
        out = {"scenario": self.name, "controller": self.controller}
        e = self.error()
        if e is not None and mask.any():
            em = e[mask]
            out["max_abs_error_true_m"] = float(np.max(np.abs(em)))
            out["rms_error_true_m"] = float(np.sqrt(np.mean(em * em)))
            keep = mask.copy()
            for edge in self.step_edges:
                keep &= ~((t >= edge - 1e-9) & (t < edge + self.step_window_s - 1e-9))
            out["max_abs_error_outside_steps_true_m"] = float(np.max(np.abs(e[keep]))) if keep.any() else None
        else:
            out["max_abs_error_true_m"] = out["rms_error_true_m"] = out["max_abs_error_outside_steps_true_m"] = None
        # the measured error e_m (x1_m, the reading, minus the reference), as pressctl run reports it
        if self.reference_column in self.columns and mask.any():
            em = (self.column("x1_m") - self.column(self.reference_column))[mask]
            out["max_abs_error_m"] = float(np.max(np.abs(em)))
            out["rms_error_m"] = float(np.sqrt(np.mean(em * em)))
        else:
            out["max_abs_error_m"] = out["rms_error_m"] = None
        out["peak_abs_u_v"] = float(np.max(np.abs(u[mask]))) if mask.any() else (float(np.max(np.abs(u))) if n else 0.0)
        du = np.diff(u[mask]) if mask.sum() > 1 else np.zeros(1)
        out["rms_du_v"] = float(np.sqrt(np.mean(du * du)))
        out["duration_s"] = duration
        out["wall_s"] = float(self.wall_s)
        out["realtime_factor"] = float(duration / self.wall_s) if self.wall_s > 0 else None
        out["samples"] = int(n)
        out["metric_start_s"] = float(self.metric_start_s)
        out.update(self.extra)
        return out


# ------------------------------------------------------------------------------------------------ runs
def _check_duration(duration_s):
    if duration_s is None:
        return None
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0.0):
        raise ConfigError([("--duration", duration_s, "a positive, finite duration in s")])
    return float(duration_s)


def simulate(loaded, pipeline, duration_s: float | None = None, dt_s: float = 1e-3, plant: Plant | None = None,
             controller: str = "") -> SimResult:
    """Run ``loaded`` (a :class:`~presscontrol.config.LoadedScenario`) in closed loop with ``pipeline``."""
    scn = loaded.scenario
    duration_s = _check_duration(duration_s)
    T = scn.duration_s if duration_s is None else duration_s
    n = int(round(T / dt_s))
    if plant is None:
        plant = Plant.from_scenario(loaded, dt_s=dt_s)
    pcols = tuple(pipeline.columns)
    keep = [i for i, c in enumerate(pcols) if c not in BASE_COLUMNS]
    columns = BASE_COLUMNS + tuple(pcols[i] for i in keep)
    ncol = len(columns)
    data = np.empty((n, ncol))
    values = pipeline.values
    if len(keep) == len(pcols):
        pick = None
    elif len(keep) == 1:
        j = keep[0]
        pick = lambda v: (v[j],)  # noqa: E731
    elif keep:
        pick = operator.itemgetter(*keep)
    else:
        pick = lambda v: ()  # noqa: E731

    a1, a2 = loaded.config.press.area_cap_m2, loaded.config.press.area_rod_m2
    x, p1, p2 = plant.measure()
    pipeline.reset(plant.t_s, x, p1, p2)
    buf: list[float] = []
    ext = buf.extend
    row0 = 0
    sens = plant.sensors
    pstep = pipeline.step
    plstep = plant.step
    measure = plant.measure
    wall0 = time.perf_counter()
    for k in range(n):
        t = k * dt_s
        x, p1, p2 = measure()
        u = pstep(t, dt_s, x, p1, p2)
        ext((t, plant.x1_m, plant.x2_mps, plant.p1_pa, plant.p2_pa, u, x, p1, p2, hydraulic_force_n(p1, p2, a1, a2),
             plant.load_n, plant.spool_v))
        ext(values if pick is None else pick(values))
        plstep(u)
        if len(buf) >= _CHUNK * ncol:
            rows = len(buf) // ncol
            data[row0:row0 + rows] = np.asarray(buf, dtype=float).reshape(rows, ncol)
            row0 += rows
            buf.clear()
    wall = time.perf_counter() - wall0
    if buf:
        rows = len(buf) // ncol
        data[row0:row0 + rows] = np.asarray(buf, dtype=float).reshape(rows, ncol)
    del sens
    return SimResult(name=loaded.name, columns=columns, data=data, metric_start_s=scn.metric_start_s,
                     step_edges=plant.step_edges, step_window_s=scn.step_window_s, wall_s=wall,
                     controller=controller or type(pipeline).__name__,
                     extra={"bad_commands": plant.bad_commands})


def read_valve_csv(path, u_max_v: float):
    """Read and validate a recorded command file: columns ``t_s`` and ``u_v`` (others kept if numeric: the
    measured ``x1_m``, ``p1_pa``, ``p2_pa`` and a simulation's true ``x1_true_m``, ``p1_true_pa``,
    ``p2_true_pa`` are used). Problems name the file, line, column and value; a file
    of an older ``pressctl sim`` (``x1_meas_m``: its ``x1_m`` was the truth) is refused, naming the column."""
    path = Path(path)
    src = str(path)
    if not os.path.isfile(path):
        raise ConfigError([("--valve-file", src, "an existing CSV file with columns t_s, u_v")])
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ConfigError([("line 1", "", "a header with columns t_s, u_v")], source=src)
    header = [h.strip() for h in rows[0]]
    old = legacy_problem(header)
    if old:
        raise ConfigError([("line 1", ",".join(header)[:200], old)], source=src)
    missing = [c for c in ("t_s", "u_v") if c not in header]
    if missing:
        raise ConfigError([("line 1", ",".join(header)[:200], f"a header with column(s) {', '.join(missing)}")], source=src)
    wanted = [c for c in ("t_s", "u_v") + _STATE_MEASURED + _STATE_TRUE if c in header]
    idx = [header.index(c) for c in wanted]
    cols = {c: [] for c in wanted}
    problems = []
    prev_t = None
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        for c, j in zip(wanted, idx):
            cell = row[j].strip() if j < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                problems.append((f"line {ln}, column {c}", cell, "a number"))
                continue
            if not math.isfinite(v):
                problems.append((f"line {ln}, column {c}", cell, "a finite number"))
                continue
            if c == "t_s":
                if prev_t is not None and v <= prev_t:
                    problems.append((f"line {ln}, column t_s", v, f"a time later than the previous row ({prev_t:g} s)"))
                prev_t = v
            if c == "u_v" and abs(v) > u_max_v:
                problems.append((f"line {ln}, column u_v", v, f"a command within +-{u_max_v:g} V (valve_max_v)"))
            cols[c].append(v)
        if len(problems) >= 20:
            break
    if not problems and len(cols["t_s"]) < 2:
        problems.append(("line 2", len(cols["t_s"]), "at least two data rows"))
    if problems:
        raise ConfigError(problems, source=src)
    return {c: np.asarray(v, dtype=float) for c, v in cols.items()}


def open_loop(loaded, valve_csv_path, dt_s: float = 1e-3, duration_s: float | None = None) -> SimResult:
    """Replay a recorded ``t_s,u_v`` command file against the scenario's plant (see the module doc)."""
    press = loaded.config.press
    rec = read_valve_csv(valve_csv_path, press.valve_max_v)
    duration_s = _check_duration(duration_s)
    tr, ur = rec["t_s"], rec["u_v"]
    t0 = float(tr[0])
    span = float(tr[-1] - t0) + dt_s
    T = span if duration_s is None else min(duration_s, span)
    n = int(round(T / dt_s))
    plant = Plant.from_scenario(loaded, dt_s=dt_s)
    # the recorded state: a simulation's truth where the file has it, else the measurement
    xc, p1c, p2c = _STATE_TRUE if _STATE_TRUE[0] in rec else _STATE_MEASURED
    has_x = xc in rec
    if has_x:
        x0 = min(max(float(rec[xc][0]), 0.0), press.stroke_m)
        p1 = float(rec[p1c][0]) if p1c in rec else None
        p2 = float(rec[p2c][0]) if p2c in rec else None
        plant.reset(x0, p1, p2, t_s=t0)
    else:
        plant.reset(plant.x1_m, t_s=t0)
    ts = t0 + dt_s * np.arange(n)
    # previous-value hold: the command recorded at or before each sample instant
    j = np.searchsorted(tr, ts + 1e-9, side="right") - 1
    u_seq = ur[np.clip(j, 0, len(ur) - 1)].tolist()
    columns = BASE_COLUMNS + (("x1_rec_m",) if has_x else ())
    if has_x:
        x_rec = np.interp(ts, tr, rec[xc]).tolist()
    buf: list[float] = []
    ext = buf.extend
    a1, a2 = press.area_cap_m2, press.area_rod_m2
    wall0 = time.perf_counter()
    for k in range(n):
        x, p1m, p2m = plant.measure()
        u = u_seq[k]
        ext((ts[k], plant.x1_m, plant.x2_mps, plant.p1_pa, plant.p2_pa, u, x, p1m, p2m, hydraulic_force_n(p1m, p2m, a1, a2),
             plant.load_n, plant.spool_v))
        if has_x:
            buf.append(x_rec[k])
        plant.step(u)
    wall = time.perf_counter() - wall0
    data = np.asarray(buf, dtype=float).reshape(n, len(columns))
    return SimResult(name=loaded.name, columns=columns, data=data,
                     metric_start_s=t0 + loaded.scenario.metric_start_s if has_x else t0,
                     step_edges=plant.step_edges, step_window_s=loaded.scenario.step_window_s, wall_s=wall,
                     controller="open-loop:" + Path(valve_csv_path).name, reference_column="x1_rec_m",
                     extra={"open_loop_file": str(valve_csv_path)})
