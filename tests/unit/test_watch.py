"""pressctl watch renders a frame from a shared ring: newest values and min/max/p-p over every cycle (a
limit cycle the status samples would hide shows), state and faults, loop timing, and the scope."""

from __future__ import annotations

import math

import numpy as np

from presscontrol.commands import watch as W
from presscontrol.record import RingBuffer, SharedRingView, shared_nbytes
from presscontrol.rt.loop import FAULT_NAMES

COLS = ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "x1d_m", "x2_est_mps", "period_us", "lateness_us", "compute_us",
        "overruns", "missed_slots", "fault_bits")
A1, A2 = 5.0265e-3, 3.0361e-3
BIT = sorted(FAULT_NAMES)[0]


def ring_with_limit_cycle(n=3000, cap=2000):
    buf = bytearray(shared_nbytes(len(COLS), cap))
    ring = RingBuffer(COLS, cap, buffer=buf)
    for i in range(n):
        t = i * 1e-3
        e = 220e-6 * math.sin(2 * math.pi * 7 * t)            # +-220 um at 7 Hz
        u = 4.0 * math.sin(2 * math.pi * 7 * t + 1.0)         # +-4 V
        ring.push([t, 0.1 + e, 8e6, 15e6, u, 0.1, 0.0, 1000.0, 3.0, 40.0 + (i == n - 10) * 500, 2, 5,
                   BIT if i > n - 5 else 0])
    return SharedRingView(COLS, buf)


def test_meter_frame_from_a_ring_shows_the_limit_cycle_state_faults_and_timing():
    view = ring_with_limit_cycle()
    _, rows = view.snapshot(last=1001)
    status = {"state": "FAULT", "faults": [FAULT_NAMES[BIT]], "holding_valve_open": False, "io_device_state": 5, "rt_alive": True}
    lines = W.render_meter(COLS, rows, status, areas=(A1, A2))
    text = "\n".join(lines)
    assert lines[0].startswith("pressd FAULT") and "OPERATIONAL (5)" in lines[0]
    assert FAULT_NAMES[BIT] in lines[1]
    by_label = {ln[:17].strip(): ln[17:].split() for ln in lines[3:11]}
    now, lo, hi, pp, unit = by_label["error x1-x1d"]
    assert unit == "um" and float(pp) > 435 and float(lo) < -218 and float(hi) > 218
    assert by_label["valve command u"][-1] == "V" and float(by_label["valve command u"][3]) > 7.9
    force = float(by_label["force A1p1-A2p2"][0])
    assert math.isclose(force, (A1 * 8e6 - A2 * 15e6) * 1e-3, abs_tol=0.01)
    assert by_label["pressure p1"][0] == "80.00" and by_label["pressure p1"][-1] == "bar"
    assert "position x1" in by_label and float(by_label["position x1"][0]) > 99.7
    assert "compute 40 (max 540) us" in text and "overruns 2" in text and "missed_slots 5" in text
    assert "1001 cycles" in lines[2]


def test_scope_draws_each_signal_over_the_window():
    view = ring_with_limit_cycle()
    _, rows = view.snapshot(last=1000)
    lines = W.render_scope(COLS, rows, ("e_m", "u_v"), width=80, height=6)
    assert lines[0].startswith("e_m [um]") and lines[7].startswith("u_v [V]")
    chart = lines[1:7]
    assert all(len(ln) == 80 - 14 + 13 for ln in chart)
    # a 7 Hz oscillation over 1 s: every row of the chart is visited (top and bottom included)
    assert all(any(c in "#-" for c in ln[13:]) for ln in chart)
    assert float(chart[0].split("|")[0]) > 219 and float(chart[-1].split("|")[0]) < -219


def test_frame_with_scope_and_empty_ring():
    buf = bytearray(shared_nbytes(len(COLS), 10))
    RingBuffer(COLS, 10, buffer=buf)
    view = SharedRingView(COLS, buf)
    _, rows = view.snapshot()
    frame = W.render_frame(COLS, rows, {"state": "STARTING"}, scope=("x1_m",))
    assert "pressd STARTING" in frame and "x1_m: no data" in frame
    assert np.asarray(rows).shape[0] == 0
