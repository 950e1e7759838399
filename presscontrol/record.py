"""Per-cycle signal recording: a preallocated ring buffer of named, unit-carrying columns.

The same column names appear in the ring buffer, the recorded CSV, the plots and ``pressctl status``
(ARCHITECTURE rule 5). A column name ends in its unit: ``x1_m``, ``x2_est_mps``, ``p1_pa``, ``u_v``, ``t_s``,
``compute_us``; flags and counters end in nothing unit-like and are documented where they are produced.

In the 1 kHz path a row is written in place: :meth:`RingBuffer.begin` gives the byte offset of the slot the
next row goes into in :attr:`RingBuffer.data` (the rows as bytes), the writer packs the whole row there with
one precompiled ``struct.pack_into`` (:attr:`RingBuffer.row_struct`, ``<`` + one ``d`` per column), then
:meth:`RingBuffer.commit` publishes it. :meth:`RingBuffer.push` (any sequence of floats) does the same three
steps with a numpy row store, for callers off the hot path. Nothing is allocated per row.

Shared rings (another process reads while the RT process writes)
    ``RingBuffer(columns, capacity, buffer=buf)`` lays the ring out in an external writable buffer (a
    ``multiprocessing.shared_memory.SharedMemory(...).buf``, an mmap, a numpy array) of at least
    :func:`shared_nbytes` bytes: a header of ``HEADER_WORDS`` int64 words (magic, layout version, number of
    columns, capacity, write index = the slot the next row goes into, count = rows ever pushed, begun = rows
    whose store has begun) followed by
    ``capacity`` rows of float64, row-major. The column NAMES are not in the buffer: the writer hands them to
    the reader once (pressd: in the RT child's HELLO message).

    Consistency (a seqlock on two counters, read twice and compare; no lock): for generation g (the g-th row
    ever pushed, 0-based) the writer stores ``begun = g + 1``, then the whole row into slot ``g % capacity``,
    then the write index and ``count = g + 1``. The writer never blocks, waits or allocates; a reader never
    writes. :meth:`SharedRingView.snapshot` reads ``count`` (c1), copies the rows it wants (generations below
    c1, all complete), then reads ``begun`` (b2): every generation the writer started meanwhile (< b2)
    overwrote generation ``g - capacity``, so copied rows with ``k < b2 - capacity`` may be torn and are
    dropped. The result is a contiguous run of whole rows, oldest first, with its first generation number
    (with no writer running, all of the ring). This relies on 8-byte aligned stores being single-copy atomic
    and on stores becoming visible in program order (x86-64 TSO, which the press PC is; the interpreter does
    not reorder them); on a weakly ordered CPU keep a margin of rows (``guard_rows``).
"""

from __future__ import annotations

import csv
import io
import math
import struct
from typing import Iterable, Sequence

import numpy as np


class RingBuffer:
    """Fixed-capacity ring of rows with named columns. Oldest rows are overwritten when full."""

    def __init__(self, columns: Sequence[str], capacity: int, buffer=None):
        if capacity <= 0:
            raise ValueError(f"ring buffer capacity: got {capacity!r}, expected a positive integer")
        if len(set(columns)) != len(columns):
            dup = sorted({c for c in columns if list(columns).count(c) > 1})
            raise ValueError(f"ring buffer columns: duplicate names {dup}")
        self.columns = tuple(columns)
        self.index = {name: i for i, name in enumerate(self.columns)}
        self.capacity = int(capacity)
        #: one row as packed bytes: ``row_struct.pack_into(data, begin(), *row)``
        self.row_struct = struct.Struct("<" + "d" * len(self.columns))
        self.row_nbytes = self.row_struct.size
        self._hdr = None
        self._hw = None
        if buffer is None:
            self._buf = np.zeros((self.capacity, len(self.columns)), dtype=np.float64)
        else:
            self._hdr, self._buf = _layout(buffer, len(self.columns), self.capacity, writable=True)
            self._hdr[:] = 0
            self._buf[:] = 0.0
            self._hdr[_H_MAGIC] = SHARED_MAGIC
            self._hdr[_H_VERSION] = SHARED_VERSION
            self._hdr[_H_NCOLS] = len(self.columns)
            self._hdr[_H_CAPACITY] = self.capacity
            self._hw = memoryview(self._hdr)  # int64 stores through a memoryview: half numpy's cost
            self.begin = self._begin_shared  # the same calls, plus the header stores
            self.commit = self._commit_shared
        self._rows_mv = memoryview(self._buf)
        #: the rows as writable bytes, row-major (slot k at byte k * row_nbytes)
        self.data = self._rows_mv.cast("B")
        self._next = 0      # slot the next row goes into
        self.count = 0      # rows ever pushed (so wrapped = count > capacity)

    # ---- the writer's side (hot path): begin() -> pack the row at that byte offset of data -> commit()
    def begin(self) -> int:
        """Byte offset in :attr:`data` of the slot the next row goes into."""
        return self._next * self.row_nbytes

    def commit(self) -> None:
        """Publish the row written at :meth:`begin`'s offset (advance the write index and the count)."""
        n = self._next + 1
        self._next = 0 if n == self.capacity else n
        self.count += 1

    def _begin_shared(self) -> int:
        """begin() of a shared ring: stores ``begun`` = count + 1 before the row (the module docstring)."""
        self._hw[_H_BEGUN] = self.count + 1
        return self._next * self.row_nbytes

    def _commit_shared(self) -> None:
        """commit() of a shared ring: the write index, then the count (the module docstring)."""
        n = self._next + 1
        if n == self.capacity:
            n = 0
        c = self.count + 1
        self._next = n
        self.count = c
        h = self._hw
        h[_H_NEXT] = n
        h[_H_COUNT] = c

    def push(self, row) -> None:
        """Store one row (any sequence of len(columns) floats)."""
        self.begin()
        self._buf[self._next] = row
        self.commit()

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
        if self._hdr is not None:
            self._hdr[_H_NEXT] = 0
            self._hdr[_H_COUNT] = 0
            self._hdr[_H_BEGUN] = 0

    def release(self) -> None:
        """Drop the references into an external buffer (so its owner can close it); the ring is unusable
        afterwards."""
        self.__dict__.pop("begin", None)
        self.__dict__.pop("commit", None)
        for mv in (self.__dict__.get("data"), self.__dict__.get("_rows_mv"), self.__dict__.get("_hw")):
            if mv is not None:
                mv.release()
        self.data = self._rows_mv = self._hw = None
        self._hdr = None
        self._buf = None


# ---------------------------------------------------------------------------------------------- shared rings
SHARED_MAGIC = 0x474E4952_53455250  # b"PRESRING" little-endian
SHARED_VERSION = 1
HEADER_WORDS = 8
_H_MAGIC, _H_VERSION, _H_NCOLS, _H_CAPACITY, _H_NEXT, _H_COUNT, _H_BEGUN = range(7)


def shared_nbytes(ncolumns: int, capacity: int) -> int:
    """Bytes a shared ring of ``capacity`` rows of ``ncolumns`` float64 needs (header included)."""
    return 8 * (HEADER_WORDS + int(ncolumns) * int(capacity))


def _layout(buffer, ncols: int, capacity: int, writable: bool):
    raw = np.frombuffer(buffer, dtype=np.uint8)
    need = shared_nbytes(ncols, capacity)
    if raw.size < need:
        raise ValueError(f"ring buffer: the external buffer has {raw.size} bytes, {ncols} columns x {capacity} rows need {need}")
    if writable and not raw.flags.writeable:
        raise ValueError("ring buffer: the external buffer is read-only")
    hdr = raw[: 8 * HEADER_WORDS].view(np.int64)
    data = raw[8 * HEADER_WORDS : need].view(np.float64).reshape(capacity, ncols)
    return hdr, data


class SharedRingView(RingBuffer):
    """A reader's view of a ring another process writes into (see the module docstring). Never writes.

    ``count``/``size``/``last()``/``rows()`` read the live buffer (not consistent while the writer runs);
    :meth:`snapshot` is the consistent read."""

    def __init__(self, columns: Sequence[str], buffer, guard_rows: int = 0):  # noqa: D107 - no super().__init__
        columns = tuple(columns)
        raw = np.frombuffer(buffer, dtype=np.uint8)
        if raw.size < 8 * HEADER_WORDS:
            raise ValueError(f"shared ring: buffer of {raw.size} bytes has no header")
        hdr = raw[: 8 * HEADER_WORDS].view(np.int64)
        if int(hdr[_H_MAGIC]) != SHARED_MAGIC or int(hdr[_H_VERSION]) != SHARED_VERSION:
            raise ValueError("shared ring: not a presscontrol ring (magic/version differ)")
        if int(hdr[_H_NCOLS]) != len(columns):
            raise ValueError(f"shared ring: the buffer has {int(hdr[_H_NCOLS])} columns, {len(columns)} names were given")
        self.columns = columns
        self.index = {name: i for i, name in enumerate(columns)}
        self.capacity = int(hdr[_H_CAPACITY])
        self._hdr, self._buf = _layout(buffer, len(columns), self.capacity, writable=False)
        self.guard_rows = int(guard_rows)

    def push(self, row) -> None:  # pragma: no cover - a view
        raise TypeError("SharedRingView is read-only")

    def begin(self) -> int:  # pragma: no cover - a view
        raise TypeError("SharedRingView is read-only")

    commit = begin

    def release(self) -> None:
        self._hdr = None
        self._buf = None

    def clear(self) -> None:  # pragma: no cover - a view
        raise TypeError("SharedRingView is read-only")

    @property
    def count(self) -> int:
        return int(self._hdr[_H_COUNT])

    @property
    def _next(self) -> int:
        return int(self._hdr[_H_NEXT])

    def snapshot(self, last: int | None = None) -> tuple[int, np.ndarray]:
        """(generation of the first row, a copy of whole rows oldest first): at most ``last`` of the newest
        rows (default all the ring holds). Lock-free; rows the writer may have touched during the copy are
        dropped, so fewer may come back when the writer laps the copy."""
        cap = self.capacity
        hdr = self._hdr
        c1 = int(hdr[_H_COUNT])
        n = min(c1, cap) if last is None else max(0, min(int(last), c1, cap))
        lo = c1 - n
        s0 = lo % cap
        if s0 + n <= cap:
            rows = self._buf[s0 : s0 + n].copy()
        else:
            rows = np.concatenate((self._buf[s0:], self._buf[: s0 + n - cap]))
        b2 = int(hdr[_H_BEGUN])
        safe = b2 - cap + self.guard_rows
        if lo < safe:
            k = min(n, safe - lo)
            rows = rows[k:]
            lo += k
        return lo, rows

    def newest(self, name: str) -> float:
        """The newest row's value of one column (NaN when empty). A single read, not a snapshot."""
        c = self.count
        if c == 0:
            return math.nan
        return float(self._buf[(c - 1) % self.capacity, self.index[name]])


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


#: columns that only files of an older ``pressctl sim`` have (before one name got one meaning, issue 8): there
#: ``x1_m``, ``x2_mps``, ``p1_pa``, ``p2_pa`` were the simulator's TRUTH and these the measurement. Today the
#: measurement is ``x1_m``, ``p1_pa``, ``p2_pa`` everywhere and the truth ``x1_true_m``, ``x2_true_mps``,
#: ``p1_true_pa``, ``p2_true_pa``.
LEGACY_COLUMNS = {"x1_meas_m": "x1_m", "p1_meas_pa": "p1_pa", "p2_meas_pa": "p2_pa"}


def legacy_problem(header) -> str | None:
    """None, or what is wrong with a per-cycle file whose ``header`` is of an older ``pressctl sim`` (its
    ``x1_m`` is the truth, not the measurement: read as today's columns it would mislead, so it is refused)."""
    old = [c for c in LEGACY_COLUMNS if c in header]
    if not old:
        return None
    return (f"a per-cycle file of this version: column {old[0]} is from an older pressctl sim, whose x1_m/p1_pa/p2_pa "
            f"are the simulator's truth (now x1_true_m/p1_true_pa/p2_true_pa; {old[0]} is now {LEGACY_COLUMNS[old[0]]}): "
            "re-run pressctl sim")


def read_csv(path) -> tuple[tuple[str, ...], np.ndarray]:
    """Read a per-cycle file written by :func:`write_csv` (or any CSV with a header of numeric columns)."""
    with open(path, newline="") as fh:
        text = fh.read()
    reader = csv.reader(io.StringIO(text))
    header = tuple(h.strip() for h in next(reader))
    data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    return header, data
