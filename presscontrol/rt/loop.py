"""The real-time cycle: one thread, absolute deadlines, the fixed stage order, fail-safe outputs.

Every cycle runs, in this order (ARCHITECTURE section 3)::

    read -> estimate -> supervise -> reference -> control -> limit -> write -> record

and each stage is timed (``t_<stage>_us`` columns, :class:`~presscontrol.rt.stats.TimingStat` per stage).

Pacing
    ``timer``: the cycle starts at the absolute deadline ``t_start + k T`` (the CAN backend sends SYNC in
    ``write``). ``bus``: the cycle starts when ``backend.wait_feedback(bus_timeout_s)`` returns (the sensor
    frame arrived); a timeout is counted (``bus_timeouts``) and the cycle runs on the old sample, which the
    supervise stage sees as not fresh. In bus pacing the device's sampling is the time base: ``t_s`` advances
    by T per sensor sample since the previous cycle (``Feedback.seq``), so a lock-step plant and the reference
    share one time whatever the wall clock does (``period_us`` still records the wall-clock period).

A cycle without a fresh sample does not run estimate/reference/control: it repeats the last command (until
FEEDBACK_LOST latches, after ``feedback_timeout_cycles``), and the next fresh cycle integrates over the whole
interval since the sample last used (``dt_ctrl_us``).

Overruns (the ros2_control policy)
    A cycle is an overrun when it ends later than its deadline + ``overrun_threshold_us`` (default: one
    period, i.e. it spilled into the next slot). The slots it missed are skipped: the next deadline is
    advanced by whole periods to the first one still ahead (``missed_slots`` counts them), so the loop never
    bursts to catch up. The controller always integrates with the MEASURED period (wake-up to wake-up).
    In bus pacing a sample that arrives more than the threshold after the previous one plus T is the
    overrun, and the device's samples in between are the missed slots. One accounting for both
    (:meth:`RtLoop._overrun`): ``overrun_fault_slots`` missed in one go latch LOOP_OVERRUN, whose null write
    goes out at once, between the cycles.

Lifecycle (``loop.state``, one of :data:`LIFECYCLE`; the ``enabled``/``armed`` attributes are derived from it)
    ``DISABLED``  outputs safe (valve null, holding valve closed) every cycle; no enable asked. The loop comes
                  up here.
    ``ENABLING``  an enable was asked (``enable()``, ``auto_enable``); outputs still safe until the feedback is
                  armed (the first live, valid sample: ``arm_cycle``) and has been valid and fresh for more than
                  ``settle_cycles``; then, in that cycle's supervise stage, the pipeline is reset from the
                  measured sample (bumpless), the holding valve opens -> ``ACTIVE``.
    ``ACTIVE``    closed loop, no fault latched.
    ``HOLDING``   closed loop holding the position after a fault whose reaction is ``hold`` (only ``hold_mask``
                  bits latched): the loop asked the pipeline to ``hold()`` in the cycle the fault latched.
    ``FAULT``     a fault is latched and the outputs are safe (a forcing fault, or any fault while not in
                  closed loop). ``reset_faults()`` clears the faults whose cause is gone; with none left the
                  loop is ``DISABLED`` and must be enabled again (an ``enable()`` in ``FAULT`` is ignored).
    ``disable()`` -> ``DISABLED`` (or ``FAULT`` while a fault is latched). Operator state above this (moves,
    jogs, press cycles) belongs to a mode manager: a ``boundary`` hook, ``hook(loop)``, called at the cycle
    boundary (after write and record, before the next read), never inside a stage. The supervise stage checks, every cycle: feedback freshness
    (``feedback_timeout_cycles`` consecutive cycles without a fresh sample, or the backend's ST_STALE ->
    FEEDBACK_LOST), the measurement (not valid, non-finite or outside the transducer range ->
    MEASUREMENT_INVALID), the backend's status bits and health (bus-off, error-passive, device fault, closed, the I/O
    node's permissive input open), failed sends
    (COMMAND_LOST), a broken controller (CONTROL_INVALID: a non-finite command, before or after the limit
    stage, or the controller's ``input_fault``; outputs safe in that very cycle) and the ``monitors``.

Monitors
    A monitor never gets the loop. It declares ``inputs`` (the names of the signals it reads, from
    :data:`LOOP_SIGNALS`, the pipeline's columns and the ``io_*`` health names), ``bits`` (the fault bits it
    may set, monitor bits >= MONITOR_BASE, no two monitors the same) and ``names`` ({bit: NAME}); the loop
    binds the inputs when it is built -- ``monitor.bind(slots, read)``, one index into the signal vector per
    input and ``read(sig)``, the tuple of their values in the declared order (operator.itemgetter); a name
    that is not there raises ConfigError naming it -- and calls ``monitor.check(sig) -> bits`` every
    cycle in the supervise stage with the preallocated signal vector ``sig``; bits outside ``bits`` are
    dropped. (presscontrol.safety.monitor.SafetyMonitor; FunctionMonitor for small ones.) Every fault LATCHES:
    the limit stage then forces ``write(0.0, False)`` and the loop keeps running and writing safe outputs
    (so that devices do not time out into unknown states) until stopped; :meth:`RtLoop.reset_faults` clears
    only faults whose cause is gone, and the loop must then be enabled again.
    Exception: monitor bits in ``hold_mask`` (faults whose table reaction is ``controlled_stop``; never a feedback
    fault) latch without forcing safe outputs: the monitor has asked the pipeline to ``hold()`` and closed
    loop goes on (``holding_fault``) until a bit outside ``hold_mask`` latches. ``monitor_names`` ({bit: NAME})
    name monitor bits for :func:`fault_names` and add one ``fault_<name>`` column each.
    Any exception inside a cycle: ``safe_output()``, the loop stops, ``error`` tells what and where.
    ``stop()`` (safe from a signal handler) finishes the current cycle, then ``safe_output()`` and close.

Record
    The recorded columns are declared once, in order, with the expression each one records and its meaning
    (``LEAD_SPEC``, the pipeline's ``columns``, the backend's ``extra_columns``, ``DIAG_SPEC``, one 0/1 column
    per named fault, ``IO_COLUMNS``). The record stage is compiled from that specification when the loop is
    built: the row is packed in place into the ring's next slot (one precompiled ``struct.pack_into`` per run
    of columns), and the per-stage timing statistics are updated inline.

Nothing in the cycle logs, blocks (beyond the pacing wait) or keeps allocating: the row goes straight into the
preallocated :class:`~presscontrol.record.RingBuffer`, the statistics are preallocated histograms.

The pipeline (``presscontrol.control.pipeline``) is anything with ``columns``, ``values`` (a list updated in
place), ``reset(t_s, x1_m, p1_pa, p2_pa)``, ``estimate(t_s, dt_s, x1_m, p1_pa, p2_pa)``, ``reference(t_s)``,
``control(dt_s) -> u_v``, ``limit(u_v) -> u_v`` and optionally ``publish(u_ctrl_v, u_v)`` which
refreshes ``values`` after limit. ``t_s`` is the loop's time since :meth:`RtLoop.run`
started; the pipeline's reference starts at the ``t_s`` given to ``reset`` (the enable cycle).

A backend may offer extra recorded signals (``extra_columns`` and an in-place ``extra_values`` list), e.g.
the in-process simulator's true state.

The loop's own leading columns are this cycle's readings ``x1_m``, ``p1_pa``, ``p2_pa``, the command
``u_v`` and ``force_n`` = A1 p1 - A2 p2 of these readings (:func:`presscontrol.hydraulics.hydraulic_force_n`
with the areas of the pipeline's ``model``; NaN for a pipeline without one), recorded every cycle, enabled
or not (docs/signals.md).
"""

from __future__ import annotations

import math
import operator
import signal
import struct
import traceback
from typing import Callable, Sequence

from presscontrol.hydraulics import hydraulic_force_n
from presscontrol.io.base import (
    ST_CLOSED,
    ST_DEVICE_FAULT,
    ST_NO_NEW_DATA,
    ST_STALE,
    ST_TX_FAILED,
    Feedback,
    Health,
)
from presscontrol.record import RingBuffer
from presscontrol.rt.clock import MonotonicClock
from presscontrol.rt.params import LoopParams
from presscontrol.rt.stats import TimingStat, add_source
from presscontrol.safety.faults import DAEMON_FAULT_NAMES as _DAEMON_NAMES
from presscontrol.safety.faults import SAFETY_FAULT_NAMES as _SAFETY_NAMES

STAGES = ("read", "estimate", "supervise", "reference", "control", "limit", "write", "record")

# ---- fault bits (latched; ``fault_bits`` column). Bits 16 and up are for external monitors.
FEEDBACK_LOST = 1 << 0        # no fresh sensor sample for feedback_timeout_cycles (or ST_STALE, or none at start-up)
MEASUREMENT_INVALID = 1 << 1  # sample not valid, non-finite, or outside the transducer range
BUS_OFF = 1 << 2              # the CAN controller is bus-off
DEVICE_FAULT = 1 << 3         # EMCY / device not operational (ST_DEVICE_FAULT)
IO_CLOSED = 1 << 4            # the backend reports it is not open
COMMAND_LOST = 1 << 5         # command_fail_cycles consecutive failed sends
CONTROL_INVALID = 1 << 6      # the pipeline produced a non-finite command or the controller flagged input_fault
LOOP_OVERRUN = 1 << 7         # one overrun skipped >= overrun_fault_slots slots
EXCEPTION = 1 << 8            # an exception inside a cycle (the loop stopped)
BUS_PASSIVE = 1 << 9          # the CAN controller is error-passive (error frames: its error counters passed 127)
PERMISSIVE_LOST = 1 << 10     # the I/O node's permissive input (e-stop chain) is open (Health.permissive = 0)
MONITOR_BASE = 1 << 16

FAULT_NAMES = {
    FEEDBACK_LOST: "FEEDBACK_LOST",
    MEASUREMENT_INVALID: "MEASUREMENT_INVALID",
    BUS_OFF: "BUS_OFF",
    DEVICE_FAULT: "DEVICE_FAULT",
    IO_CLOSED: "IO_CLOSED",
    COMMAND_LOST: "COMMAND_LOST",
    CONTROL_INVALID: "CONTROL_INVALID",
    LOOP_OVERRUN: "LOOP_OVERRUN",
    EXCEPTION: "EXCEPTION",
    BUS_PASSIVE: "BUS_PASSIVE",
    PERMISSIVE_LOST: "PERMISSIVE_LOST",
}


#: names of monitor bits (>= MONITOR_BASE): the safety monitors' (presscontrol.safety.faults) and any given
#: to ``register_fault_names`` or ``RtLoop(monitor_names=...)``
MONITOR_NAMES: dict[int, str] = {}


def register_fault_names(names) -> None:
    """Name monitor bits (``{bit: NAME}``) for :func:`fault_names`; bits below MONITOR_BASE are refused, and so
    is a second name for a bit already named (a monitor must not rename, e.g., a safety monitor's bit)."""
    for b, n in dict(names).items():
        if int(b) < MONITOR_BASE or FAULT_NAMES.get(int(b), n) != n:
            raise ValueError(f"monitor fault bit {b:#x} ({n}) is not a free monitor bit (>= MONITOR_BASE)")
        if MONITOR_NAMES.get(int(b), str(n)) != str(n):
            raise ValueError(f"monitor fault bit {b:#x} is named {MONITOR_NAMES[int(b)]} already, not {n}")
        MONITOR_NAMES[int(b)] = str(n)


def fault_names(bits: int) -> list[str]:
    """Names of the set fault bits (``MONITOR_<n>`` for external monitors' unnamed bits)."""
    bits = int(bits)
    out = []
    for i in range(32):
        b = 1 << i
        if bits & b:
            out.append(FAULT_NAMES.get(b) or MONITOR_NAMES.get(b) or (f"MONITOR_{i - 16}" if b >= MONITOR_BASE else f"BIT_{i}"))
    return out


# ---- what the record stage writes: (column, expression, meaning), in the order of the row. The expressions
# are over the record stage's inputs (RECORD_INPUTS: the cycle's locals, ``self`` the loop) and the stage
# times it computes (t_<stage> in us, ``c_us`` = read..write); the stage is compiled from these tables once
# per loop (:meth:`RtLoop._compile_record`), so a column's name and its value are declared side by side.
LEAD_SPEC = (
    ("t_s", "t_s", "the loop's time since run() started [s] (bus pacing: the device's sample time)"),
    ("x1_m", "x1", "the measured position [m]"),
    ("p1_pa", "p1", "the measured cap-side pressure [Pa]"),
    ("p2_pa", "p2", "the measured rod-side pressure [Pa]"),
    ("u_v", "u", "the valve command written [V] (0 while not enabled or a fault forces safe outputs)"),
    ("force_n", "hydraulic_force_n(p1, p2, self._a1, self._a2)",
     "the hydraulic force A1 p1 - A2 p2 of the measured pressures [N] (the model's formula, written once)"),
)
# the pipeline's columns, then the backend's extra_columns, follow the lead columns; then
DIAG_SPEC = (
    ("period_us", "dt_s * 1e6", "the measured period, wake-up to wake-up [us]"),
    ("lateness_us", "lateness_s * 1e6", "the wake-up after the deadline [us] (bus pacing: 0)"),
    ("compute_us", "c_us", "read..write of this cycle [us]"),
    ("t_read_us", "t_read", "the read stage [us]"),
    ("t_estimate_us", "t_estimate", "the estimate stage [us]"),
    ("t_supervise_us", "t_supervise", "the supervise stage [us]"),
    ("t_reference_us", "t_reference", "the reference stage [us]"),
    ("t_control_us", "t_control", "the control stage [us]"),
    ("t_limit_us", "t_limit", "the limit stage [us]"),
    ("t_write_us", "t_write", "the write stage [us]"),
    ("t_record_us", "self._t_record_prev_us", "the record stage of the PREVIOUS cycle [us] (this one's is not over)"),
    ("overruns", "self.overruns", "overruns so far"),
    ("missed_slots", "self.missed_slots", "slots skipped so far"),
    ("bus_timeouts", "self.bus_timeouts", "bus pacing: waits for the sensor frame that timed out, so far"),
    ("fb_age_s", "fb.age_s", "the age of the sample used [s]"),
    ("fb_fresh", "1.0 if fresh else 0.0", "1: a new sample this cycle"),
    ("fault_bits", "self.fault_bits", "the latched fault bits"),
    ("active_bits", "cond", "the fault conditions present this cycle"),
    ("enabled", "1.0 if run else 0.0", "1: closed loop (enabled, no fault forcing safe outputs)"),
    ("holding_valve_open", "1.0 if hold else 0.0", "1: the holding valve commanded open"),
    ("dt_ctrl_us", "dt_ctrl * 1e6 if compute else 0.0", "the period the pipeline integrated over [us] (0: it did not run)"),
)
# then one 0/1 column per named fault (FAULT_COLUMNS, then the monitors' fault_<name>), then IO_COLUMNS
#: what the compiled record stage is called with (the cycle's locals)
RECORD_INPUTS = ("self", "backend", "pipe", "fb", "t_s", "x1", "p1", "p2", "u", "dt_s", "lateness_s",
                 "t0", "t1", "t2", "t3", "t4", "t5", "t6", "t7", "fresh", "cond", "run", "hold", "compute", "dt_ctrl")
LEAD_COLUMNS = tuple(c for c, _, _ in LEAD_SPEC)
STAGE_COLUMNS = tuple(f"t_{s}_us" for s in STAGES)
DIAG_COLUMNS = tuple(c for c, _, _ in DIAG_SPEC)
# one 0/1 column per named fault of the loop (latched), e.g. fault_feedback_lost
FAULT_BITS = tuple(sorted(FAULT_NAMES))
FAULT_COLUMNS = tuple("fault_" + FAULT_NAMES[b].lower() for b in FAULT_BITS)
IO_COLUMNS = tuple("io_" + n for n in Health.NAMES)

# ---- lifecycle states (``RtLoop.state``; see the module docstring)
DISABLED, ENABLING, ACTIVE, HOLDING, FAULT = range(5)
LIFECYCLE = ("DISABLED", "ENABLING", "ACTIVE", "HOLDING", "FAULT")

#: the loop's own signals a monitor may read (the first entries of the signal vector), this cycle's unless
#: said otherwise: loop time [s], cycle number, the measurement (x1 [m], p1/p2 [Pa]), fresh and valid (0/1),
#: closed loop (enabled, 0/1: ACTIVE or HOLDING at the start of the cycle), the previous cycle's command u_v [V]
#: and the faults latched before this cycle's supervise stage (fault_bits)
LOOP_SIGNALS = ("t_s", "cycle", "x1_m", "p1_pa", "p2_pa", "fresh", "valid", "enabled", "u_v", "fault_bits")
BoundaryHook = Callable[["RtLoop"], None]

assert DIAG_COLUMNS[3 : 3 + len(STAGES)] == STAGE_COLUMNS, "DIAG_SPEC: one t_<stage>_us column per stage, in order"


#: functions a record expression may call (besides the record stage's inputs)
_RECORD_FUNCTIONS = frozenset({"hydraulic_force_n"})


def _checked(expr: str, column: str, known) -> str:
    """A record expression that compiles and reads only the record stage's inputs (caught at import)."""
    import ast

    names = {n.id for n in ast.walk(ast.parse(expr, mode="eval")) if isinstance(n, ast.Name)}
    if not names <= set(known):
        raise ValueError(f"record column {column!r}: {expr!r} reads {sorted(names - set(known))}, not a record input")
    return f"({expr})"


class RtLoop:
    """The cycle. Build it, then :meth:`run` it in the one thread of the RT process.

    ``monitors``: declared monitors (module docstring, Monitors), run in the supervise stage after the loop's
    own checks; they follow the cycle's rules (no allocation, no I/O). ``boundary``: hooks ``hook(loop)`` run
    at the cycle boundary (the mode manager: operator commands, reference changes, status).
    ``x1_range_m``/``p_range_pa``: what a valid reading may be.
    ``recorder``: a RingBuffer with :meth:`columns` (or None: one with ``ring_capacity_cycles`` rows).
    ``on_enable(loop)``: called once in the enable cycle right after ``pipeline.reset`` (e.g. ``hold()``).
    """

    def __init__(
        self,
        backend,
        pipeline,
        params: LoopParams | None = None,
        *,
        clock=None,
        recorder: RingBuffer | None = None,
        ring_capacity: int | None = None,
        monitors: Sequence = (),
        auto_enable: bool = False,
        x1_range_m: tuple[float, float] = (-math.inf, math.inf),
        p_range_pa: tuple[float, float] = (-math.inf, math.inf),
        close_backend: bool = True,
        on_enable: Callable[["RtLoop"], None] | None = None,
        monitor_names: dict[int, str] | None = None,
        hold_mask: int = 0,
        boundary: Sequence[BoundaryHook] = (),
    ):
        p = params or LoopParams()
        self.params = p
        self.backend = backend
        self.pipeline = pipeline
        self.clock = clock if clock is not None else MonotonicClock(spin_s=p.spin_us * 1e-6)
        self.auto_enable = bool(auto_enable)
        self.boundary = tuple(boundary)
        self.close_backend = bool(close_backend)
        self.on_enable = on_enable
        # monitor bits with names get their own fault_<name> column; bits in hold_mask latch without forcing
        # safe outputs (the monitor asked the pipeline to hold): closed loop goes on while no other bit is latched
        mnames = dict(monitor_names or {})
        for mon in monitors:
            mnames.update(getattr(mon, "names", {}) or {})
        register_fault_names(mnames)
        self._mon_bits = tuple(sorted(mnames))
        self._mon_cols = tuple("fault_" + mnames[b].lower() for b in self._mon_bits)
        self.hold_mask = int(hold_mask) & ~(MONITOR_BASE - 1)
        self._force_mask = ~self.hold_mask
        # plain copies of the settings (never the record inside the cycle)
        self.period_s = 1.0 / p.rate_hz
        self.bus_pacing = p.pacing == "bus"
        self.bus_timeout_s = float(p.bus_timeout_s)
        self.overrun_after_s = (p.overrun_threshold_us * 1e-6) if p.overrun_threshold_us > 0.0 else self.period_s
        self.overrun_fault_slots = int(p.overrun_fault_slots)
        self.feedback_timeout_cycles = int(p.feedback_timeout_cycles)
        self._arm_age_s = self.feedback_timeout_cycles * self.period_s   # the oldest sample that may arm
        self.command_fail_cycles = int(p.command_fail_cycles)
        self.settle_cycles = int(p.settle_cycles)
        self.startup_timeout_s = float(p.startup_timeout_s)
        self.x1_lo, self.x1_hi = float(x1_range_m[0]), float(x1_range_m[1])
        self.p_lo, self.p_hi = float(p_range_pa[0]), float(p_range_pa[1])
        model = getattr(pipeline, "model", None)
        self._a1 = float(getattr(model, "A1", math.nan))   # piston areas of the recorded force_n
        self._a2 = float(getattr(model, "A2", math.nan))

        # columns: ours, the pipeline's (ours win a name clash), the backend's extras, diagnostics, io health
        taken = set(LEAD_COLUMNS) | set(DIAG_COLUMNS) | set(FAULT_COLUMNS) | set(self._mon_cols) | set(IO_COLUMNS)
        pcols = tuple(getattr(pipeline, "columns", ()))
        self._pipe_idx = tuple(i for i, c in enumerate(pcols) if c not in taken)
        self._pipe_cols = tuple(pcols[i] for i in self._pipe_idx)
        taken |= set(self._pipe_cols)
        ecols = tuple(getattr(backend, "extra_columns", ()) or ())
        clash = [c for c in ecols if c in taken]
        if clash:
            raise ValueError(f"backend extra_columns clash with the loop's columns: {clash}")
        self._extra_cols = ecols
        self.columns = LEAD_COLUMNS + self._pipe_cols + ecols + DIAG_COLUMNS + FAULT_COLUMNS + self._mon_cols + IO_COLUMNS
        if recorder is None:
            recorder = RingBuffer(self.columns, int(ring_capacity or p.ring_capacity_cycles))
        elif tuple(recorder.columns) != self.columns:
            raise ValueError("recorder columns differ from RtLoop.columns")
        self.ring = recorder
        self._fault_masks = FAULT_BITS + self._mon_bits
        # the pipeline updates ``values`` in its step(); calling the stages one by one, the loop asks it to
        # publish them after limit (``publish(u_ctrl, u_v)``)
        self._publish = getattr(pipeline, "publish", None)
        self._pipe_columns = pcols
        self.monitors = monitors

        self.stats = {s: TimingStat(s) for s in STAGES}
        self.lateness = TimingStat("lateness")
        self.compute = TimingStat("compute")
        self.period = TimingStat("period")
        self.fb = Feedback()
        self._record = self._compile_record()
        # the rehearsal (LoopParams.rehearse): a private copy of the pipeline run in the spin window
        self._shadow = None
        copy_of = getattr(pipeline, "rehearsal_copy", None)
        if p.rehearse and copy_of is not None and not self.bus_pacing and p.spin_us > 0.0:
            try:
                self._shadow = copy_of()
            except Exception:  # noqa: BLE001 - a pipeline that cannot be copied is run without rehearsal
                self._shadow = None
        self._reset_state()

    def _compile_record(self):
        """The record stage, compiled from LEAD_SPEC, the pipeline's and the backend's columns, DIAG_SPEC, the
        fault columns and IO_COLUMNS: the row is packed in place into the ring's next slot, one precompiled
        ``struct.pack_into`` per run of columns (its values passed as plain arguments or as one sequence: no
        per-column stores, no list built), then the timing statistics (inline TimingStat.add). Called as
        ``self._record(<RECORD_INPUTS>)``."""
        ns = {"health_get": operator.attrgetter(*Health.NAMES), "hydraulic_force_n": hydraulic_force_n}
        stamps = [f"t{k}" for k in range(len(STAGES))]  # t0 .. t7: the start of each stage, t7 the end of write
        body = [f"t_{st} = ({stamps[k + 1]} - {stamps[k]}) * 1e6" for k, st in enumerate(STAGES[:-1])]
        body.append(f"c_us = ({stamps[-1]} - {stamps[0]}) * 1e6")
        known = set(RECORD_INPUTS) | {f"t_{st}" for st in STAGES[:-1]} | {"c_us"} | _RECORD_FUNCTIONS
        body += ["ring = self.ring", "data = ring.data", "off = ring.begin()"]
        col = 0  # the column the next run starts at

        def run(n, args, star=None):
            """pack n columns at ``col``: the scalar expressions ``args``, or the sequence ``star``"""
            nonlocal col
            name = f"pack{len([k for k in ns if k.startswith('pack')])}"
            ns[name] = struct.Struct("<" + "d" * n).pack_into
            at = f"off + {8 * col}" if col else "off"
            body.append(f"{name}(data, {at}, {', '.join(args) if star is None else '*' + star})")
            col += n

        run(len(LEAD_SPEC), [_checked(e, c, known) for c, e, _ in LEAD_SPEC])
        if self._pipe_cols:
            body.append("vals = pipe.values")
            idx = self._pipe_idx
            k = 0
            while k < len(idx):  # contiguous runs of the pipeline's values (its u_v is the loop's)
                j = k
                while j + 1 < len(idx) and idx[j + 1] == idx[j] + 1:
                    j += 1
                whole = idx[k] == 0 and j == len(idx) - 1 and len(idx) == len(getattr(self.pipeline, "columns", ()))
                run(j - k + 1, None, "vals" if whole else f"vals[{idx[k]}:{idx[j] + 1}]")
                k = j + 1
        if self._extra_cols:
            run(len(self._extra_cols), None, "backend.extra_values")
        run(len(DIAG_SPEC), [_checked(e, c, known) for c, e, _ in DIAG_SPEC])
        # the fault columns change only when a fault latches or is reset: their packed bytes are kept
        nf = len(self._fault_masks)
        body += ["if self.fault_bits != self._row_fault_bits:", "    self._set_fault_row()",
                 f"data[off + {8 * col}:off + {8 * (col + nf)}] = self._fault_row"]
        col += nf
        run(len(IO_COLUMNS), None, "health_get(backend.health)")
        assert col == len(self.columns), (col, len(self.columns))
        body.append("ring.commit()")
        timed = [(f"s_{st}", f"t_{st}") for st in STAGES[:-1]] + [
            ("s_compute", "c_us"), ("s_lateness", "lateness_s * 1e6"), ("s_period", "dt_s * 1e6")]
        stats = [self.stats[st] for st in STAGES[:-1]] + [self.compute, self.lateness, self.period]
        for (name, v), stat in zip(timed, stats):
            ns[name] = stat
            ns["b" + name] = stat.bins
            if not v.isidentifier():
                body.append(f"v = {v}")
                v = "v"
            body += add_source(name, "b" + name, v).splitlines()
        body.append("self.cycle += 1")
        src = f"def record({', '.join(RECORD_INPUTS)}):\n" + "".join(f"    {line}\n" for line in body)
        self._record_source = src  # for the curious: what the record stage runs
        exec(compile(src, f"<RtLoop record stage: {len(self.columns)} columns>", "exec"), ns)
        return ns["record"]

    def _set_fault_row(self) -> None:
        """The fault columns' values (0/1 per named bit) for the latched bits; the record stage calls it
        only when ``fault_bits`` changed."""
        fbits = self.fault_bits
        self._fault_row = struct.pack(f"<{len(self._fault_masks)}d", *(1.0 if fbits & b else 0.0 for b in self._fault_masks))
        self._row_fault_bits = fbits

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        self.cycle = 0
        self.t_s = 0.0
        self.dt_s = self.period_s
        self.u_v = 0.0
        self.holding_valve_open = False
        self.state = ENABLING if self.auto_enable else DISABLED
        self.arm_cycle = -1           # the cycle the feedback armed (the first live, valid sample); -1: not yet
        self.fault_bits = 0           # latched
        self.active_bits = 0          # conditions present this cycle
        self.first_fault_cycle = -1
        self.first_fault_t_s = math.nan
        self.settle_count = 0         # consecutive cycles of valid, fresh feedback without a condition
        self.stale_cycles = 0
        self.tx_fail_cycles = 0
        self.overruns = 0
        self.missed_slots = 0
        self.max_missed_in_one = 0
        self.bus_timeouts = 0
        self.enable_t_s = math.nan
        self.enable_cycle = -1
        self.error: BaseException | None = None
        self.error_text = ""
        self.error_stage = ""
        self.stage = ""
        self._stop = False
        self._t_record_prev_us = 0.0
        self._row_fault_bits = -1
        self._fault_row = bytes(8 * len(self._fault_masks))
        self._shadow_enable = -2   # the enable cycle the rehearsal's copy was last reset for
        self.rehearsals = 0
        self._t_used = 0.0
        self._u_last = 0.0
        self._t_bus = -self.period_s
        self._seq_prev = self.fb.seq

    @property
    def enabled(self) -> bool:
        """Closed loop: ``ACTIVE`` or ``HOLDING``."""
        return self.state == ACTIVE or self.state == HOLDING

    @property
    def armed(self) -> bool:
        """The feedback has armed (the first live, valid, fresh sample has arrived)."""
        return self.arm_cycle >= 0

    @property
    def state_name(self) -> str:
        return LIFECYCLE[self.state]

    @property
    def active(self) -> bool:
        """Closed loop: enabled and no latched fault."""
        return self.state == ACTIVE

    @property
    def holding_fault(self) -> bool:
        """Closed loop holding after a fault whose reaction is ``controlled_stop`` (only hold_mask bits latched)."""
        return self.state == HOLDING

    # ------------------------------------------------------------------ monitors (bound when built)
    @property
    def monitors(self) -> tuple:
        """The declared monitors, in the order they run. Setting it (outside the cycle) binds them again."""
        return self.monitor_objects

    @monitors.setter
    def monitors(self, monitors) -> None:
        self._bind_monitors(tuple(monitors), self._pipe_columns)

    def _bind_monitors(self, monitors, pcols) -> None:
        """The signal vector and each monitor's slots in it; a missing input name fails here, naming it.

        The vector: the loop's own signals, then the pipeline values some monitor reads, then the health
        fields some monitor reads (each group contiguous, so that one C call per group fills it)."""
        from presscontrol.errors import ConfigError

        pipe_idx = {c: i for i, c in enumerate(pcols) if c not in LOOP_SIGNALS}
        io_names = {"io_" + n: n for n in Health.NAMES}
        available = list(LOOP_SIGNALS) + list(pipe_idx) + list(io_names)
        known = set(available)
        claimed = 0
        used_pipe: list[str] = []
        used_io: list[str] = []
        for mon in monitors:
            who = getattr(mon, "name", None) or type(mon).__name__
            if not hasattr(mon, "check") or not hasattr(mon, "bind"):
                raise TypeError(f"monitor {who!r} must declare inputs and bits and offer bind(slots, read) and check(sig) "
                                "(a monitor never gets the loop: presscontrol.safety.FunctionMonitor wraps a function)")
            inputs = tuple(getattr(mon, "inputs", None) or ())
            missing = [n for n in inputs if n not in known]
            if missing:
                raise ConfigError([(f"monitor {who} input", n, "a signal of the loop: " + ", ".join(available))
                                   for n in missing])
            bits = int(getattr(mon, "bits", 0))
            if bits & (MONITOR_BASE - 1):
                raise ValueError(f"monitor {who!r} declares loop bits {bits & (MONITOR_BASE - 1):#x}: a monitor may set bits >= MONITOR_BASE only")
            if bits & claimed:
                raise ValueError(f"monitor {who!r} declares fault bits {fault_names(bits & claimed)} another monitor sets")
            claimed |= bits
            for n in inputs:
                if n in pipe_idx and n not in used_pipe:
                    used_pipe.append(n)
                elif n in io_names and n not in used_io:
                    used_io.append(n)
        names = list(LOOP_SIGNALS) + used_pipe + used_io
        index = {n: k for k, n in enumerate(names)}
        self.signal_names = tuple(names)
        self.sig = [0.0] * len(names)
        mons = []
        for mon in monitors:
            slots = tuple(index[n] for n in (getattr(mon, "inputs", None) or ()))
            if len(slots) > 1:
                read = operator.itemgetter(*slots)      # one C call: the tuple of the inputs' values
            elif slots:
                k0 = slots[0]
                read = lambda sig, k0=k0: (sig[k0],)  # noqa: E731
            else:
                read = lambda sig: ()  # noqa: E731
            mon.bind(slots, read)
            mons.append((mon.check, int(getattr(mon, "bits", 0))))
        self._checks = tuple(mons)
        self.monitor_objects = tuple(monitors)
        # copied each cycle, only what some monitor reads: [a:b] from pipeline.values, [b:c] from the health
        a = len(LOOP_SIGNALS)
        b = a + len(used_pipe)
        self._sig_pipe_at, self._sig_pipe_end, self._sig_io_end = a, b, len(names)
        pi = [pipe_idx[n] for n in used_pipe]
        self._sig_pipe_get = operator.itemgetter(*pi) if len(pi) > 1 else None
        self._sig_pipe_one = pi[0] if len(pi) == 1 else -1
        hn = [io_names[n] for n in used_io]
        self._sig_io_get = operator.attrgetter(*hn) if len(hn) > 1 else None
        self._sig_io_one = hn[0] if len(hn) == 1 else ""

    # ------------------------------------------------------------------ operator-side calls (outside the cycle)
    def stop(self) -> None:
        """Ask the loop to stop after the current cycle (safe to call from a signal handler)."""
        self._stop = True

    def enable(self) -> bool:
        """Request closed loop (``DISABLED`` -> ``ENABLING``): taken at the first cycle where the feedback is
        armed, settled and no fault is latched (the pipeline is reset from that cycle's sample; the holding
        valve opens). Ignored (False) while a fault is latched; True when enabling or enabled."""
        if self.state == DISABLED:
            self.state = ENABLING
        return self.state != FAULT

    def disable(self) -> None:
        """Outputs safe from the next cycle on: ``DISABLED`` (``FAULT`` while a fault is latched)."""
        self.state = FAULT if self.fault_bits else DISABLED

    def reset_faults(self) -> int:
        """Clear the latched faults whose cause is gone (``active_bits`` of the last cycle). Returns the bits
        still latched. With none left the loop is ``DISABLED`` (from ``FAULT``) until enabled again."""
        self.fault_bits &= self.active_bits
        if not self.fault_bits:
            self.first_fault_cycle = -1
            self.first_fault_t_s = math.nan
            if self.state == HOLDING:
                self.state = ACTIVE       # the hold reaction's faults are gone: closed loop without a fault
            elif self.state == FAULT:
                self.state = DISABLED
        return self.fault_bits

    def latch_now(self, bits: int) -> None:
        """Latch faults found outside the stages (the mode manager's, e.g. pressd's SUPERVISOR_LOST) with the
        same effect as between cycles: forcing ones write valve null + holding valve closed at once."""
        self._latch_between_cycles(int(bits))

    def _latch(self, bits: int) -> None:
        if bits & ~self.fault_bits:
            if not self.fault_bits:
                self.first_fault_cycle = self.cycle
                self.first_fault_t_s = self.t_s
            self.fault_bits |= bits
            st = self.state
            if (st == ACTIVE or st == HOLDING) and not (self.fault_bits & self._force_mask):
                self.state = HOLDING      # every latched bit reacts 'controlled_stop': closed loop goes on
            else:
                self.state = FAULT        # outputs safe; a pending enable is dropped

    def _latch_between_cycles(self, bits: int) -> None:
        """Latch a fault found outside the cycle (the pacing's missed-slot check) and, when its
        reaction forces the outputs, write valve null and the holding valve closed at once: the next cycle's
        limit stage would do it one period later, and until then the stalled cycle's command would stand (and
        ``u_v`` in the status would still show it next to the latched fault)."""
        self._latch(bits)
        if self.fault_bits & self._force_mask and (self.u_v != 0.0 or self.holding_valve_open):
            self.u_v = 0.0
            self._u_last = 0.0
            self.holding_valve_open = False
            self.backend.write(0.0, False)

    def _rehearse(self) -> None:
        """In the spin window before a deadline (timer pacing): run estimate..limit once on the pipeline's
        private copy (``rehearsal_copy()``), fed the last sample and the next cycle's time, while closed loop
        computes. Its results are thrown away; it only brings the cycle's code and the interpreter's state
        for it into the caches, which a sleep of most of a period has emptied (the read..write time after a
        sleep is about twice the hot one on these VMs; benchmarks/bench_loop.py). The copy is reset from the
        measurement at each enable. If it ever raises, rehearsals stop; the cycle is not concerned."""
        sh = self._shadow
        if sh is None or not self.enabled or self.fault_bits & self._force_mask:
            return
        fb = self.fb
        T = self.period_s
        t = self.t_s + T
        try:
            if self._shadow_enable != self.enable_cycle:
                self._shadow_enable = self.enable_cycle
                sh.reset(t, fb.x1_m, fb.p1_pa, fb.p2_pa)
            sh.estimate(t, T, fb.x1_m, fb.p1_pa, fb.p2_pa)
            sh.reference(t)
            u = sh.control(T)
            sh.publish(u, sh.limit(u))
            self.rehearsals += 1
        except Exception:  # noqa: BLE001 - a rehearsal never disturbs the loop
            self._shadow = None

    def _overrun(self, late_s: float, missed: int) -> None:
        """The overrun accounting of both pacing modes: a cycle that ended (timer) or a sample that arrived
        (bus) ``late_s`` after its slot is an overrun when that is more than the threshold; ``missed`` slots
        were skipped (timer: to the first deadline still ahead; bus: the device's samples in between).
        ``overrun_fault_slots`` of them in one go latch LOOP_OVERRUN, and its null write goes out at once."""
        if late_s > self.overrun_after_s:
            self.overruns += 1
        if missed > 0:
            self.missed_slots += missed
            if missed > self.max_missed_in_one:
                self.max_missed_in_one = missed
            if self.overrun_fault_slots and missed >= self.overrun_fault_slots:
                self._latch_between_cycles(LOOP_OVERRUN)

    # ------------------------------------------------------------------ the cycle
    def run(self, duration_s: float | None = None, max_cycles: int | None = None) -> dict:
        """Run cycles until ``stop()``, ``max_cycles`` cycles, or ``duration_s`` of closed loop (counted from
        the enable; a loop that never enables stops after startup_timeout_s + settle + duration_s). Then
        ``safe_output()`` and (``close_backend``) ``close()``. Returns :meth:`summary`."""
        self._reset_state()
        clock = self.clock
        now = clock.now
        backend = self.backend
        T = self.period_s
        bus = self.bus_pacing
        overrun_after = self.overrun_after_s
        check_after = min(overrun_after, T)  # timer pacing: below this a cycle neither overran nor missed a slot
        limit_cycles = max_cycles if max_cycles is not None else -1
        give_up_s = math.inf
        if duration_s is not None:
            give_up_s = self.startup_timeout_s + self.settle_cycles * T + duration_s
        t_start = now()
        deadline = t_start
        prev_wake = t_start - T
        step = self.step_cycle
        rehearse = self._rehearse if self._shadow is not None else None
        try:
            while not self._stop:
                if bus:
                    if not backend.wait_feedback(self.bus_timeout_s):
                        self.bus_timeouts += 1
                    wake = now()
                    late = 0.0
                    dt = wake - prev_wake
                    if dt - T > overrun_after:
                        # the sample came late: the device's samples in between were missed
                        self._overrun(dt - T, int(dt / T + 0.5) - 1)
                else:
                    wake = clock.sleep_until(deadline, rehearse)
                    late = wake - deadline
                    dt = wake - prev_wake
                    # woke so late that the slots missed already reach the fault (the check after the cycle
                    # counts them): latch now, null at once, so that the cycle neither writes a command
                    # integrated over the stall nor reports the fault next to the old command
                    if self.overrun_fault_slots and late > self.overrun_fault_slots * T:
                        self._latch_between_cycles(LOOP_OVERRUN)
                prev_wake = wake
                step(wake - t_start, wake, dt, late)
                if not bus:
                    end = now()
                    over = end - deadline
                    deadline += T
                    if over > check_after:
                        # the cycle ended late: skip the slots already past, to the first deadline ahead
                        n = int(math.ceil((end - deadline) / T)) if end > deadline else 0
                        deadline += n * T
                        self._overrun(over, n)
                if self.cycle == limit_cycles:
                    break
                if duration_s is not None:
                    if self.enabled or self.fault_bits:
                        if self.enable_cycle >= 0 and self.t_s - self.enable_t_s + T >= duration_s - 0.5 * T:
                            break
                    if self.t_s >= give_up_s:
                        break
        except BaseException as exc:  # noqa: BLE001 - never leave a valve command standing
            self.error = exc
            self.error_stage = self.stage
            self.error_text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
            self._latch(EXCEPTION)
            if not isinstance(exc, Exception):
                self._finish()
                raise
        self._finish()
        return self.summary()

    def _finish(self) -> None:
        self.u_v = 0.0
        self.holding_valve_open = False
        try:
            self.backend.safe_output()
        except Exception:  # noqa: BLE001 - a shutdown path must not fail
            pass
        if self.close_backend:
            try:
                self.backend.close()
            except Exception:  # noqa: BLE001
                pass

    def step_cycle(self, t_s: float, t_now: float, dt_s: float, lateness_s: float) -> None:
        """One cycle at loop time ``t_s`` [s] (``t_now``: the clock's absolute time, passed to
        ``backend.read``), measured period ``dt_s`` and wake-up lateness ``lateness_s``."""
        now = self.clock.now
        backend = self.backend
        pipe = self.pipeline
        fb = self.fb
        self.t_s = t_s
        self.dt_s = dt_s
        t0 = now()

        # ---- read
        self.stage = "read"
        st = backend.read(t_now, fb)
        fresh = fb.fresh and not (st & ST_NO_NEW_DATA)
        if self.bus_pacing:
            # the device's sampling is the time base: T per sample since the previous cycle
            dseq = fb.seq - self._seq_prev
            self._seq_prev = fb.seq
            t_s = self._t_bus + (self.period_s * dseq if (fresh and dseq > 0) else dt_s)
            self._t_bus = t_s
            self.t_s = t_s
        # the period the pipeline integrates with: since the sample it last used
        dt_ctrl = t_s - self._t_used
        t1 = now()

        # ---- estimate (fresh samples only: an old one would read as standstill)
        self.stage = "estimate"
        x1 = fb.x1_m
        p1 = fb.p1_pa
        p2 = fb.p2_pa
        if fresh and (self.state == ACTIVE or self.state == HOLDING):
            pipe.estimate(t_s, dt_ctrl, x1, p1, p2)
        t2 = now()

        # ---- supervise
        self.stage = "supervise"
        cond = 0
        if fresh:
            self.stale_cycles = 0
        else:
            self.stale_cycles += 1
            if self.stale_cycles >= self.feedback_timeout_cycles:
                cond |= FEEDBACK_LOST
        if st & ST_STALE:
            cond |= FEEDBACK_LOST
        s = x1 + p1 + p2
        valid = fb.valid and s - s == 0.0 and self.x1_lo <= x1 <= self.x1_hi and self.p_lo <= p1 <= self.p_hi and self.p_lo <= p2 <= self.p_hi
        if not valid:
            cond |= MEASUREMENT_INVALID
        if st & ST_DEVICE_FAULT:
            cond |= DEVICE_FAULT
        if st & ST_CLOSED:
            cond |= IO_CLOSED
        health = backend.health
        if health.bus_off:
            cond |= BUS_OFF
        if health.error_passive:
            cond |= BUS_PASSIVE
        if not health.permissive:
            cond |= PERMISSIVE_LOST
        if self.tx_fail_cycles >= self.command_fail_cycles:
            cond |= COMMAND_LOST
        state = self.state
        closed = state == ACTIVE or state == HOLDING
        if self._checks:
            sig = self.sig
            sig[0] = t_s
            sig[1] = self.cycle
            sig[2] = x1
            sig[3] = p1
            sig[4] = p2
            sig[5] = 1.0 if fresh else 0.0
            sig[6] = 1.0 if fb.valid else 0.0
            sig[7] = 1.0 if closed else 0.0
            sig[8] = self.u_v
            sig[9] = self.fault_bits
            if self._sig_pipe_get is not None:  # the pipeline values and health fields some monitor reads
                sig[self._sig_pipe_at : self._sig_pipe_end] = self._sig_pipe_get(pipe.values)
            elif self._sig_pipe_one >= 0:
                sig[self._sig_pipe_at] = pipe.values[self._sig_pipe_one]
            if self._sig_io_get is not None:
                sig[self._sig_pipe_end : self._sig_io_end] = self._sig_io_get(health)
            elif self._sig_io_one:
                sig[self._sig_pipe_end] = getattr(health, self._sig_io_one)
            for check, mbits in self._checks:
                cond |= check(sig) & mbits
        self.active_bits = cond
        if self.arm_cycle < 0:
            # arm on a live sample only: one that arrived before the loop started (e.g. the device's
            # answer to NMT start) can be older than the feedback timeout, and arming on it would judge
            # the very next cycle stale and latch FEEDBACK_LOST before anything was ever commanded
            if fresh and valid and not cond and fb.age_s <= self._arm_age_s:
                self.arm_cycle = self.cycle
            elif t_s >= self.startup_timeout_s:
                self._latch(FEEDBACK_LOST | (cond & ~MEASUREMENT_INVALID))
        if cond and self.arm_cycle >= 0:
            new = cond & ~self.fault_bits
            if new and closed and new & self.hold_mask and not ((cond | self.fault_bits) & self._force_mask):
                # a fault reacting 'controlled_stop' latches: bring the reference to rest (once, on its edge)
                pipe.hold()
            self._latch(cond)
        # settle and enable
        if fresh and valid and not cond:
            self.settle_count += 1
        else:
            self.settle_count = 0
        if self.state == ENABLING and self.arm_cycle >= 0 and self.settle_count > self.settle_cycles:
            pipe.reset(t_s, x1, p1, p2)
            self._t_used = t_s
            dt_ctrl = self.period_s
            self._u_last = 0.0
            if self.on_enable is not None:
                self.on_enable(self)
            self.state = ACTIVE
            self.enable_t_s = t_s
            self.enable_cycle = self.cycle
        t3 = now()

        # ---- reference, control
        state = self.state
        run = state == ACTIVE or state == HOLDING
        compute = run and fresh
        self.stage = "reference"
        if compute:
            pipe.reference(t_s)
        t4 = now()
        self.stage = "control"
        bad = False
        if compute:
            u = pipe.control(dt_ctrl)
            self._t_used = t_s
            # a broken controller: a non-finite command, or its own input_fault flag (the Controller contract:
            # diag ends with input_fault; it returns 0 V for NaN inputs or a blown-up law, which must not
            # pass as a valid command with the holding valve open)
            ctrl = getattr(pipe, "controller", None)
            bad = u - u != 0.0 or (ctrl is not None and ctrl.diag[-1] != 0.0)
        else:
            u = self._u_last  # a cycle without a fresh sample (not yet FEEDBACK_LOST) repeats the last command
        t5 = now()

        # ---- limit: a latched fault (or not enabled) overrides the command: valve null, holding valve closed
        self.stage = "limit"
        if run:
            u_ctrl = u
            u = pipe.limit(u)
            if bad or u - u != 0.0:
                self._latch(CONTROL_INVALID)
                u = 0.0
                hold = False
            else:
                hold = True
            if compute and self._publish is not None:
                self._publish(u_ctrl, u)
        else:
            u = 0.0
            hold = False
        self.u_v = u
        self._u_last = u
        self.holding_valve_open = hold
        t6 = now()

        # ---- write
        self.stage = "write"
        wst = backend.write(u, hold)
        if wst & ST_TX_FAILED:
            self.tx_fail_cycles += 1
        else:
            self.tx_fail_cycles = 0
        t7 = now()

        # ---- record (compiled from the column specification: LEAD_SPEC, DIAG_SPEC, ...)
        self.stage = "record"
        self._record(self, backend, pipe, fb, t_s, x1, p1, p2, u, dt_s, lateness_s, t0, t1, t2, t3, t4, t5, t6, t7,
                     fresh, cond, run, hold, compute, dt_ctrl)
        t8 = now()
        self._t_record_prev_us = v = (t8 - t7) * 1e6
        self.stats["record"].add(v)
        # ---- the cycle boundary: the mode manager (operator commands, reference changes) acts here, after
        # write and record and before the next read, never inside a stage
        if self.boundary:
            self.stage = "boundary"
            for hook in self.boundary:
                hook(self)
        self.stage = ""

    # ------------------------------------------------------------------ results (off the hot path)
    def summary(self) -> dict:
        return {
            "cycles": self.cycle,
            "enabled_at_s": None if self.enable_cycle < 0 else self.enable_t_s,
            "enable_cycle": None if self.enable_cycle < 0 else self.enable_cycle,
            "overruns": self.overruns,
            "missed_slots": self.missed_slots,
            "max_missed_in_one": self.max_missed_in_one,
            "bus_timeouts": self.bus_timeouts,
            "fault_bits": self.fault_bits,
            "faults": fault_names(self.fault_bits),
            "first_fault_cycle": self.first_fault_cycle,
            "first_fault_t_s": None if self.first_fault_cycle < 0 else self.first_fault_t_s,
            "error": None if self.error is None else f"{type(self.error).__name__}: {self.error} (in stage {self.error_stage or '?'})",
            "lateness_us": self.lateness.summary(),
            "compute_us": self.compute.summary(),
            "period_us": self.period.summary(),
            "stages": {s: st.summary() for s, st in self.stats.items()},
            "ring_dropped": self.ring.dropped,
            "rehearsals": self.rehearsals,
        }


# the safety monitors' bits and pressd's own fault are named wherever fault_names() is used (the supervisor too)
register_fault_names(_SAFETY_NAMES)
register_fault_names(_DAEMON_NAMES)


def install_stop_handlers(loop: RtLoop, signals=(signal.SIGINT, signal.SIGTERM)) -> Callable[[], None]:
    """SIGINT/SIGTERM -> ``loop.stop()`` (the cycle finishes, then safe outputs). Returns a function that
    restores the previous handlers. Main thread only."""
    old = {}

    def handler(signum, frame):  # noqa: ARG001
        loop.stop()

    for s in signals:
        old[s] = signal.signal(s, handler)

    def restore():
        for s, h in old.items():
            signal.signal(s, h)

    return restore


__all__ = [
    "RtLoop",
    "STAGES",
    "FAULT_NAMES",
    "fault_names",
    "register_fault_names",
    "MONITOR_NAMES",
    "install_stop_handlers",
    "FEEDBACK_LOST",
    "MEASUREMENT_INVALID",
    "BUS_OFF",
    "DEVICE_FAULT",
    "IO_CLOSED",
    "COMMAND_LOST",
    "CONTROL_INVALID",
    "LOOP_OVERRUN",
    "EXCEPTION",
    "BUS_PASSIVE",
    "PERMISSIVE_LOST",
    "MONITOR_BASE",
]
