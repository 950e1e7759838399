"""The RT loop with a fake clock and test doubles: stage order, overrun accounting, fail-safe supervise.

No wall-clock timing is asserted anywhere: time is the FakeClock's.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from rt_doubles import RecordingPipeline, ScriptedIO, StartupIO  # noqa: E402

from presscontrol.io.base import ST_DEVICE_FAULT, ST_TX_FAILED  # noqa: E402
from presscontrol.record import RingBuffer  # noqa: E402
from presscontrol.rt import loop as rtloop  # noqa: E402
from presscontrol.rt.clock import FakeClock  # noqa: E402
from presscontrol.rt.loop import (  # noqa: E402
    COMMAND_LOST,
    CONTROL_INVALID,
    DEVICE_FAULT,
    EXCEPTION,
    FEEDBACK_LOST,
    LOOP_OVERRUN,
    MEASUREMENT_INVALID,
    RtLoop,
    fault_names,
)
from presscontrol.rt.params import LoopParams  # noqa: E402
from presscontrol.safety.monitor import FunctionMonitor  # noqa: E402

T = 1e-3


def make(io=None, pipe=None, settle=0, **kw):
    io = io or ScriptedIO()
    pipe = pipe or RecordingPipeline()
    params = LoopParams(settle_cycles=settle, **{k: v for k, v in kw.items() if k in LoopParams.__dataclass_fields__})
    extra = {k: v for k, v in kw.items() if k not in LoopParams.__dataclass_fields__}
    clock = extra.pop("clock", FakeClock())
    loop = RtLoop(io, pipe, params, clock=clock, auto_enable=extra.pop("auto_enable", True), ring_capacity=extra.pop("ring_capacity", 5000), **extra)
    return loop, io, pipe


def col(loop, name):
    return loop.ring.column(name)


# ------------------------------------------------------------------ stage order
class OrderPipeline(RecordingPipeline):
    def __init__(self, log):
        super().__init__()
        self.calls = log


class OrderIO(ScriptedIO):
    def __init__(self, log):
        super().__init__()
        self.log = log


def test_stages_run_in_the_fixed_order():
    log: list[str] = []
    pipe = OrderPipeline(log)
    io = OrderIO(log)
    mon_calls = []

    def monitor(cycle):
        log.append("supervise")
        mon_calls.append(int(cycle))
        return 0

    loop, _, _ = make(io, pipe, monitors=(FunctionMonitor("order", ("cycle",), monitor),))
    loop.run(max_cycles=3)
    # cycle 0: read, (no estimate before the enable), supervise, reset (the enable), reference, control, limit, write
    assert log[:7] == ["read", "supervise", "reset", "reference", "control", "limit", "write"]
    # later cycles: read -> estimate -> supervise -> reference -> control -> limit -> write
    i = log.index("write") + 1
    assert log[i:i + 7] == ["read", "estimate", "supervise", "reference", "control", "limit", "write"]
    assert loop.ring.count == 3  # the record stage ran every cycle
    assert mon_calls == [0, 1, 2]


def test_record_columns_and_values():
    loop, io, pipe = make()
    loop.run(max_cycles=5)
    for name in ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "force_n", "x1d_m", "e_m", "period_us", "lateness_us", "compute_us",
                 "overruns", "fb_age_s", "fault_bits", "io_rx_frames", "fault_feedback_lost") + rtloop.STAGE_COLUMNS:
        assert name in loop.columns
    assert list(col(loop, "t_s")) == pytest.approx([0.0, 1e-3, 2e-3, 3e-3, 4e-3])
    assert list(col(loop, "x1d_m")) == pytest.approx([0.1] * 5)
    assert list(col(loop, "period_us")) == pytest.approx([1000.0] * 5)


# ------------------------------------------------------------------ overruns
class StallPipeline(RecordingPipeline):
    def __init__(self, clock, at_cycle, stall_s):
        super().__init__()
        self.clock = clock
        self.at = at_cycle
        self.stall = stall_s
        self.n = 0

    def control(self, dt_s):
        if self.n == self.at:
            self.clock.advance(self.stall)
        self.n += 1
        return super().control(dt_s)


def test_stall_of_3_5_periods_counts_one_overrun_skips_3_slots_and_passes_the_measured_period():
    clock = FakeClock(tick_s=1e-6)
    pipe = StallPipeline(clock, at_cycle=10, stall_s=3.5 * T)
    loop, io, _ = make(pipe=pipe, clock=clock)
    loop.run(max_cycles=20)
    assert loop.overruns == 1
    assert loop.missed_slots == 3
    assert loop.max_missed_in_one == 3
    # the controller got the nominal period before the stall and the measured 4 T right after it
    # (dts[k] belongs to cycle k+1: the enable cycle does not call control with a new dt first? it does: cycle 0)
    dts = pipe.dts
    assert dts[10] == pytest.approx(T, abs=1e-5)
    assert dts[11] == pytest.approx(4 * T, abs=1e-5)
    assert dts[12] == pytest.approx(T, abs=1e-5)
    # the deadlines stay on the grid: cycle 11 starts at t = 14 T (slots 11, 12, 13 skipped)
    t = col(loop, "t_s")
    assert t[11] == pytest.approx(14 * T, abs=1e-5)
    assert t[12] == pytest.approx(15 * T, abs=1e-5)
    assert col(loop, "overruns")[12] == 1 and col(loop, "missed_slots")[12] == 3
    assert col(loop, "period_us")[11] == pytest.approx(4000.0, abs=10.0)
    # a stall alone is not a fault by default
    assert loop.fault_bits == 0


def test_late_wakeup_counts_and_lateness_is_recorded():
    clock = FakeClock()
    clock.stall_at(5 * T, 2.5 * T)  # the sleep to the deadline of cycle 5 wakes 2.5 T late
    loop, _, pipe = make(clock=clock)
    loop.run(max_cycles=10)
    late = col(loop, "lateness_us")
    assert late[5] == pytest.approx(2500.0)
    assert loop.overruns == 1 and loop.missed_slots == 2
    assert col(loop, "t_s")[6] == pytest.approx(8 * T)


def test_overrun_fault_when_enabled():
    clock = FakeClock()
    pipe = StallPipeline(clock, at_cycle=3, stall_s=10.2 * T)
    loop, io, _ = make(pipe=pipe, clock=clock, overrun_fault_slots=5)
    loop.run(max_cycles=8)
    assert loop.fault_bits & LOOP_OVERRUN
    assert io.writes[-1] == (0.0, False)


class LoggingStallIO(ScriptedIO):
    """Logs each read, so a write between two reads is visible."""

    def read(self, now_s, fb):
        self.writes.append(("read", None))
        return super().read(now_s, fb)


def test_an_overrun_fault_found_after_a_stalled_cycle_writes_null_before_the_next_cycle():
    """The timer pacing finds the missed slots after the stalled cycle's write: the null write and the closed
    holding valve must follow at once, not one cycle later (CI saw a FAULT status with the old command)."""
    clock = FakeClock()
    pipe = StallPipeline(clock, at_cycle=3, stall_s=10.2 * T)
    io = LoggingStallIO()
    pipe_u = 0.7

    def control(dt_s, _orig=pipe.control):
        _orig(dt_s)
        return pipe_u

    pipe.control = control
    loop, _, _ = make(io=io, pipe=pipe, clock=clock, overrun_fault_slots=5)
    loop.run(max_cycles=8)
    assert loop.fault_bits & LOOP_OVERRUN
    reads = [i for i, w in enumerate(io.writes) if w[0] == "read"]
    # the stalled cycle is the 4th (index 3 of the controlled cycles): its write, then the null write, then a read
    stalled_write = reads[3] + 1
    assert io.writes[stalled_write] == (pipe_u, True)
    assert io.writes[stalled_write + 1] == (0.0, False)
    assert io.writes[stalled_write + 2][0] == "read"
    assert loop.u_v == 0.0 and loop.holding_valve_open is False


def test_a_wake_up_late_by_more_than_the_fault_slots_writes_null_in_that_cycle_not_a_command():
    """A stall during the sleep (timer pacing): the cycle that wakes has already missed overrun_fault_slots
    slots, so it must not write a command integrated over the stall with the holding valve open (a lock-step
    press would run a whole step on it); it writes null, closed, and LOOP_OVERRUN is latched."""
    clock = FakeClock()
    clock.stall_at(3 * T, 10.2 * T)
    io = LoggingStallIO()
    pipe = RecordingPipeline()
    pipe.control = lambda dt_s: 0.7
    seen = []  # what a monitor sees in supervise: fault bits next to the last command (the holding valve: io.writes)
    monitor = FunctionMonitor("seen", ("fault_bits", "u_v"), lambda f, u: seen.append((f, u)) or 0)

    loop, _, _ = make(io=io, pipe=pipe, clock=clock, overrun_fault_slots=5, monitors=(monitor,))
    loop.run(max_cycles=8)
    assert loop.fault_bits & LOOP_OVERRUN
    assert seen[3] == (LOOP_OVERRUN, 0.0)
    assert all(u == 0.0 for f, u in seen if f)
    reads = [i for i, w in enumerate(io.writes) if w[0] == "read"]
    assert [io.writes[r + 1] for r in reads[:3]] == [(0.7, True)] * 3   # closed loop before the stall
    # the cycle that woke 10.2 T late: null and closed at the wake-up (before its read: a status sent in its
    # supervise stage shows the fault next to u_v 0), its own write null too, and nothing else moved
    assert io.writes[reads[3] - 1] == (0.0, False)
    assert io.writes[reads[3] + 1] == (0.0, False)
    assert all(w == (0.0, False) for w in io.writes[reads[3] + 1:] if w[0] != "read")
    assert col(loop, "lateness_us")[3] == pytest.approx(10200.0)
    assert loop.missed_slots == 10  # the count after the cycle is the same as without the early latch


def test_a_late_wake_up_below_the_fault_slots_is_not_a_fault():
    clock = FakeClock()
    clock.stall_at(3 * T, 4.9 * T)
    pipe = RecordingPipeline()
    pipe.control = lambda dt_s: 0.7
    loop, io, _ = make(pipe=pipe, clock=clock, overrun_fault_slots=5)
    loop.run(max_cycles=8)
    assert loop.fault_bits == 0
    assert io.writes[:8] == [(0.7, True)] * 8  # (then the shutdown's safe output)


def test_overrun_threshold_counts_late_cycles_inside_the_slot():
    clock = FakeClock()
    pipe = StallPipeline(clock, at_cycle=2, stall_s=0.6 * T)
    loop, _, _ = make(pipe=pipe, clock=clock, overrun_threshold_us=500.0)
    loop.run(max_cycles=6)
    assert loop.overruns == 1 and loop.missed_slots == 0


# ------------------------------------------------------------------ fail safe
def test_silent_backend_latches_feedback_lost_within_5_cycles_and_forces_safe_outputs():
    io = ScriptedIO(silent_from=20)
    loop, _, pipe = make(io)
    loop.run(max_cycles=40)
    assert loop.fault_bits == FEEDBACK_LOST
    assert fault_names(loop.fault_bits) == ["FEEDBACK_LOST"]
    detected = loop.first_fault_cycle
    assert 20 < detected <= 20 + 5
    assert detected - 19 == loop.params.feedback_timeout_cycles  # cycle 19 was the last fresh one
    # every write from the detection on is valve null + holding valve closed, and the loop kept writing
    assert all(w == (0.0, False) for w in io.writes[detected:])
    assert len(io.writes) == 40 + 2  # one per cycle, then safe_output() and close()
    flag = col(loop, "fault_feedback_lost")
    assert flag[detected] == 1.0 and flag[detected - 1] == 0.0
    assert all(col(loop, "u_v")[detected:] == 0.0)
    # outputs were live before
    assert io.writes[5][1] is True


def test_fault_reset_only_once_the_cause_is_gone():
    io = ScriptedIO(silent_from=10)
    loop, _, _ = make(io)
    loop.run(max_cycles=20)
    assert loop.reset_faults() == FEEDBACK_LOST  # still silent: stays latched


def test_nan_measurement_latches_and_writes_zero():
    io = ScriptedIO(nan_from=8)
    loop, _, pipe = make(io)
    loop.run(max_cycles=15)
    assert loop.fault_bits & MEASUREMENT_INVALID
    assert loop.first_fault_cycle == 8
    assert io.writes[8:15] == [(0.0, False)] * 7
    assert io.writes[7][1] is True


def test_out_of_range_measurement_latches():
    io = ScriptedIO(x1=0.5)
    loop, _, _ = make(io, x1_range_m=(-0.01, 0.25), startup_timeout_s=0.005)
    loop.run(max_cycles=10)
    assert not loop.armed or loop.fault_bits
    assert loop.enable_cycle == -1  # never enabled on an implausible reading
    assert all(w == (0.0, False) for w in io.writes)


def test_device_fault_status_latches():
    io = ScriptedIO(status_from=5, status=ST_DEVICE_FAULT)
    loop, _, _ = make(io)
    loop.run(max_cycles=10)
    assert loop.fault_bits & DEVICE_FAULT and loop.first_fault_cycle == 5


def test_bus_off_health_latches():
    io = ScriptedIO()
    loop, _, _ = make(io)

    def bus_off_at_4(cycle):
        if cycle == 4:
            io.health.bus_off = 1.0
        return 0

    loop.monitors = (FunctionMonitor("bus_off_at_4", ("cycle",), bus_off_at_4),)
    loop.run(max_cycles=8)
    assert "BUS_OFF" in fault_names(loop.fault_bits)


def test_failed_sends_latch_command_lost():
    class FailIO(ScriptedIO):
        def write(self, u_v, holding_valve_open):
            super().write(u_v, holding_valve_open)
            return ST_TX_FAILED if len(self.writes) > 5 else 0

    io = FailIO()
    loop, _, _ = make(io)
    loop.run(max_cycles=15)
    assert loop.fault_bits & COMMAND_LOST


def test_non_finite_command_latches_control_invalid():
    pipe = RecordingPipeline()
    pipe.u_override = math.nan
    io = ScriptedIO()
    loop, _, _ = make(io, pipe)

    # the double's limit passes NaN through max/min unchanged: the loop must catch it
    pipe.limit = lambda u: u
    loop.run(max_cycles=5)
    assert loop.fault_bits & CONTROL_INVALID
    assert all(w == (0.0, False) for w in io.writes)


def test_exception_in_a_stage_calls_safe_output_and_stops_with_the_error():
    pipe = RecordingPipeline()
    io = ScriptedIO()
    loop, _, _ = make(io, pipe)
    n = {"k": 0}
    orig = pipe.control

    def control(dt):
        n["k"] += 1
        if n["k"] == 4:
            raise RuntimeError("boom in control")
        return orig(dt)

    pipe.control = control
    res = loop.run(max_cycles=100)
    assert loop.cycle == 3  # stopped in the 4th cycle
    assert io.safe_calls >= 1 and io.closed
    assert io.writes[-1] == (0.0, False)
    assert loop.fault_bits & EXCEPTION
    assert "boom in control" in res["error"] and "control" in res["error"]
    assert "RuntimeError" in loop.error_text


def test_stop_finishes_the_cycle_then_safe_output_and_close():
    io = ScriptedIO()
    loop, _, _ = make(io)
    loop.monitors = (FunctionMonitor("stop_at_7", ("cycle",), lambda c: (loop.stop() if c == 7 else None) or 0),)
    loop.run()
    assert loop.cycle == 8
    assert io.safe_calls == 2 and io.closed  # the loop's safe_output, then close() (which calls it too)
    assert io.writes[-1] == (0.0, False)


def test_comes_up_disabled_and_enables_after_settle_cycles():
    io = ScriptedIO()
    loop, _, pipe = make(io, settle=10)
    loop.run(max_cycles=20)
    assert all(w == (0.0, False) for w in io.writes[:10])
    assert io.writes[10][1] is True
    assert loop.enable_cycle == 10
    assert pipe.resets == [(pytest.approx(0.010), 0.1, 5e6, 8e6)]
    assert col(loop, "enabled")[9] == 0.0 and col(loop, "enabled")[10] == 1.0


def test_no_auto_enable_stays_safe():
    io = ScriptedIO()
    loop, _, _ = make(io, auto_enable=False)
    loop.run(max_cycles=10)
    assert all(w == (0.0, False) for w in io.writes)
    assert loop.fault_bits == 0


def test_no_feedback_at_start_latches_after_the_startup_timeout():
    io = ScriptedIO(silent_from=0)
    loop, _, _ = make(io, startup_timeout_s=0.01)
    loop.run(max_cycles=30)
    assert loop.fault_bits & FEEDBACK_LOST
    assert 10 <= loop.first_fault_cycle <= 11


def test_an_old_sample_waiting_at_start_does_not_arm_the_loop():
    # HIL finding: the sample a node sends at NMT start arrived 12.7 ms before the first cycle; arming on
    # it judged the next cycle stale and latched FEEDBACK_LOST before the loop had ever enabled
    io = StartupIO(old_age_s=0.0127, gap_cycles=2)
    loop, _, pipe = make(io, settle=3)
    loop.run(max_cycles=20)
    assert loop.fault_bits == 0, fault_names(loop.fault_bits)
    assert loop.enabled and loop.enable_cycle is not None and loop.enable_cycle >= 3 + 3
    assert all(w == (0.0, False) for w in io.writes[: loop.enable_cycle])


def test_feedback_lost_after_arming_still_latches():
    io = ScriptedIO(silent_from=8)
    loop, _, _ = make(io, settle=2)
    loop.run(max_cycles=20)
    assert loop.fault_bits & FEEDBACK_LOST


def test_duration_counts_closed_loop_time():
    loop, _, _ = make(settle=5)
    res = loop.run(duration_s=0.02)
    assert res["enable_cycle"] == 5
    assert res["cycles"] == 5 + 20  # 5 settle cycles, then 20 closed-loop cycles (t = 0 .. 19 ms after the enable)
    assert sum(col(loop, "enabled")) == 20


def test_bus_pacing_counts_timeouts_and_supervise_sees_them():
    class BusIO(ScriptedIO):
        def __init__(self, clock):
            super().__init__(silent_from=12)
            self.clock = clock

        def wait_feedback(self, timeout_s):
            if self.reads >= 12:
                self.clock.advance(timeout_s)
                return False
            self.clock.advance(1e-3)
            return True

    clock = FakeClock()
    io = BusIO(clock)
    loop, _, pipe = make(io, clock=clock, pacing="bus", bus_timeout_s=0.002)
    loop.run(max_cycles=20)
    assert loop.bus_timeouts == 8
    assert loop.fault_bits == FEEDBACK_LOST
    assert 12 < loop.first_fault_cycle <= 17
    assert pipe.dts[3] == pytest.approx(1e-3)


def test_recorder_must_match_columns():
    io, pipe = ScriptedIO(), RecordingPipeline()
    with pytest.raises(ValueError):
        RtLoop(io, pipe, LoopParams(), clock=FakeClock(), recorder=RingBuffer(("a", "b"), 10))


def test_ring_wraps_inside_the_loop():
    loop, _, _ = make(ring_capacity=16)
    loop.run(max_cycles=40)
    t = col(loop, "t_s")
    assert len(t) == 16 and loop.ring.dropped == 24
    assert t[0] == pytest.approx(24e-3) and t[-1] == pytest.approx(39e-3)


def test_cycle_does_not_keep_allocating():
    import tracemalloc

    loop, _, _ = make(ScriptedIO(log_writes=False), RecordingPipeline(log_calls=False), ring_capacity=100,
                      close_backend=False)
    loop.run(max_cycles=200)  # warm up
    tracemalloc.start()
    loop._reset_state()
    fb = loop.fb
    snap0 = tracemalloc.take_snapshot()
    for k in range(2000):
        loop.step_cycle(k * 1e-3, k * 1e-3, 1e-3, 0.0)
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    diff = sum(s.size_diff for s in snap1.compare_to(snap0, "filename"))
    assert diff < 4096, f"the cycle grew memory by {diff} bytes over 2000 cycles"
    del fb


def test_a_missed_sample_repeats_the_command_and_the_next_one_integrates_over_both_periods():
    class GapIO(ScriptedIO):
        def read(self, now_s, fb):
            if self.reads == 6:  # one cycle without a fresh sample
                self.reads += 1
                fb.fresh = False
                return 1  # ST_NO_NEW_DATA
            return super().read(now_s, fb)

    pipe = RecordingPipeline(x1d=0.2)
    io = GapIO()
    loop, _, _ = make(io, pipe)
    loop.run(max_cycles=10)
    assert loop.fault_bits == 0
    assert io.writes[6] == io.writes[5]           # the command was repeated, the valve stayed open
    assert len(pipe.dts) == 9                      # control skipped in the gap cycle
    assert pipe.dts[5] == pytest.approx(T) and pipe.dts[6] == pytest.approx(2 * T)
    assert col(loop, "dt_ctrl_us")[7] == pytest.approx(2000.0) and col(loop, "dt_ctrl_us")[6] == 0.0


def test_bus_pacing_time_base_is_the_device_sampling():
    class SlowLockstepIO(ScriptedIO):
        """Each sample takes 5 ms of wall time (a slow lock-step plant), one sample per cycle."""

        def __init__(self, clock):
            super().__init__()
            self.clock = clock

        def wait_feedback(self, timeout_s):
            self.clock.advance(5e-3)
            return True

    clock = FakeClock()
    io = SlowLockstepIO(clock)
    pipe = RecordingPipeline()
    loop, _, _ = make(io, pipe, clock=clock, pacing="bus", bus_timeout_s=0.01)
    loop.run(max_cycles=10)
    t = col(loop, "t_s")
    assert list(t) == pytest.approx([k * T for k in range(10)])      # sample time, not the 5 ms wall period
    assert pipe.dts == pytest.approx([T] * 10)
    assert col(loop, "period_us")[3] == pytest.approx(5000.0)         # the wall period is still recorded
    assert loop.overruns >= 8                                        # and counted against the nominal rate


# ------------------------------------------------------------------ lifecycle (issue 8 item 4)
def _step(loop, n=1):
    for _ in range(n):
        t = loop.cycle * T
        loop.step_cycle(t, t, T, 0.0)


def test_the_lifecycle_states_and_what_each_allows():
    hold_bit = rtloop.MONITOR_BASE << 5
    force_bit = rtloop.MONITOR_BASE << 6
    cause = {"bits": 0}
    mon = FunctionMonitor("m", ("cycle",), lambda c: cause["bits"], bits=hold_bit | force_bit)
    with pytest.raises(ValueError, match="OVER_SPEED"):   # a monitor may not rename another's bit
        make(monitors=(FunctionMonitor("m", ("cycle",), lambda c: 0, bits=hold_bit, names={hold_bit: "TEST_HOLD"}),))
    holds = []
    io = ScriptedIO()
    pipe = RecordingPipeline()
    pipe.hold = lambda: holds.append(True)
    loop, _, _ = make(io, pipe, settle=3, auto_enable=False, monitors=(mon,), hold_mask=hold_bit)
    loop._reset_state()
    assert loop.state == rtloop.DISABLED and loop.state_name == "DISABLED" and not loop.enabled
    _step(loop, 10)
    assert loop.armed and loop.arm_cycle == 0 and loop.state == rtloop.DISABLED
    assert all(w == (0.0, False) for w in io.writes)                     # DISABLED: outputs safe
    assert loop.enable() and loop.state == rtloop.ENABLING
    _step(loop)                                                           # settled long ago: enables at once
    assert loop.state == rtloop.ACTIVE and loop.enabled and loop.active and io.writes[-1][1] is True
    cause["bits"] = hold_bit                                              # a fault reacting 'hold'
    _step(loop)
    assert loop.state == rtloop.HOLDING and loop.holding_fault and loop.enabled and holds == [True]
    assert io.writes[-1][1] is True                                       # closed loop goes on, holding
    _step(loop)
    assert holds == [True]                                                # asked once, on its edge
    cause["bits"] = 0
    assert loop.reset_faults() == hold_bit                                # judged on the last cycle: still there
    _step(loop)
    assert loop.reset_faults() == 0 and loop.state == rtloop.ACTIVE       # cause gone: closed loop, no fault
    cause["bits"] = force_bit                                             # a forcing fault
    _step(loop)
    assert loop.state == rtloop.FAULT and not loop.enabled and io.writes[-1] == (0.0, False)
    assert not loop.enable() and loop.state == rtloop.FAULT               # no enable while a fault is latched
    assert loop.reset_faults() == force_bit                               # the cause is still there
    cause["bits"] = 0
    _step(loop)
    assert loop.reset_faults() == 0 and loop.state == rtloop.DISABLED     # reset: disabled, not enabled
    _step(loop, 5)
    assert io.writes[-1] == (0.0, False)
    loop.enable()
    _step(loop, 1)
    assert loop.state == rtloop.ACTIVE
    loop.disable()
    _step(loop)
    assert loop.state == rtloop.DISABLED and io.writes[-1] == (0.0, False)
    # a hold-reaction fault while not in closed loop is a FAULT (the outputs are safe already)
    cause["bits"] = hold_bit
    _step(loop)
    assert loop.state == rtloop.FAULT and not loop.enabled


def test_enabling_waits_for_armed_and_settled_feedback():
    io = ScriptedIO(silent_from=0)
    loop, _, _ = make(io, settle=5, startup_timeout_s=1.0)
    loop._reset_state()
    assert loop.state == rtloop.ENABLING                                  # auto_enable: asked from the start
    _step(loop, 20)
    assert not loop.armed and loop.state == rtloop.ENABLING and all(w == (0.0, False) for w in io.writes)
    io.silent_from = None
    _step(loop, 5)
    assert loop.armed and loop.state == rtloop.ENABLING                  # armed, settling
    _step(loop, 1)
    assert loop.state == rtloop.ACTIVE and loop.enable_cycle == loop.arm_cycle + 5


def test_boundary_hooks_run_after_write_and_record_before_the_next_read():
    log: list[str] = []
    io = ScriptedIO()
    io.log = log
    seen = []

    def hook(lp):
        log.append("boundary")
        seen.append((lp.stage, lp.ring.count, lp.cycle))

    loop, _, _ = make(io, boundary=(hook,))
    loop.run(max_cycles=3)
    assert log[:5] == ["read", "write", "boundary", "read", "write"]
    assert seen == [("boundary", 1, 1), ("boundary", 2, 2), ("boundary", 3, 3)]   # the row of the cycle is in


def test_latch_now_writes_safe_outputs_at_once():
    io = ScriptedIO()
    bit = rtloop.MONITOR_BASE
    calls = []

    def hook(lp):
        if lp.cycle == 5:
            lp.latch_now(bit)
            calls.append(list(io.writes[-1:]))

    loop, _, _ = make(io, boundary=(hook,))
    loop.run(max_cycles=8)
    assert loop.fault_bits == bit and fault_names(bit) == ["SUPERVISOR_LOST"]
    assert calls == [[(0.0, False)]]                                   # written in that boundary, not a cycle later
    assert io.writes[4][1] is True and all(w == (0.0, False) for w in io.writes[5:])


# ------------------------------------------------------------------ the compiled record stage
def test_every_recorded_column_holds_what_its_specification_says():
    """The record stage is compiled from the column specification: check each column of a cycle against the
    loop's own state, the pipeline's values, the fault bits and the backend's health."""
    from presscontrol.io.base import Health

    clock = FakeClock(tick_s=1e-6)
    io = ScriptedIO(silent_from=12)
    loop, _, pipe = make(io, clock=clock)
    loop.run(max_cycles=20)
    rows = loop.ring.rows()
    c = {n: i for i, n in enumerate(loop.columns)}
    last = rows[-1]
    assert last[c["t_s"]] == pytest.approx(loop.t_s) and last[c["u_v"]] == 0.0
    assert last[c["x1_m"]] == 0.1 and last[c["p1_pa"]] == 5e6 and last[c["p2_pa"]] == 8e6
    assert last[c["x1d_m"]] == pipe.values[0] and last[c["e_m"]] == pipe.values[1]
    assert last[c["fault_bits"]] == loop.fault_bits == FEEDBACK_LOST
    assert last[c["fault_feedback_lost"]] == 1.0
    assert sum(last[c[n]] for n in rtloop.FAULT_COLUMNS) == 1.0
    assert last[c["enabled"]] == 0.0 and last[c["holding_valve_open"]] == 0.0 and last[c["fb_fresh"]] == 0.0
    for n in Health.NAMES:
        assert last[c["io_" + n]] == float(getattr(io.health, n)), n
    # the stage times add up to compute_us; t_record_us is the previous cycle's record stage
    stages = [c[f"t_{s}_us"] for s in rtloop.STAGES[:-1]]
    for r in rows[1:]:
        assert sum(r[stages]) == pytest.approx(r[c["compute_us"]])
        assert r[c["compute_us"]] > 0.0 and r[c["t_record_us"]] > 0.0
    # a cycle in closed loop: fresh, enabled, the holding valve open, dt_ctrl the period
    r5 = rows[5]
    assert r5[c["fb_fresh"]] == 1.0 and r5[c["enabled"]] == 1.0 and r5[c["holding_valve_open"]] == 1.0
    assert r5[c["dt_ctrl_us"]] == pytest.approx(1000.0, abs=20.0) and r5[c["fault_feedback_lost"]] == 0.0
    assert r5[c["u_v"]] == pytest.approx(io.writes[5][0])


def test_a_record_expression_reading_an_unknown_name_fails_at_compile():
    with pytest.raises(ValueError, match="fb_agee"):
        rtloop._checked("fb_agee.age_s", "fb_age_s", rtloop.RECORD_INPUTS)


def test_the_record_stage_writes_into_a_shared_ring():
    from presscontrol.record import SharedRingView, shared_nbytes

    loop0, _, _ = make()
    buf = bytearray(shared_nbytes(len(loop0.columns), 8))
    ring = RingBuffer(loop0.columns, 8, buffer=buf)
    loop, _, _ = make(recorder=ring)
    loop.run(max_cycles=11)
    gen, rows = SharedRingView(loop.columns, buf).snapshot()
    assert gen == 3 and len(rows) == 8
    assert list(rows[:, loop.columns.index("t_s")]) == pytest.approx([k * 1e-3 for k in range(3, 11)])


def test_bus_pacing_shares_the_overrun_accounting_a_long_gap_latches_loop_overrun_and_writes_null_at_once():
    """The same accounting as the timer pacing (RtLoop._overrun): a sensor sample 10.2 periods late is one
    overrun with 9 missed samples, and with overrun_fault_slots = 5 LOOP_OVERRUN latches before the next
    cycle runs, its null write going out at once."""

    class GapBusIO(LoggingStallIO):
        def __init__(self, clock):
            super().__init__()
            self.clock = clock

        def wait_feedback(self, timeout_s):
            self.clock.advance(10.2e-3 if self.reads == 6 else 1e-3)
            return True

    clock = FakeClock()
    io = GapBusIO(clock)
    pipe = RecordingPipeline()
    pipe.u_override = 0.7
    loop, _, _ = make(io, pipe, clock=clock, pacing="bus", bus_timeout_s=0.02, overrun_fault_slots=5)
    loop.run(max_cycles=10)
    assert loop.overruns == 1 and loop.missed_slots == 9 and loop.max_missed_in_one == 9
    assert loop.fault_bits & LOOP_OVERRUN
    reads = [i for i, w in enumerate(io.writes) if w[0] == "read"]
    # cycle 5 wrote the live command; the late sample of cycle 6 latched the fault: null before its read
    assert io.writes[reads[5] + 1] == (0.7, True)
    assert io.writes[reads[6] - 1] == (0.0, False)
    assert all(w == (0.0, False) for w in io.writes[reads[6]:] if w[0] != "read")
