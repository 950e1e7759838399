"""What operators see: the display unit of a recorded signal, the hydraulic force, fault spans.

Inside the program everything is SI and a column name ends in its unit (``x1_m``, ``p1_pa``, ``u_v``,
:mod:`presscontrol.record`). On screen and in plots the press engineer's units are used, one per quantity:
positions in mm, velocities in mm/s, pressures in bar, forces in kN, the valve command in V, loop timing in
us. Shared by ``pressctl plot``, ``pressctl watch`` and ``pressctl status``.
"""

from __future__ import annotations


#: column-name suffix -> (factor from SI, display unit, quantity); longest suffix first
UNITS = (
    ("_mps3", 1e3, "mm/s^3", "jerk"),
    ("_mps2", 1e3, "mm/s^2", "acceleration"),
    ("_nspm", 1e-3, "kN s/m", "damping"),
    ("_nps", 1e-3, "kN/s", "force rate"),
    ("_mps", 1e3, "mm/s", "velocity"),
    ("_ms", 1e3, "mm s", "integral of position"),
    ("_pa", 1e-5, "bar", "pressure"),
    ("_us", 1.0, "us", "time"),
    ("_m", 1e3, "mm", "position"),
    ("_n", 1e-3, "kN", "force"),
    ("_v", 1.0, "V", "voltage"),
    ("_s", 1.0, "s", "time"),
)
#: bar per Pa, the one pressure unit on screen
BAR = 1e-5


def display_unit(column: str) -> tuple[float, str]:
    """(factor, unit) to show an SI column in the operator's unit; (1, '') for flags and counters."""
    for suffix, k, unit, _q in UNITS:
        if column.endswith(suffix):
            return k, unit
    return 1.0, ""


def label(column: str) -> str:
    k, unit = display_unit(column)
    return f"{column} [{unit}]" if unit else f"{column} [-]"


def press_areas(config_path=None) -> tuple[float, float]:
    """(A1, A2) [m^2] of the press configuration (default: the shipped config/press.yaml)."""
    from presscontrol.config import load_press_config
    from presscontrol.data import data_path

    cfg = load_press_config(config_path or data_path("config/press.yaml"))
    return float(cfg.press.area_cap_m2), float(cfg.press.area_rod_m2)


def fault_spans(t, bits) -> list[tuple[float, float, int]]:
    """Contiguous runs of rows where ``bits`` != 0: (t of the first row, t of the row after the run (or the
    last row), OR of the bits in the run)."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    b = np.nan_to_num(np.asarray(bits, dtype=float)).astype(np.int64)
    on = b != 0
    if not on.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate(([False], on, [False])).astype(np.int8)))
    out = []
    for lo, hi in zip(edges[::2], edges[1::2]):
        out.append((float(t[lo]), float(t[min(hi, len(t) - 1)]), int(np.bitwise_or.reduce(b[lo:hi]))))
    return out


#: CiA 301 NMT states of the I/O node (io_device_state), as the heartbeat reports them
NMT_STATES = {0: "BOOT-UP", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}


def nmt_name(state) -> str:
    if state is None or state != state:
        return "-"
    s = int(state)
    return f"{NMT_STATES.get(s, 'UNKNOWN')} ({s})"


#: the daemon's SI request fields -> the pressctl option the operator typed (in mm, mm/s)
OPERATOR_FIELDS = {"to_m": "--to", "speed_mps": "--speed", "velocity_mps": "--velocity", "distance_m": "--distance",
                   "lease_s": "--lease", "seconds": "--seconds", "out": "--out"}

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"


def in_operator_units(message: str) -> str:
    """A daemon refusal in the units the operator typed: ``field 'to_m': 0.3 m is outside the soft limits
    [0.005, 0.205] m`` -> ``--to (field 'to_m'): 300 mm is outside the soft limits [5, 205] mm``. Lengths in m and speeds in
    m/s become mm and mm/s; SI field names become the pressctl options."""
    import re

    def mm(v: str) -> str:
        return f"{float(v) * 1e3:g}"

    out = re.sub(r"field '(\w+)'", lambda m: f"{OPERATOR_FIELDS[m.group(1)]} (field '{m.group(1)}')"
                 if m.group(1) in OPERATOR_FIELDS else m.group(0), message)
    out = re.sub(r"([\[(])" + _NUM + r", " + _NUM + r"([\])]) (m/s|m)\b",
                 lambda m: f"{m.group(1)}{mm(m.group(2))}, {mm(m.group(3))}{m.group(4)} m{m.group(5)}", out)
    out = re.sub(_NUM + r" (m/s|m)\b", lambda m: f"{mm(m.group(1))} m{m.group(2)}", out)
    return out
