"""The real-time loop's settings: the ``loop:`` section of ``config/press.yaml``.

Declared once with :func:`~presscontrol.params.param` (unit, default, range, description); the loop copies
what it needs into plain attributes when it is built and never reads this record inside the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

from presscontrol.params import param


@dataclass(frozen=True)
class LoopParams:
    """The 1 kHz cycle: pacing, the real-time requests made at start (each verified and reported), the
    per-cycle recording and the loop's own fail-safe thresholds."""

    rate_hz: float = param(1000.0, "Hz", "cycle rate (the period is 1/rate_hz)", 1.0, 10000.0)
    pacing: str = param("timer", "-", "what starts a cycle: 'timer' (absolute deadlines; the CAN backend sends SYNC in write) or 'bus' (the sensor frame's arrival, with bus_timeout_s)", choices=("timer", "bus"))
    bus_timeout_s: float = param(0.002, "s", "bus pacing: longest wait for the sensor frame; the cycle then runs without it and counts a bus timeout", 1e-4, 1.0)
    spin_us: float = param(100.0, "us", "sleep until (deadline - spin_us), then busy-wait to the deadline (0 = sleep only; costs spin_us/period of one CPU; less than the period)", 1.0, 10000.0, zero_ok=True)
    sched_fifo_priority: int = param(80, "-", "SCHED_FIFO priority requested at start (0 = do not ask; needs CAP_SYS_NICE or LimitRTPRIO=)", 0, 99)
    cpu_affinity: tuple[int, ...] = param([], "-", "CPUs the loop may run on (empty = leave as is); an isolated CPU (isolcpus=) is best", 0, 1023)
    mlockall: bool = param(True, "-", "lock all current and future memory (mlockall MCL_CURRENT|MCL_FUTURE; needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)")
    timer_slack_ns: int = param(1, "ns", "timer slack requested with prctl(PR_SET_TIMERSLACK) (0 = leave; the default is 50000 ns; SCHED_FIFO ignores slack)", 0, 10_000_000)
    rehearse: bool = param(True, "-", "timer pacing with spin_us > 0: at the start of the spin window, run the pipeline's estimate..limit once on a private copy of it (its rehearsal_copy(), fed the last sample; its results are thrown away), so that the cycle's code is in the caches at the deadline: the read..write time after a sleep is about halved, for no CPU beyond the spin already paid (benchmarks/bench_loop.py)")
    gc_freeze: bool = param(True, "-", "after start-up: gc.collect(); gc.freeze(); gc.disable() (a full collection costs milliseconds)")
    ring_capacity_cycles: int = param(120_000, "cycles", "per-cycle rows kept in the preallocated ring buffer (oldest overwritten; 120000 = 2 min at 1 kHz)", 1, 100_000_000)
    overrun_threshold_us: float = param(0.0, "us", "a cycle counts as an overrun when it ends later than its deadline plus this (0 = one period: the cycle spilled into the next slot)", 1.0, 1e6, zero_ok=True)
    overrun_fault_slots: int = param(100, "cycles", "latch LOOP_OVERRUN when one overrun (a stall) skips at least this many slots (0 = never: overruns are only counted). 100 at 1 kHz: the controllers ride through shorter stalls (the pipeline's stall policy, tests/sim/test_stall.py), and at trajectory I's peak speed (31 mm/s) the ram travels 3.1 mm under the held command in 0.1 s, inside the following-error window e0 + k_v v = 3.6 mm", 0, 1_000_000)
    feedback_timeout_cycles: int = param(3, "cycles", "consecutive cycles without a fresh sensor sample that latch FEEDBACK_LOST (the silent-plant detection)", 1, 5)
    command_fail_cycles: int = param(3, "cycles", "consecutive failed sends of the valve command that latch COMMAND_LOST", 1, 100)
    startup_timeout_s: float = param(2.0, "s", "the first complete sensor sample must arrive within this after start, else FEEDBACK_LOST latches", 0.01, 600.0)
    settle_cycles: int = param(50, "cycles", "pressctl run: cycles of valid, fresh feedback with outputs safe before the loop enables itself", 0, 1_000_000)


__all__ = ["LoopParams"]
