"""RingBuffer on an external (shared) buffer: layout, wrap, and consistent snapshots from another process."""

from __future__ import annotations

import multiprocessing as mp
import time
from multiprocessing import shared_memory

import numpy as np
import pytest

from presscontrol.record import RingBuffer, SharedRingView, shared_nbytes

COLS = tuple(f"c{j}" for j in range(48))


def test_private_and_shared_rings_hold_the_same_rows():
    buf = np.zeros(shared_nbytes(3, 5), dtype=np.uint8)
    shared = RingBuffer(("a", "b", "c"), 5, buffer=buf)
    private = RingBuffer(("a", "b", "c"), 5)
    for k in range(12):
        shared.push([k, 2 * k, 3 * k])
        private.push([k, 2 * k, 3 * k])
    assert np.array_equal(shared.rows(), private.rows())
    view = SharedRingView(("a", "b", "c"), buf)
    assert view.count == 12 and view.size == 5 and view.dropped == 7
    first, rows = view.snapshot()
    assert first == 7 and np.array_equal(rows[:, 0], np.arange(7, 12))
    first, rows = view.snapshot(last=3)
    assert first == 9 and np.array_equal(rows[:, 2], 3 * np.arange(9, 12))
    assert view.newest("b") == 22.0
    assert view.last() == private.last()


def test_snapshot_before_the_wrap_and_empty():
    buf = np.zeros(shared_nbytes(2, 8), dtype=np.uint8)
    ring = RingBuffer(("a", "b"), 8, buffer=buf)
    view = SharedRingView(("a", "b"), buf)
    first, rows = view.snapshot()
    assert first == 0 and rows.shape == (0, 2)
    for k in range(3):
        ring.push([k, -k])
    first, rows = view.snapshot(last=100)
    assert first == 0 and rows[:, 0].tolist() == [0, 1, 2]
    ring.clear()
    assert view.count == 0


def test_bad_buffers_are_refused():
    with pytest.raises(ValueError, match="bytes"):
        RingBuffer(("a",), 10, buffer=bytearray(16))
    with pytest.raises(ValueError, match="read-only"):
        RingBuffer(("a",), 1, buffer=bytes(shared_nbytes(1, 1)))
    with pytest.raises(ValueError, match="magic"):
        SharedRingView(("a",), bytearray(shared_nbytes(1, 4)))
    buf = bytearray(shared_nbytes(2, 4))
    RingBuffer(("a", "b"), 4, buffer=buf)
    with pytest.raises(ValueError, match="columns"):
        SharedRingView(("a",), buf)


def _writer(name: str, capacity: int, seconds: float, started) -> None:
    shm = shared_memory.SharedMemory(name=name)
    try:
        ring = RingBuffer(COLS, capacity, buffer=shm.buf)
        row = [0.0] * len(COLS)
        started.set()
        k = 0
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            for j in range(len(COLS)):
                row[j] = k * 1000.0 + j  # every column of row k is derived from k: a torn row shows
            ring.push(row)
            k += 1
        ring.release()
    finally:
        shm.close()


def test_snapshots_from_another_process_are_whole_contiguous_rows():
    capacity = 64  # small: the writer laps the reader's copies often
    shm = shared_memory.SharedMemory(create=True, size=shared_nbytes(len(COLS), capacity))
    try:
        ctx = mp.get_context("spawn")
        started = ctx.Event()
        p = ctx.Process(target=_writer, args=(shm.name, capacity, 1.5, started))
        p.start()
        assert started.wait(30), "the writer did not start"
        time.sleep(0.05)
        view = SharedRingView(COLS, shm.buf)
        offsets = np.arange(len(COLS), dtype=np.float64)
        snaps = rows_seen = dropped = 0
        while p.is_alive() and snaps < 20000:
            first, rows = view.snapshot()
            snaps += 1
            if rows.shape[0] == 0:
                continue
            k = rows[:, 0] / 1000.0
            assert np.array_equal(k, first + np.arange(rows.shape[0])), "rows not contiguous / wrong generation"
            assert np.array_equal(rows - k[:, None] * 1000.0, np.broadcast_to(offsets, rows.shape)), "a torn row"
            rows_seen += rows.shape[0]
            dropped += capacity - rows.shape[0]
        p.join(30)
        assert p.exitcode == 0
        assert snaps > 50 and rows_seen > 0
        print(f"snapshots {snaps}, rows checked {rows_seen}, rows dropped as possibly overwritten {dropped}")
        view.release()
    finally:
        shm.close()
        shm.unlink()
