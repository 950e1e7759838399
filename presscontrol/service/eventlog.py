"""The persistent event/fault log: JSON lines with wall-clock and monotonic timestamps, appended and
flushed per event (``events.jsonl`` in the record directory). Supervisor process only."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path


#: the event log rotates by size: events.jsonl -> events.jsonl.1 -> ... -> events.jsonl.<KEEP> (dropped)
MAX_BYTES = 16 * 1024 * 1024
KEEP = 5


class EventLog:
    def __init__(self, directory: str | os.PathLike | None, name: str = "events.jsonl",
                 max_bytes: int = MAX_BYTES, keep: int = KEEP):
        self.path = None
        self._f = None
        self.max_bytes = int(max_bytes)
        self.keep = int(keep)
        if directory:
            d = Path(directory)
            d.mkdir(parents=True, exist_ok=True)
            self.path = d / name
            self._f = open(self.path, "a", buffering=1, encoding="utf-8")

    def _rotate(self) -> None:
        """Past max_bytes: events.jsonl.N-1 -> .N for N = keep..2 (the old .keep goes), events.jsonl -> .1,
        and a new, empty events.jsonl."""
        self._f.close()
        name = self.path.name
        for i in range(self.keep, 1, -1):
            try:
                os.replace(self.path.with_name(f"{name}.{i - 1}"), self.path.with_name(f"{name}.{i}"))
            except FileNotFoundError:
                pass
        os.replace(self.path, self.path.with_name(f"{name}.1"))
        self._f = open(self.path, "a", buffering=1, encoding="utf-8")

    def write(self, event: str, **fields) -> dict:
        rec = {"ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime()) + f".{int(time.time() * 1000) % 1000:03d}Z",
               "mono_s": round(time.monotonic(), 6), "event": event}
        rec.update(fields)
        if self._f is not None:
            try:
                self._f.write(json.dumps(rec, default=str) + "\n")
                self._f.flush()
                if self.max_bytes and self._f.tell() >= self.max_bytes:
                    self._rotate()
            except OSError:
                pass
        return rec

    def close(self) -> None:
        if self._f is not None:
            try:
                os.fsync(self._f.fileno())
            except OSError:
                pass
            self._f.close()
            self._f = None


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
