"""Timing statistics: histogram quantiles, bins, and the ring buffer the loop records into."""

from __future__ import annotations

import math

import numpy as np
import pytest

from presscontrol.record import RingBuffer
from presscontrol.rt.stats import N_BINS, TimingStat, bin_index, bin_upper_us


def test_quantiles_from_the_histogram():
    s = TimingStat("x")
    for v in range(1, 1001):  # 1 .. 1000 us
        s.add(float(v))
    q = s.summary()
    assert q["count"] == 1000 and q["max"] == 1000.0 and q["min"] == 1.0
    assert 500.0 <= q["p50"] <= 510.0
    assert 990.0 <= q["p99"] <= 1000.0
    assert 999.0 <= q["p999"] <= 1000.0
    assert q["mean"] == pytest.approx(500.5)


def test_fine_resolution_below_100_us():
    s = TimingStat("x")
    for _ in range(99):
        s.add(0.25)
    s.add(42.0)
    assert s.quantile(0.5) == pytest.approx(0.3)   # the 0.2-0.3 us bin's upper edge
    assert s.quantile(1.0) == 42.0


def test_overflow_bin_reports_the_exact_max():
    s = TimingStat("x")
    s.add(5.0)
    s.add(123456.0)
    assert s.quantile(0.999) == 123456.0
    assert bin_index(1e9) == N_BINS - 1 and math.isinf(bin_upper_us(N_BINS - 1))


def test_bins_are_monotonic_and_negative_values_clamp():
    edges = [bin_upper_us(i) for i in range(N_BINS - 1)]
    assert all(b > a for a, b in zip(edges, edges[1:]))
    assert bin_index(-3.0) == 0
    for v in (0.05, 0.1, 99.9, 100.0, 150.0, 9999.0):
        i = bin_index(v)
        assert bin_upper_us(i) >= v


def test_empty_and_reset():
    s = TimingStat("x")
    assert math.isnan(s.quantile(0.5))
    s.add(3.0)
    s.reset()
    assert s.count == 0 and sum(s.bins) == 0


def test_text_histogram_buckets_add_up():
    s = TimingStat("x")
    for v in (0.5, 1.5, 3.0, 30.0, 3000.0, 30000.0):
        s.add(v)
    h = dict(s.histogram())
    assert sum(h.values()) == 6
    assert h["< 1"] == 1 and h[">= 10000"] == 1


# ---- the ring buffer the loop records into (presscontrol.record)
def test_ring_buffer_wrap_order_and_dropped_count():
    rb = RingBuffer(("t_s", "u_v"), 4)
    for k in range(3):
        rb.push([k, 10 * k])
    assert rb.size == 3 and rb.dropped == 0
    assert rb.rows()[:, 0].tolist() == [0, 1, 2]
    for k in range(3, 10):
        rb.push([k, 10 * k])
    assert rb.size == 4 and rb.count == 10 and rb.dropped == 6
    assert rb.rows()[:, 0].tolist() == [6, 7, 8, 9]        # oldest first
    assert rb.column("u_v").tolist() == [60, 70, 80, 90]
    assert rb.last() == {"t_s": 9.0, "u_v": 90.0}
    # wrap exactly at the capacity boundary
    rb2 = RingBuffer(("a",), 3)
    for k in range(6):
        rb2.push([k])
    assert rb2.rows()[:, 0].tolist() == [3, 4, 5]
    assert isinstance(rb2.rows(), np.ndarray)


def test_inline_add_source_does_what_add_does():
    """The record stage's inline statistics (add_source) keep exactly what TimingStat.add keeps."""
    from presscontrol.rt.stats import add_source

    ns: dict = {}
    exec("def add(s, b, v):\n" + "".join("    " + ln + "\n" for ln in add_source("s", "b", "v").splitlines()), ns)
    ref, fast = TimingStat("ref"), TimingStat("fast")
    for v in (-3.0, 0.0, 0.05, 0.1, 7.77, 99.99, 100.0, 150.5, 9999.9, 10000.0, 123456.0, 42.0):
        ref.add(v)
        ns["add"](fast, fast.bins, v)
    for k in ("last", "max", "min", "count", "sum"):
        assert getattr(fast, k) == getattr(ref, k), k
    assert fast.bins == ref.bins
