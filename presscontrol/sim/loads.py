"""External forces on the ram for the simulated press (positive opposes +x, i.e. resists the downstroke).

Each load is a small object with ``force(t_s, x1_m, x2_mps) -> N`` and a flag ``time_only`` (True when the
force does not depend on the ram's state, so the plant can evaluate it once per RK4 stage time instead of once
per stage). Built from the records of :mod:`presscontrol.params` by :func:`build_loads`.
"""

from __future__ import annotations

import bisect
import csv
import io
import math
from pathlib import Path

from presscontrol.errors import ConfigError
from presscontrol.params import ContactLoad, CsvLoad, SineLoad, StepLoad
from presscontrol.yamlio import read_text

#: the largest force series read (about 2.5 million rows)
MAX_CSV_BYTES = 64 << 20

_sin = math.sin


class StepForce:
    __slots__ = ("force_n", "on_s", "off_s")
    time_only = True

    def __init__(self, p: StepLoad):
        self.force_n = float(p.force_n)
        self.on_s = float(p.on_s)
        self.off_s = float(p.off_s)

    def force(self, t: float, x1: float = 0.0, x2: float = 0.0) -> float:
        return self.force_n if self.on_s <= t < self.off_s else 0.0

    def edges(self) -> tuple[float, ...]:
        return tuple(e for e in (self.on_s, self.off_s) if e < 1e8)


class SineForce:
    __slots__ = ("amp", "w", "phase", "offset")
    time_only = True

    def __init__(self, p: SineLoad):
        self.amp = float(p.amplitude_n)
        self.w = 2.0 * math.pi * float(p.frequency_hz)
        self.phase = float(p.phase_rad)
        self.offset = float(p.offset_n)

    def force(self, t: float, x1: float = 0.0, x2: float = 0.0) -> float:
        return self.offset + self.amp * _sin(self.w * t + self.phase)


class ContactForce:
    """A workpiece: spring (and damper while compressing) once the ram passes ``onset_m``. Never pulls."""

    __slots__ = ("onset", "k", "c")
    time_only = False

    def __init__(self, p: ContactLoad):
        self.onset = float(p.onset_m)
        self.k = float(p.stiffness_npm)
        self.c = float(p.damping_nspm)

    def force(self, t: float, x1: float, x2: float) -> float:
        pen = x1 - self.onset
        if pen <= 0.0:
            return 0.0
        f = self.k * pen
        if x2 > 0.0:
            f += self.c * x2
        return f


class TableForce:
    """A force series from a CSV file (columns ``t_s``, ``force_n``), linear interpolation, held outside."""

    __slots__ = ("t", "f", "n", "_i")
    time_only = True

    def __init__(self, p: CsvLoad, base_dir=".", key: str = "loads[].file"):
        path = (Path(base_dir) / p.file)
        t, f = read_force_csv(path, key)
        scale = float(p.scale)
        self.t = t
        self.f = [scale * v for v in f]
        self.n = len(t)
        self._i = 0

    def force(self, t: float, x1: float = 0.0, x2: float = 0.0) -> float:
        ts = self.t
        if t <= ts[0]:
            return self.f[0]
        if t >= ts[-1]:
            return self.f[-1]
        i = self._i  # time advances monotonically: try the cached interval first
        if not (ts[i] <= t < ts[i + 1]):
            i = bisect.bisect_right(ts, t) - 1
            self._i = i
        t0 = ts[i]
        f0 = self.f[i]
        return f0 + (self.f[i + 1] - f0) * (t - t0) / (ts[i + 1] - t0)


def read_force_csv(path, key: str = "file") -> tuple[list[float], list[float]]:
    """Read and validate a force series; problems name the file, line and column."""
    path = Path(path)
    src = str(path)
    try:
        exists = path.is_file()
    except (OSError, ValueError):
        exists = False
    if not exists:
        raise ConfigError([(key, str(path), "an existing CSV file with columns t_s, force_n")])
    text = read_text(path, max_bytes=MAX_CSV_BYTES)  # UTF-8, no NUL, bounded: ConfigError naming the file
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:  # a field over the csv module's limit, a bad quote
        raise ConfigError([("", src, f"a CSV file with columns t_s, force_n ({exc})")], source=src) from None
    if not rows:
        raise ConfigError([("line 1", "", "a header with columns t_s, force_n")], source=src)
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("t_s", "force_n") if c not in header]
    if missing:
        raise ConfigError([("line 1", ",".join(header), f"a header with column(s) {', '.join(missing)}")], source=src)
    it, jf = header.index("t_s"), header.index("force_n")
    t, f, problems = [], [], []
    for ln, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        vals = []
        for col, j in (("t_s", it), ("force_n", jf)):
            cell = row[j].strip() if j < len(row) else ""
            try:
                v = float(cell)
            except ValueError:
                problems.append((f"line {ln}, column {col}", cell, "a number"))
                v = math.nan
                vals.append(v)
                continue
            if not math.isfinite(v):
                problems.append((f"line {ln}, column {col}", cell, "a finite number"))
            vals.append(v)
        if len(vals) == 2 and all(math.isfinite(v) for v in vals):
            if t and vals[0] <= t[-1]:
                problems.append((f"line {ln}, column t_s", vals[0], f"a time later than the previous row ({t[-1]:g} s)"))
            t.append(vals[0])
            f.append(vals[1])
        if len(problems) >= 20:
            break
    if not problems and len(t) < 1:
        problems.append(("line 2", "", "at least one data row"))
    if problems:
        raise ConfigError(problems, source=src)
    return t, f


def build_loads(loads, base_dir=".") -> list:
    out = []
    for i, p in enumerate(loads):
        if isinstance(p, StepLoad):
            out.append(StepForce(p))
        elif isinstance(p, SineLoad):
            out.append(SineForce(p))
        elif isinstance(p, ContactLoad):
            out.append(ContactForce(p))
        elif isinstance(p, CsvLoad):
            out.append(TableForce(p, base_dir, key=f"loads[{i}].file"))
        elif hasattr(p, "force") and hasattr(p, "time_only"):
            out.append(p)  # an already built force object (tests, tools)
        else:
            raise ConfigError([(f"loads[{i}]", p, "a step, sine, contact or csv load")])
    return out
