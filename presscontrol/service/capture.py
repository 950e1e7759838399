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
* On demand (``capture`` request, ``pressctl capture``): the last ``seconds`` to ``<record dir>/<out>`` (a
  new file name there) or to ``<record dir>/capture-<UTC time>-ondemand.csv``. Captures go into the record
  directory only, never replace a file and never follow a link (:func:`write_rows`).

Files have the columns of ``pressctl run``'s file (the loop's columns, same names and units, same number
format); ``t_s`` is the RT child's loop time (s since its loop started). The writing runs in one worker
thread of the supervisor (not the RT process): a 30 s file takes seconds to format and must not hold up the
operator socket or the watchdog. At most ``capture_keep`` captures (``*.csv``, named or not) stay in the
record directory (the oldest are removed after each write).
"""

from __future__ import annotations

import mmap
import os
import re
import secrets
import stat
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


NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+\-]{0,199}\.csv")
RESERVED = ("events.jsonl",)


def check_request(fields: dict, ring: RingReader | None, record_dir, default_s: float = 10.0,
                  min_s: float = 1e-3) -> tuple[float, Path]:
    """(seconds, path) of a valid capture request; CaptureError naming the field and value otherwise.

    ``out`` is a NEW file in the record directory: a bare name (``before-change.csv``) or its absolute path
    there. Names are letters, digits, ``. _ + -``, end in ``.csv`` and start with a letter or digit (no
    hidden files, no ``..``); an existing name is refused (a capture never overwrites anything)."""
    from presscontrol.service.protocol import show

    if ring is None:
        raise CaptureError("field 'cmd': capture is not available (the RT child has no shared ring yet)")
    cap_s = ring.capacity_s
    seconds = fields.get("seconds", min(default_s, cap_s))
    if not seconds > 0.0:
        raise CaptureError(f"field 'seconds': {seconds:g} s must be > 0")
    if seconds < min_s:
        raise CaptureError(f"field 'seconds': {seconds:g} s is shorter than one cycle ({min_s:g} s)")
    if seconds > cap_s + 1e-9:
        raise CaptureError(f"field 'seconds': {seconds:g} s is longer than the capture ring ({cap_s:g} s, capture_ring_s)")
    if not record_dir:
        raise CaptureError("field 'out': pressd has no --record-dir to write captures to")
    out = fields.get("out")
    rec = Path(os.path.realpath(record_dir))
    if out is None:
        return seconds, rec / capture_name(time.time(), "ondemand")
    if not out or "\0" in out:
        raise CaptureError(f"field 'out': {show(out)} is not a file name")
    if "/" in out:
        p = Path(out)
        if not p.is_absolute():
            raise CaptureError(f"field 'out': {show(out)} is not an absolute path (pressd's working directory is not yours)")
        if os.path.realpath(p.parent) != str(rec):
            raise CaptureError(f"field 'out': {show(out)} is outside the record directory {str(rec)!r} "
                               "(captures are written there only)")
        name = p.name
    else:
        name = out
    if not NAME_RE.fullmatch(name) or name in RESERVED:
        raise CaptureError(f"field 'out': {show(name)} is not a capture file name (letters, digits, '._+-', "
                           "starting with a letter or digit, ending in .csv)")
    if os.path.lexists(rec / name):
        raise CaptureError(f"field 'out': {show(name)} already exists in {str(rec)!r} (a capture never overwrites a file)")
    return seconds, rec / name


def write_rows(path: Path, columns, rows: np.ndarray) -> None:
    """Write a capture as a NEW file: a hidden ``.part`` file of a fresh random name created with
    O_EXCL|O_NOFOLLOW (a planted file or link is never opened), synced, then hard-linked to its name (which
    fails if the name exists: nothing is replaced, no link is followed) and the ``.part`` removed.
    FileExistsError if ``path`` exists; the ``.part`` file is removed on every failure."""
    path = Path(path)
    dfd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        tmp = f".{path.name}.{os.getpid()}.{secrets.token_hex(6)}.part"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o640, dir_fd=dfd)
        try:
            write_csv(fd, columns, rows)  # (open() takes the descriptor and closes it)
            fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=dfd)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.link(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd, follow_symlinks=False)
        finally:
            try:
                os.unlink(tmp, dir_fd=dfd)
            except OSError:
                pass
    finally:
        os.close(dfd)


def prune(record_dir, keep: int) -> list[str]:
    """Remove the oldest captures (regular ``*.csv`` files of the record directory, named by pressd or by
    ``out``) beyond ``keep``; links and other files are left alone."""
    if not record_dir:
        return []
    files = []
    for f in Path(record_dir).glob("*.csv"):
        try:
            st = f.lstat()
        except OSError:
            continue
        if stat.S_ISREG(st.st_mode) and NAME_RE.fullmatch(f.name):
            files.append((st.st_mtime_ns, f.name, f))
    files.sort()
    gone = []
    for _, _, f in files[: max(0, len(files) - int(keep))]:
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
