"""The persistent event/fault log: JSON lines with wall-clock and monotonic timestamps, appended and
flushed per event (``events.jsonl`` in the record directory). Supervisor process only.

Bounded on disk: when the next line would take the file beyond ``max_bytes`` it is rotated
(``events.jsonl`` -> ``events.jsonl.1`` -> ... -> ``events.jsonl.<keep>``, the oldest dropped), so no
client, however many requests it sends, can fill the disk through it. Opened with ``O_NOFOLLOW``: a planted
symbolic link is refused, never written through. A failed write (a full disk, an I/O error) is counted
(``failures``, ``last_error``), never raised: the daemon keeps running the axis. The record is not lost: it
waits in a bounded backlog (``backlog``, oldest first, with its original timestamps) that is written, in
order, before the next record and on every :meth:`retry` (the supervisor calls it once a second). A backlog
over ``backlog_max`` records drops its oldest record that is not a fault record (``PRIORITY_EVENTS``) first,
and counts what it dropped (``dropped``).
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from pathlib import Path

_FLAGS = os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC

#: records kept (and dropped last) when the log cannot be written: what a maintenance engineer needs afterwards
PRIORITY_EVENTS = frozenset({"fault_latched", "faults_cleared", "rt_died", "rt_exited", "exit", "crash", "start"})


class EventLog:
    def __init__(self, directory: str | os.PathLike | None, name: str = "events.jsonl",
                 max_bytes: int = 16 << 20, keep: int = 4, backlog_max: int = 1000):
        """OSError if the directory cannot be made or the log opened (pressd: a start-up error, exit 2)."""
        self.path = None
        self._fd = -1
        self._size = 0
        self.max_bytes = int(max_bytes)
        self.keep = int(keep)
        self.failures = 0
        self.last_error = ""
        self.rotations = 0
        self.backlog: deque[tuple[str, bytes]] = deque()  # (event, encoded line) not yet written, oldest first
        self.backlog_max = int(backlog_max)
        self.dropped = 0
        if directory:
            d = Path(directory)
            d.mkdir(parents=True, exist_ok=True)
            self.path = d / name
            self._open()

    def _open(self) -> None:
        self._fd = os.open(self.path, _FLAGS, 0o640)
        self._size = os.fstat(self._fd).st_size

    def reopen(self) -> None:
        """Close and open again (SIGHUP: after an outside log rotation)."""
        if self.path is None:
            return
        self._close_fd()
        try:
            self._open()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.failures += 1
        self.last_error = f"{type(exc).__name__}: {exc}"

    def _rotate(self) -> None:
        self._close_fd()
        base = str(self.path)
        for i in range(self.keep - 1, 0, -1):
            try:
                os.replace(f"{base}.{i}", f"{base}.{i + 1}")
            except FileNotFoundError:
                pass
        os.replace(base, base + ".1")
        self.rotations += 1
        self._open()

    def write(self, event: str, **fields) -> dict:
        rec = {"ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + f".{int(time.time() * 1000) % 1000:03d}Z",
               "mono_s": round(time.monotonic(), 6), "event": event}
        rec.update(fields)
        if self.path is not None:
            self.backlog.append((event, (json.dumps(rec, default=str) + "\n").encode()))
            self._drain()
            self._bound()
        return rec

    def retry(self) -> int:
        """Write what waits in the backlog (in order); the number of records still waiting."""
        if self.path is not None and self.backlog:
            self._drain()
        return len(self.backlog)

    def _drain(self) -> None:
        while self.backlog:
            event, data = self.backlog[0]
            try:
                if self._fd < 0:
                    self._open()
                if self._size and self._size + len(data) > self.max_bytes:
                    self._rotate()
                n = os.write(self._fd, data)
            except OSError as exc:
                self._fail(exc)
                return
            self._size += n
            if n < len(data):  # a short write (the disk filled up inside the line): the rest waits
                self.backlog[0] = (event, data[n:])
                self._fail(OSError(28, "short write (disk full?)"))
                return
            self.backlog.popleft()

    def _bound(self) -> None:
        while len(self.backlog) > self.backlog_max:
            for i, (event, _) in enumerate(self.backlog):
                if event not in PRIORITY_EVENTS and i > 0:  # never the head: it may be a partly written line
                    del self.backlog[i]
                    break
            else:
                del self.backlog[1 if len(self.backlog) > 1 else 0]
            self.dropped += 1

    def _close_fd(self) -> None:
        if self._fd >= 0:
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._fd = -1

    def close(self) -> None:
        if self._fd >= 0:
            try:
                os.fsync(self._fd)
            except OSError:
                pass
        self._close_fd()


def read_events(path) -> list[dict]:
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if line:
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
    return out
