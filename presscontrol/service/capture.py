"""Per-cycle captures in the supervisor: the RT child's shared-memory ring, read without disturbing it.

The RT child records every cycle into a :class:`~presscontrol.record.RingBuffer` laid out in a POSIX
shared-memory segment (``capture_ring_s`` seconds) and names it, with its columns, once in its HELLO. The
supervisor maps the segment READ-ONLY (it cannot disturb the loop's ring) and takes lock-free snapshots
(:meth:`~presscontrol.record.SharedRingView.snapshot`), so the RT process never waits for it.

* Fault capture: on every newly latched fault the supervisor waits until the ring holds ``capture_post_s``
  after it (the post-trigger delay; at most ``capture_post_s`` + ``stall_timeout_s`` + 1 s, or until the RT
  child is gone), finds the latch cycle (the newest row where the new fault bits go 0 -> 1 in ``fault_bits``)
  and writes the rows from ``capture_pre_s`` before it to ``capture_post_s`` after it to
  ``<record dir>/capture-<UTC time>-<FAULT+FAULT>.csv``.
* On demand (``capture`` request, ``pressctl capture``): the last ``seconds`` to ``out`` or to
  ``<record dir>/capture-<UTC time>-ondemand.csv``.

Files have the columns of ``pressctl run``'s file (the loop's columns, same names and units, same number
format); ``t_s`` is the RT child's loop time (s since its loop started). The writing runs in one worker
thread of the supervisor (not the RT process): a 30 s file takes seconds to format and must not hold up the
operator socket or the watchdog. At most ``capture_keep`` ``capture-*.csv`` files stay in the record
directory (the oldest are removed after each write); files written to an explicit ``out`` are not counted.
"""

from __future__ import annotations

import mmap
import os
import re
import time
from pathlib import Path

import numpy as np

from presscontrol.record import SharedRingView, write_csv

SHM_DIR = "/dev/shm"


class CaptureError(ValueError):
    """A capture request that cannot be served (the message names the field and the value)."""


class RingReader:
    """The supervisor's read-only mapping of the RT child's ring (by name, from HELLO)."""

    def __init__(self, name: str, columns, rate_hz: float):
        if not re.fullmatch(r"[A-Za-z0-9_.\-]+", name or ""):
            raise ValueError(f"shared ring: bad segment name {name!r}")
        self.name = name
        self.path = os.path.join(SHM_DIR, name)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            self._mm = mmap.mmap(fd, os.fstat(fd).st_size, mmap.MAP_SHARED, mmap.PROT_READ)
        finally:
            os.close(fd)
        self.view = SharedRingView(columns, self._mm)
        self.columns = self.view.columns
        self.rate_hz = float(rate_hz)
        self.i_t = self.view.index["t_s"]
        self.i_fb = self.view.index["fault_bits"]

    @property
    def capacity_s(self) -> float:
        return self.view.capacity / self.rate_hz

    def newest_t_s(self) -> float:
        return self.view.newest("t_s")

    def last_seconds(self, seconds: float) -> np.ndarray:
        n = int(round(seconds * self.rate_hz)) + 1  # N s at 1 kHz: N*1000 intervals, both ends included
        return self.view.snapshot(last=n)[1]

    def around_fault(self, new_bits: int, pre_s: float, post_s: float) -> tuple[float | None, np.ndarray]:
        """(loop time of the latch, rows from pre_s before it to post_s after it)."""
        _, rows = self.view.snapshot()
        if rows.shape[0] == 0:
            return None, rows
        fb = rows[:, self.i_fb].astype(np.int64) & int(new_bits)
        on = np.flatnonzero(fb != 0)
        if on.size == 0:
            return None, rows[:0]
        prev = np.concatenate(([0], fb[:-1]))
        rises = np.flatnonzero((fb != 0) & (prev == 0))
        i = int(rises[-1]) if rises.size else int(on[0])
        t = rows[:, self.i_t]
        t_trig = float(t[i])
        eps = 0.25 / self.rate_hz
        # cover the whole window even across skipped slots (an overrun leaves a gap in t_s): from the last row
        # at or before t_trig - pre_s to the first row at or after t_trig + post_s, where the ring has them
        lo = max(int(np.searchsorted(t, t_trig - pre_s + eps, side="right")) - 1, 0)
        hi = min(int(np.searchsorted(t, t_trig + post_s - eps, side="left")) + 1, t.shape[0])
        return t_trig, rows[lo:hi]

    def close(self) -> None:
        self.view.release()
        try:
            self._mm.close()
        except (BufferError, ValueError):  # a snapshot still referencing it: freed with the process
            pass

    def unlink(self) -> None:
        """Remove the segment's name (only once the RT child is gone: it normally does this itself)."""
        try:
            os.unlink(self.path)
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale(shm_dir: str = SHM_DIR) -> list[str]:
    """Unlink ``pressd-<supervisor pid>-<rt pid>`` segments whose two processes are both gone (a daemon
    killed outright as a whole, e.g. SIGKILL to its control group). Called when the supervisor starts."""
    gone = []
    try:
        names = os.listdir(shm_dir)
    except OSError:
        return gone
    for n in names:
        m = re.fullmatch(r"pressd-(\d+)-(\d+)", n)
        if m and not _alive(int(m.group(1))) and not _alive(int(m.group(2))):
            try:
                os.unlink(os.path.join(shm_dir, n))
                gone.append(n)
            except OSError:
                pass
    return gone


def stamp(wall_s: float | None = None) -> str:
    w = time.time() if wall_s is None else wall_s
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime(w)) + f".{int(w * 1000) % 1000:03d}Z"


def capture_name(wall_s: float, what: str) -> str:
    what = re.sub(r"[^A-Za-z0-9_+\-]+", "_", what)[:120]
    return f"capture-{stamp(wall_s)}-{what}.csv"


def check_request(fields: dict, ring: RingReader | None, record_dir, default_s: float = 10.0) -> tuple[float, Path]:
    """(seconds, path) of a valid capture request; CaptureError naming the field and value otherwise."""
    if ring is None:
        raise CaptureError("field 'cmd': capture is not available (the RT child has no shared ring yet)")
    cap_s = ring.capacity_s
    seconds = fields.get("seconds", min(default_s, cap_s))
    if not seconds > 0.0:
        raise CaptureError(f"field 'seconds': {seconds:g} s must be > 0")
    if seconds > cap_s + 1e-9:
        raise CaptureError(f"field 'seconds': {seconds:g} s is longer than the capture ring ({cap_s:g} s, capture_ring_s)")
    out = fields.get("out")
    if out is None:
        if not record_dir:
            raise CaptureError("field 'out': missing, and pressd has no --record-dir to write captures to")
        return seconds, Path(record_dir) / capture_name(time.time(), "ondemand")
    if not out or "\0" in out:
        raise CaptureError(f"field 'out': {out!r} is not a file path")
    p = Path(out)
    if not p.is_absolute():
        raise CaptureError(f"field 'out': {out!r} is not an absolute path (pressd's working directory is not yours)")
    if p.is_dir():
        raise CaptureError(f"field 'out': {out!r} is a directory")
    if not p.parent.is_dir():
        raise CaptureError(f"field 'out': {out!r}: the directory {str(p.parent)!r} does not exist")
    if not os.access(p.parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise CaptureError(f"field 'out': {out!r} is not writable by pressd")
    return seconds, p


def write_rows(path: Path, columns, rows: np.ndarray) -> None:
    tmp = path.with_name("." + path.name + ".part")
    write_csv(tmp, columns, rows)
    os.replace(tmp, path)


def prune(record_dir, keep: int) -> list[str]:
    """Remove the oldest ``capture-*.csv`` beyond ``keep`` (names sort by their UTC time)."""
    if not record_dir:
        return []
    files = sorted(Path(record_dir).glob("capture-*.csv"))
    gone = []
    for f in files[: max(0, len(files) - int(keep))]:
        try:
            f.unlink()
            gone.append(str(f))
        except OSError:
            pass
    return gone


def summary(rows: np.ndarray, ring: RingReader) -> dict:
    if rows.shape[0] == 0:
        return {"rows": 0}
    t = rows[:, ring.i_t]
    return {"rows": int(rows.shape[0]), "t_from_s": round(float(t[0]), 6), "t_to_s": round(float(t[-1]), 6),
            "span_s": round(float(t[-1] - t[0]), 6)}
