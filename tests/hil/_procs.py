"""Helpers for the two-process HIL tests: start ``pressctl`` commands, read their status and per-cycle files.

Only the standard library and numpy: the tests drive ``pressctl plant`` / ``pressctl run`` / ``pressctl sim``
as separate OS processes (through the ``start_process`` fixture of ``conftest.py``) and judge them from what
they write: the plant's status file, the controller's per-cycle CSV and the JSON summaries on stdout.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import struct
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

HIL_DIR = Path(__file__).resolve().parent
REPO_ROOT = HIL_DIR.parent.parent
CONFIG = REPO_ROOT / "config" / "press.yaml"
SCENARIOS = REPO_ROOT / "config" / "scenarios"
PRESSCTL = "presscontrol.cli"   # python -m presscontrol.cli == the pressctl console script


def scenario(name: str) -> Path:
    path = SCENARIOS / name
    if not path.exists():
        pytest.fail(f"scenario {path} does not exist (have: {sorted(p.name for p in SCENARIOS.glob('*.yaml'))})",
                    pytrace=False)
    return path


# Lock-step means the controller waits for the plant's answer. The shipped loop.bus_timeout_s (2 ms) is right for
# the press; in the UML guest a host stall of 5-100 ms (both processes frozen together) makes a bus-paced cycle
# time out, run on the old sample and latch FEEDBACK_LOST after 3 such cycles. The tests' lock-step config
# waits up to 0.5 s instead (a dead plant still latches FEEDBACK_LOST, after 3 x 0.5 s).
LOCKSTEP_BUS_TIMEOUT_S = 0.5
# Likewise a guest stall of >= 100 ms (the shipped loop.overrun_fault_slots at 1 kHz) latched LOOP_OVERRUN in the
# middle of the closed-loop run and after pressd's enable under load (CI: 7 other test runs on 2 cores), though a
# lock-step press waits through it. The loop's overrun policy is test_fault_matrix_hil's storm case (its own
# setting) and tests/sim; with the tests' lock-step configs only a stall of 1 s latches.
LOCKSTEP_OVERRUN_FAULT_SLOTS = 1000


def lockstep_config(tmp_path: Path, bus_timeout_s: float = LOCKSTEP_BUS_TIMEOUT_S) -> Path:
    """config/press.yaml with ``loop.bus_timeout_s`` and ``loop.overrun_fault_slots`` raised (and its frame map
    path made absolute)."""
    return loop_config(tmp_path, "press-lockstep.yaml", bus_timeout_s=bus_timeout_s,
                       overrun_fault_slots=LOCKSTEP_OVERRUN_FAULT_SLOTS)


def loop_config(tmp_path: Path, name: str, **loop) -> Path:
    """config/press.yaml with the given ``loop:`` settings changed (and its frame map path made absolute)."""
    import yaml

    doc = yaml.safe_load(CONFIG.read_text())
    doc["frame_map"] = str((CONFIG.parent / doc["frame_map"]).resolve())
    doc.setdefault("loop", {}).update(loop)
    path = Path(tmp_path) / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# ------------------------------------------------------------------------------------------------ files
def read_json(path: Path) -> dict | None:
    """The JSON object in ``path``, or None if it does not exist (yet) or is half written."""
    try:
        text = Path(path).read_text()
    except (FileNotFoundError, OSError):
        return None
    try:
        obj = json.loads(text)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def last_json_object(text: str) -> dict | None:
    """The last top-level JSON object printed on a stdout (``--json`` output; other lines may precede it)."""
    text = text.strip()
    if not text:
        return None
    try:
        obj = json.loads(text)
        return obj if isinstance(obj, dict) else None
    except ValueError:
        pass
    dec = json.JSONDecoder()
    found = None
    i = 0
    while (i := text.find("{", i)) != -1:
        try:
            obj, end = dec.raw_decode(text, i)
        except ValueError:
            i += 1
            continue
        if isinstance(obj, dict):
            found = obj
        i = end
    return found


def load_cycles(path: Path) -> dict[str, np.ndarray]:
    """A per-cycle CSV (header of unit-carrying names) as {column: float array}. Non-numeric cells become NaN."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = [h.strip() for h in next(reader)]
        rows = []
        for r in reader:
            if not r:
                continue
            vals = []
            for cell in r:
                try:
                    vals.append(float(cell))
                except ValueError:
                    vals.append(math.nan)
            rows.append(vals)
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def need(cols: dict[str, np.ndarray], name: str, where: str) -> np.ndarray:
    if name not in cols:
        pytest.fail(f"{where}: no column {name!r}; columns are {sorted(cols)}", pytrace=False)
    return cols[name]


def dig(obj: Any, *path: str, default: Any = None) -> Any:
    """obj[path[0]][path[1]]... or default."""
    for key in path:
        if not isinstance(obj, dict) or key not in obj:
            return default
        obj = obj[key]
    return obj


# ------------------------------------------------------------------------------------------------ waiting
def wait_until(pred: Callable[[], Any], timeout: float, what: str, procs=(), poll: float = 0.02,
               monitor: "BusMonitor | None" = None) -> Any:
    """Poll ``pred`` until it returns something truthy; fail with ``what`` and the processes' output on timeout
    or when one of ``procs`` (HilProcess) exits first. Sleep-paced: UML is uniprocessor. A ``monitor`` is
    drained at every poll."""
    deadline = time.monotonic() + timeout
    while True:
        if monitor is not None:
            monitor.drain()
        value = pred()
        if value:
            return value
        for p in procs:
            if p.proc.poll() is not None:
                value = pred()
                if value:
                    return value
                pytest.fail(f"{p.name} exited while waiting for {what}:\n{p.describe()}", pytrace=False)
        if time.monotonic() > deadline:
            detail = "\n".join(p.describe() for p in procs)
            pytest.fail(f"timed out after {timeout} s waiting for {what}\n{detail}", pytrace=False)
        time.sleep(poll)


def wait_exit(hp, timeout: float, monitor: "BusMonitor | None" = None) -> int:
    """Wait for ``hp`` to exit (draining ``monitor`` meanwhile); fail with its output on timeout."""
    wait_until(lambda: hp.proc.poll() is not None, timeout, f"{hp.name} to exit", monitor=monitor)
    return hp.proc.returncode


def signal_process(hp, sig: int) -> None:
    """Send ``sig`` to the one process (not its group)."""
    try:
        os.kill(hp.proc.pid, sig)
    except ProcessLookupError:
        pass


def stop_gently(hp, timeout: float = 20.0) -> int | None:
    """SIGCONT (in case it was stopped) then SIGINT, then SIGTERM; returns the exit code (None if still alive)."""
    if hp.proc.poll() is not None:
        return hp.proc.returncode
    for sig in (signal.SIGCONT, signal.SIGINT):
        signal_process(hp, sig)
    try:
        return hp.proc.wait(timeout=timeout)
    except Exception:  # noqa: BLE001 - fall back to SIGTERM; the fixture SIGKILLs at teardown anyway
        signal_process(hp, signal.SIGTERM)
        try:
            return hp.proc.wait(timeout=5)
        except Exception:  # noqa: BLE001
            return None


def fmt_mm(x_m: float) -> str:
    return f"{x_m * 1e3:.3f} mm"


# ------------------------------------------------------------------------------------------------ bus monitor
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
_CAN_FRAME = struct.Struct("=IB3x8s")


class BusMonitor:
    """A passive, unfiltered raw CAN socket in the test process: an independent witness of what went over the bus.

    ``drain()`` (call it every few tens of ms; it never blocks) appends ``(t_s, can_id, data)`` for every frame
    (``t_s``: when the test read it, ``time.time()``).
    The kernel's count of frames dropped for this socket (SO_RXQ_OVFL) is kept in ``dropped`` so that a lossy
    witness is noticed rather than blamed on the processes under test.
    """

    def __init__(self, channel: str, rcvbuf: int = 4 << 20):
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        s.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        s.bind((channel,))
        s.setblocking(False)
        self.sock = s
        self.frames: list[tuple[float, int, bytes]] = []
        self.dropped = 0

    def drain(self) -> int:
        n = 0
        while True:
            try:
                data, anc, _flags, _addr = self.sock.recvmsg(16, 256)
            except BlockingIOError:
                return n
            t = time.time()
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(payload) >= 4:
                    self.dropped = max(self.dropped, int.from_bytes(payload[:4], "little"))
            can_id, dlc, raw = _CAN_FRAME.unpack(data)
            self.frames.append((t, can_id, raw[:dlc]))
            n += 1

    def ids(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for _t, i, _d in self.frames:
            out[i] = out.get(i, 0) + 1
        return out

    def close(self) -> None:
        self.sock.close()


def sleep_draining(monitor: BusMonitor | None, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while True:
        if monitor is not None:
            monitor.drain()
        left = deadline - time.monotonic()
        if left <= 0:
            return
        time.sleep(min(0.02, left))

