"""``pressctl identify``: the simulator's own equations fitted to a recorded identification stroke.

The model is :class:`presscontrol.sim.plant.Plant` (eqs (1)-(7) of :mod:`presscontrol.hydraulics` plus the
valve spool, overlap, edge gains, null leakage and Stribeck friction), built from the press configuration
with the parameters under test. It is driven by the RECORDED command and compared with the RECORDED
measurements: position ``x1_m``, pressures ``p1_pa``, ``p2_pa`` and the command ``u_v`` -- what a real press
records, and the names every per-cycle file gives the measurement (a file of ``pressctl sim`` carries the
simulator's true state as ``x1_true_m``, ... besides; it is never used).

Output error in windows (multiple shooting with measured initial states): the record is cut into windows
of ``window_s`` (1 s); each window's replay starts from the recorded state at its first sample (position and
pressures smoothed by a local quadratic fit over 21 samples, velocity from its slope, the spool from the
known valve dynamics driven by the recorded command). An open-loop replay of a whole 20 s stroke would
integrate every flow error into a position drift that leaves any linearisation; 1 s windows keep the
position error proportional to the flow-gain error, so the fit is well posed from the nominal model on.
Residuals: position / ``sigma_x`` and pressures / ``sigma_p`` at every ``stride``-th sample.

Fitted (``PARAMETERS``): flow gain per edge, overlap, null leakage, bulk modulus, viscous damping, Coulomb
friction, the Stribeck ratio (at the configured Stribeck velocity), moving mass, and a constant force offset
(pressure transducer offsets, an unmodelled constant load) that keeps those out of the mass. Taken as known
(data sheet, configuration): areas, volumes, stroke, supply and tank pressure, the valve's bandwidth and
damping, the friction velocity scale, the computation delay.

``scipy.optimize.least_squares`` (trust region reflective, bounded, 2-point Jacobian); confidence
intervals from the Jacobian at the solution, cov = s^2 (J^T J)^-1 with s^2 the residual variance. The
residuals are correlated in time (model error, not white noise), so these are the intervals of the data as
if independent: a lower bound on the true uncertainty, good for telling a well-determined parameter from a
poorly excited one.
"""

from __future__ import annotations

import os
import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from presscontrol.errors import ConfigError
from presscontrol.record import legacy_problem
from presscontrol.params import Deviations, FrictionExtras, PlantParams, PressParams, SensorParams, StepLoad

# --------------------------------------------------------------------------------------------- parameters

#: (name, configuration key path, unit, lower bound, upper bound) of the internal vector. The internal
#: values: factors of the press configuration's nominal value, except overlap [V], leakage [1e-13
#: m^3/(s Pa)], the Stribeck ratio [-] and the force offset [kN].
PARAMETERS = (
    ("flow_gain_a", "plant.valve.gain_a_factor", "-", 0.2, 5.0),
    ("flow_gain_b", "plant.valve.gain_b_factor", "-", 0.2, 5.0),
    ("overlap", "plant.valve.overlap_v", "V", 0.0, 0.5),
    ("null_leakage", "plant.valve.null_leakage", "m^3/(s Pa)", 0.0, 100.0),
    ("bulk_modulus", "press.bulk_modulus_pa", "Pa", 0.2, 5.0),
    ("viscous_damping", "press.viscous_damping_nspm", "N s/m", 0.0, 10.0),
    ("coulomb_friction", "press.coulomb_friction_n", "N", 0.0, 10.0),
    ("stribeck_ratio", "plant.friction.stribeck_ratio", "-", 1.0, 5.0),
    ("mass", "press.mass_kg", "kg", 0.2, 5.0),
    ("force_offset", "", "N", -50.0, 50.0),
)
NAMES = tuple(p[0] for p in PARAMETERS)
_LEAK_UNIT = 1e-13
_OFFSET_UNIT = 1e3


#: the columns of a recorded stroke that identification reads: the command and the measurement
RECORDING_COLUMNS = ("t_s", "u_v", "x1_m", "p1_pa", "p2_pa")

@dataclass(frozen=True)
class BaseModel:
    """What the fit starts from and takes as known: the press configuration's nominal model and the
    plant-only facts of a data sheet (valve dynamics, Stribeck velocity, delay)."""

    press: PressParams = field(default_factory=PressParams)
    valve_bandwidth_hz: float = 80.0
    valve_damping: float = 0.7
    overlap_v: float = 0.0
    null_leakage: float = 3e-13
    stribeck_velocity_mps: float = 1e-3
    delay_samples: int = 0
    substep_s: float = 2e-4

    @classmethod
    def from_config(cls, config, scenario=None) -> "BaseModel":
        """From a loaded press configuration; the valve data (bandwidth, damping, overlap, leakage), the
        Stribeck velocity and the delay from a scenario's plant if given (its deviations are NOT used: the
        model is the configuration's)."""
        kw = {"press": config.press}
        if scenario is not None:
            pl = scenario.plant
            kw.update(valve_bandwidth_hz=pl.valve.bandwidth_hz, valve_damping=pl.valve.damping,
                      overlap_v=pl.valve.overlap_v, null_leakage=pl.valve.null_leakage,
                      stribeck_velocity_mps=pl.friction.stribeck_velocity_mps,
                      delay_samples=scenario.computation_delay_samples, substep_s=pl.substep_s)
        return cls(**kw)

    def start(self) -> np.ndarray:
        """The internal parameter vector of the nominal model (the fit's starting point)."""
        return np.array([1.0, 1.0, self.overlap_v, self.null_leakage / _LEAK_UNIT, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0])

    def plant_params(self, theta) -> tuple[PlantParams, tuple]:
        """The simulated plant (and its loads) of the internal vector ``theta``."""
        ga, gb, ov, kl, beta, b, fc, rs, m, d0 = (float(v) for v in theta)
        base = PlantParams()
        plant = dataclasses.replace(
            base,
            deviations=Deviations(mass_factor=m, damping_factor=b, bulk_modulus_factor=beta, coulomb_factor=fc),
            valve=dataclasses.replace(base.valve, bandwidth_hz=self.valve_bandwidth_hz, damping=self.valve_damping,
                                      overlap_v=max(ov, 0.0), null_leakage=max(kl, 0.0) * _LEAK_UNIT,
                                      gain_a_factor=ga, gain_b_factor=gb),
            relief=dataclasses.replace(base.relief, chamber="none"),
            friction=FrictionExtras(stribeck_ratio=max(rs, 1.0), stribeck_velocity_mps=self.stribeck_velocity_mps),
            substep_s=self.substep_s)
        loads = (StepLoad(force_n=d0 * _OFFSET_UNIT, on_s=0.0, off_s=1e9),) if d0 else ()
        return plant, loads

    def values(self, theta) -> dict:
        """The configuration values (SI) of the internal vector, by key path; per-edge flow gains too."""
        ga, gb, ov, kl, beta, b, fc, rs, m, d0 = (float(v) for v in theta)
        p = self.press
        kqv_a, kqv_b = p.flow_gain * ga, p.flow_gain * gb
        mean = 0.5 * (kqv_a + kqv_b)
        return {
            "press.flow_gain": mean,
            "plant.valve.gain_a_factor": kqv_a / mean,
            "plant.valve.gain_b_factor": kqv_b / mean,
            "plant.valve.overlap_v": ov,
            "plant.valve.null_leakage": kl * _LEAK_UNIT,
            "press.bulk_modulus_pa": p.bulk_modulus_pa * beta,
            "press.viscous_damping_nspm": p.viscous_damping_nspm * b,
            "press.coulomb_friction_n": p.coulomb_friction_n * fc,
            "plant.friction.stribeck_ratio": rs,
            "press.mass_kg": p.mass_kg * m,
        }

    def si(self, theta) -> dict:
        """Each fitted parameter in SI units, by its name in :data:`NAMES`."""
        ga, gb, ov, kl, beta, b, fc, rs, m, d0 = (float(v) for v in theta)
        p = self.press
        return {"flow_gain_a": p.flow_gain * ga, "flow_gain_b": p.flow_gain * gb, "overlap": ov,
                "null_leakage": kl * _LEAK_UNIT, "bulk_modulus": p.bulk_modulus_pa * beta,
                "viscous_damping": p.viscous_damping_nspm * b, "coulomb_friction": p.coulomb_friction_n * fc,
                "stribeck_ratio": rs, "mass": p.mass_kg * m, "force_offset": d0 * _OFFSET_UNIT}

    def si_scale(self) -> np.ndarray:
        """d(SI value)/d(internal value) for each parameter (to turn intervals into SI)."""
        p = self.press
        return np.array([p.flow_gain, p.flow_gain, 1.0, _LEAK_UNIT, p.bulk_modulus_pa, p.viscous_damping_nspm,
                         p.coulomb_friction_n, 1.0, p.mass_kg, _OFFSET_UNIT])


SI_UNITS = {"flow_gain_a": "m^3/(s V Pa^0.5)", "flow_gain_b": "m^3/(s V Pa^0.5)", "overlap": "V",
            "null_leakage": "m^3/(s Pa)", "bulk_modulus": "Pa", "viscous_damping": "N s/m",
            "coulomb_friction": "N", "stribeck_ratio": "-", "mass": "kg", "force_offset": "N"}


# --------------------------------------------------------------------------------------------- recording
@dataclass
class Recording:
    """The measured signals of a stroke at a fixed sample period ``dt_s``."""

    t: np.ndarray
    u: np.ndarray
    x1: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    dt_s: float
    source: str = ""
    columns: tuple = ()

    @classmethod
    def from_columns(cls, columns, data, source: str = "") -> "Recording":
        """From named columns (of a pressctl sim result too: its measured columns, never the truth)."""
        columns = tuple(columns)
        names = RECORDING_COLUMNS
        t, u, x1, p1, p2 = (np.asarray(data[:, columns.index(c)], dtype=float) for c in names)
        return cls(t=t, u=u, x1=x1, p1=p1, p2=p2, dt_s=float(np.median(np.diff(t))), source=source, columns=columns)


#: the longest stroke read: 10 minutes at 1 kHz (the shipped stroke is 17 s; each optimiser step replays it ~11 times)
MAX_ROWS = 600_000
#: the largest recording file read (600000 rows of a pressctl sim file with every column are about 200 MB)
MAX_CSV_BYTES = 256 << 20
_NL = b"\n"


def _read_table(path, src: str):
    """(header, data rows as an (n, columns) array) of a CSV of numbers, read defensively: a regular file of at
    most MAX_CSV_BYTES of UTF-8 text without NUL bytes, at most MAX_ROWS rows, every row with the header's
    number of fields. Problems are ConfigErrors naming the file and the line."""
    import csv
    import io
    import os
    import stat

    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError([("--csv", src, "a regular file of a recorded stroke (this is a directory, device or pipe)")])
        if st.st_size > MAX_CSV_BYTES:
            raise ConfigError([("--csv", f"{st.st_size} bytes", f"a recording of at most {MAX_CSV_BYTES} bytes "
                                f"({MAX_ROWS} rows: 10 min at 1 kHz)")], source=src)
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CSV_BYTES + 1)
    except OSError as exc:
        raise ConfigError([("--csv", src, f"a readable file ({exc.strerror or exc})")]) from None
    if len(raw) > MAX_CSV_BYTES:
        raise ConfigError([("--csv", f"more than {MAX_CSV_BYTES} bytes", "a smaller recording")], source=src)
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ConfigError([(f"line {raw.count(_NL, 0, nul) + 1}", f"a NUL byte at offset {nul}",
                            "a CSV text file (this looks binary)")], source=src)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError([(f"line {raw.count(_NL, 0, exc.start) + 1}", f"byte 0x{raw[exc.start]:02X} at offset {exc.start}",
                            "UTF-8 text")], source=src) from None
    del raw
    rows = text.count("\n") - (1 if text.endswith("\n") else 0)
    if rows > MAX_ROWS:
        raise ConfigError([("rows", rows, f"a recording of at most {MAX_ROWS} rows (10 min at 1 kHz)")], source=src)
    try:
        header = tuple(h.strip() for h in next(csv.reader(io.StringIO(text))))
    except (StopIteration, csv.Error) as exc:
        raise ConfigError([("line 1", "", f"a header row of column names ({exc or 'the file is empty'})")], source=src) from None
    if rows < 1:
        raise ConfigError([("rows", 0, "at least 2000 samples (2 s at 1 kHz) of a stroke below the header")], source=src)
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ConfigError([("", src, f"a CSV file of numbers ({str(exc)[:200]})")], source=src) from None
    if data.shape[0] == 0 or data.shape[1] != len(header):
        raise ConfigError([("line 2", f"{data.shape[1] if data.size else 0} fields",
                            f"{len(header)} numbers in every row, one per header column")], source=src)
    return header, data


def read_recording(path) -> Recording:
    """Read a per-cycle CSV of a stroke: ``t_s``, ``u_v`` and the measured ``x1_m``, ``p1_pa``, ``p2_pa`` (a
    capture, a ``pressctl run`` or a ``pressctl sim`` file; an older sim file, whose ``x1_m`` was the truth, is
    refused naming its ``x1_meas_m``). Problems name the file, the column and the row (limits: MAX_ROWS,
    MAX_CSV_BYTES)."""
    src = str(path)
    if not os.path.isfile(path):
        raise ConfigError([("--csv", src, "an existing CSV file of a recorded stroke")])
    header, data = _read_table(path, src)
    old = legacy_problem(header)
    if old:
        raise ConfigError([("line 1", ",".join(header)[:200], old)], source=src)
    names = RECORDING_COLUMNS
    missing = [c for c in names if c not in header]
    if missing:
        raise ConfigError([("line 1", ",".join(header)[:200], f"a header with column(s) {', '.join(missing)}")], source=src)
    cols = [data[:, header.index(c)] for c in names]
    problems = []
    for c, v in zip(names, cols):
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            problems.append((f"line {int(bad[0]) + 2}, column {c}", float(v[bad[0]]), "a finite number"))
    t = cols[0]
    if len(t) < 2000:
        problems.append(("rows", len(t), "at least 2000 samples (2 s at 1 kHz) of a stroke"))
    else:
        dt = np.diff(t)
        if np.any(dt <= 0.0):
            k = int(np.flatnonzero(dt <= 0.0)[0])
            problems.append((f"line {k + 3}, column t_s", float(t[k + 1]), f"a time later than the previous row ({t[k]:g} s)"))
        else:
            med = float(np.median(dt))
            off = np.abs(dt - med) > 0.5 * med
            if off.mean() > 0.01:
                problems.append(("column t_s", f"{100 * off.mean():.1f} % irregular samples",
                                 f"a fixed sample period (median {med * 1e3:g} ms; at most 1 % of the periods off by half)"))
    if problems:
        raise ConfigError(problems, source=src)
    return Recording.from_columns(header, data, source=src)


# --------------------------------------------------------------------------------------------- replay
def _smooth(y: np.ndarray, half: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(value, slope per sample) of a local quadratic fit over 2 half + 1 samples (Savitzky-Golay)."""
    from scipy.signal import savgol_filter

    n = 2 * half + 1
    return savgol_filter(y, n, 2, mode="interp"), savgol_filter(y, n, 2, deriv=1, mode="interp")


def spool_trajectory(u: np.ndarray, dt_s: float, bandwidth_hz: float, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """(spool [V], spool rate [V/s]) at each sample instant for the held command ``u`` (the exact solution
    of the plant's 2nd-order spool, starting at rest at u[0])."""
    from presscontrol.sim.plant import expm2

    wn = 2.0 * math.pi * bandwidth_hz
    b11, b12, b21, b22 = expm2(0.0, 1.0, -wn * wn, -2.0 * damping * wn, dt_s)
    n = len(u)
    xv = np.empty(n)
    xr = np.empty(n)
    x, r = float(u[0]), 0.0
    for k in range(n):
        xv[k] = x
        xr[k] = r
        e = x - u[k]
        x, r = b11 * e + b12 * r + u[k], b21 * e + b22 * r
    return xv, xr


class Replay:
    """The recorded stroke prepared for replays: windows, initial states, applied command."""

    def __init__(self, rec: Recording, base: BaseModel, window_s: float = 1.0, stride: int = 2,
                 sigma_x_m: float = 1e-5, sigma_p_pa: float = 5e4):
        if not (window_s > 0.05 and math.isfinite(window_s)):
            raise ConfigError([("--window", window_s, "a replay window of more than 0.05 s")])
        self.rec = rec
        self.base = base
        n = len(rec.t)
        d = int(base.delay_samples)
        # the command that reached the valve at sample k (the computation delay is the configuration's)
        self.u_app = np.concatenate((np.full(d, rec.u[0]), rec.u[: n - d])) if d else rec.u.copy()
        self.xv, self.xr = spool_trajectory(self.u_app, rec.dt_s, base.valve_bandwidth_hz, base.valve_damping)
        self.x0, vx = _smooth(rec.x1)
        self.v0 = vx / rec.dt_s
        self.p10, _ = _smooth(rec.p1)
        self.p20, _ = _smooth(rec.p2)
        w = max(2, int(round(window_s / rec.dt_s)))
        self.windows = [(k, min(k + w, n)) for k in range(0, n - 1, w) if min(k + w, n) - k >= 2]
        self.stride = int(stride)
        self.sigma_x = float(sigma_x_m)
        self.sigma_p = float(sigma_p_pa)
        idx = np.concatenate([np.arange(a, b) for a, b in self.windows])
        self.pick = idx[:: self.stride]
        self.evaluations = 0

    def run(self, theta) -> np.ndarray:
        """Replay every window with the model of ``theta``: rows (x1, p1, p2) at every sample."""
        from presscontrol.sim.plant import Plant

        base = self.base
        plant_p, loads = base.plant_params(theta)
        plant = Plant(base.press, plant_p, SensorParams(), loads, dt_s=self.rec.dt_s)
        n = len(self.rec.t)
        out = np.full((n, 3), np.nan)
        L = base.press.stroke_m
        t = self.rec.t
        u = self.u_app.tolist()
        step = plant.step
        for a, b in self.windows:
            plant.reset(min(max(float(self.x0[a]), 0.0), L), float(self.p10[a]), float(self.p20[a]), t_s=float(t[a]))
            plant.x2_mps = float(self.v0[a])
            plant.spool_v = float(self.xv[a])
            plant.spool_vps = float(self.xr[a])
            rows = []
            app = rows.append
            for k in range(a, b):
                app((plant.x1_m, plant.p1_pa, plant.p2_pa))
                step(u[k])
            out[a:b] = rows
        self.evaluations += 1
        return out

    def residuals(self, theta) -> np.ndarray:
        y = self.run(theta)
        k = self.pick
        rec = self.rec
        r = np.concatenate(((y[k, 0] - rec.x1[k]) / self.sigma_x, (y[k, 1] - rec.p1[k]) / self.sigma_p,
                            (y[k, 2] - rec.p2[k]) / self.sigma_p))
        # a diverging trial (bounds far from the press) must not stop the optimiser: a large finite residual
        return np.nan_to_num(r, nan=1e6, posinf=1e6, neginf=-1e6)

    def errors(self, theta) -> dict:
        """Replay errors of ``theta`` over every sample: RMS and max |e| of x1 [m] and of p1, p2 [Pa]."""
        y = self.run(theta)
        rec = self.rec
        ex = y[:, 0] - rec.x1
        ep = np.concatenate((y[:, 1] - rec.p1, y[:, 2] - rec.p2))
        return {"rms_x1_m": float(np.sqrt(np.mean(ex * ex))), "max_abs_x1_m": float(np.max(np.abs(ex))),
                "rms_p_pa": float(np.sqrt(np.mean(ep * ep))), "max_abs_p_pa": float(np.max(np.abs(ep)))}


# --------------------------------------------------------------------------------------------- the fit
@dataclass
class IdentResult:
    """The identified parameters: internal vector, SI values with 95 % intervals, configuration values,
    replay errors before (the configuration's model) and after."""

    theta: np.ndarray
    base: BaseModel
    si: dict
    ci95: dict
    values: dict
    before: dict
    after: dict
    evaluations: int
    wall_s: float
    window_s: float
    samples: int
    status: str

    def to_json(self) -> dict:
        return {
            "values": self.values,
            "parameters": {n: {"value": self.si[n], "ci95": self.ci95[n], "unit": SI_UNITS[n],
                               "key": next(p[1] for p in PARAMETERS if p[0] == n) or None}
                           for n in NAMES},
            "replay_before": self.before, "replay_after": self.after,
            "window_s": self.window_s, "samples": self.samples, "evaluations": self.evaluations,
            "wall_s": self.wall_s, "status": self.status,
        }


def identify(rec: Recording, base: BaseModel, *, window_s: float = 1.0, stride: int = 2, max_nfev: int = 30,
             x0=None) -> IdentResult:
    """Fit the model to ``rec`` (see the module docstring). ``max_nfev`` bounds the optimiser's steps (its
    function evaluations; each 2-point Jacobian costs one replay per parameter on top)."""
    from scipy.optimize import least_squares

    wall0 = time.perf_counter()
    rp = Replay(rec, base, window_s=window_s, stride=stride)
    lo = np.array([p[3] for p in PARAMETERS])
    hi = np.array([p[4] for p in PARAMETERS])
    start = base.start() if x0 is None else np.asarray(x0, dtype=float)
    start = np.clip(start, lo + 1e-6 * (hi - lo), hi - 1e-6 * (hi - lo))
    before = rp.errors(base.start())
    # scales of the internal parameters: factors ~1, overlap ~0.05 V, leakage ~3 units, offset ~0.2 kN
    x_scale = np.array([0.1, 0.1, 0.02, 1.0, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    sol = least_squares(rp.residuals, start, bounds=(lo, hi), x_scale=x_scale, diff_step=1e-4, method="trf",
                        max_nfev=max_nfev, xtol=1e-6, ftol=1e-8)
    theta = sol.x
    J = sol.jac
    m, n = J.shape
    s2 = 2.0 * sol.cost / max(m - n, 1)
    try:
        cov = np.linalg.pinv(J.T @ J) * s2
        half = 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:  # pragma: no cover
        half = np.full(n, np.inf)
    after = rp.errors(theta)
    si = base.si(theta)
    scale = base.si_scale()
    ci = {name: float(half[i] * scale[i]) for i, name in enumerate(NAMES)}
    return IdentResult(theta=theta, base=base, si=si, ci95=ci, values=base.values(theta), before=before,
                       after=after, evaluations=rp.evaluations, wall_s=time.perf_counter() - wall0,
                       window_s=window_s, samples=len(rec.t), status=str(sol.message))
