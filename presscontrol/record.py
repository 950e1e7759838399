"""Per-cycle signal recording: a preallocated ring buffer of named, unit-carrying columns.

The same column names appear in the ring buffer, the recorded CSV, the plots and ``pressctl status``
(ARCHITECTURE rule 5). A column name ends in its unit: ``x1_m``, ``x2_mps``, ``p1_pa``, ``u_v``, ``t_s``,
``compute_us``; flags and counters end in nothing unit-like and are documented where they are produced.

In the 1 kHz path only :meth:`RingBuffer.push` is called: it writes one row into a preallocated float64
array (no allocation besides the row the caller already holds).
"""

from __future__ import annotations

import csv
import io
import math
from typing import Iterable, Sequence

import numpy as np


class RingBuffer:
    """Fixed-capacity ring of rows with named columns. Oldest rows are overwritten when full."""

    def __init__(self, columns: Sequence[str], capacity: int):
        if capacity <= 0:
            raise ValueError(f"ring buffer capacity: got {capacity!r}, expected a positive integer")
        if len(set(columns)) != len(columns):
            dup = sorted({c for c in columns if list(columns).count(c) > 1})
            raise ValueError(f"ring buffer columns: duplicate names {dup}")
        self.columns = tuple(columns)
        self.index = {name: i for i, name in enumerate(self.columns)}
        self.capacity = int(capacity)
        self._buf = np.zeros((self.capacity, len(self.columns)), dtype=np.float64)
        self._next = 0      # slot the next row goes into
        self.count = 0      # rows ever pushed (so wrapped = count > capacity)

    def push(self, row) -> None:
        """Store one row (any sequence of len(columns) floats)."""
        self._buf[self._next] = row
        self._next += 1
        if self._next == self.capacity:
            self._next = 0
        self.count += 1

    @property
    def size(self) -> int:
        return min(self.count, self.capacity)

    @property
    def dropped(self) -> int:
        """Rows overwritten because the ring wrapped."""
        return max(0, self.count - self.capacity)

    def rows(self) -> np.ndarray:
        """A copy of the stored rows, oldest first."""
        if self.count <= self.capacity:
            return self._buf[: self.count].copy()
        return np.concatenate((self._buf[self._next :], self._buf[: self._next]))

    def column(self, name: str) -> np.ndarray:
        return self.rows()[:, self.index[name]]

    def last(self) -> dict[str, float]:
        if self.count == 0:
            return {}
        i = (self._next - 1) % self.capacity
        return {name: float(self._buf[i, j]) for j, name in enumerate(self.columns)}

    def clear(self) -> None:
        self._next = 0
        self.count = 0


def write_csv(path, columns: Sequence[str], rows: Iterable[Sequence[float]]) -> None:
    """Write a per-cycle signal file: a header of unit-carrying column names, one row per cycle."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_fmt(v) for v in r])


def _fmt(v: float) -> str:
    v = float(v)
    if math.isnan(v) or math.isinf(v):
        return repr(v)
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return f"{v:.10g}"


def read_csv(path) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a per-cycle file written by :func:`write_csv` (or any CSV with a header of numeric columns)."""
    with open(path, newline="") as fh:
        text = fh.read()
    reader = csv.reader(io.StringIO(text))
    header = tuple(h.strip() for h in next(reader))
    data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    return header, data
