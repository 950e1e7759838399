"""The RT child of pressd: ONE Python thread running :class:`~presscontrol.rt.loop.RtLoop`.

Started by the supervisor (``python -m presscontrol.service.rtchild --fd N ...``) with one end of a
SOCK_SEQPACKET socketpair. The loop is assembled as ``pressctl run`` assembles it
(:mod:`presscontrol.rt.assemble`); :class:`RtService` is its **mode manager**: not a monitor, it runs at the
cycle boundary (``RtLoop(boundary=...)``: after write and record, before the next read), so operator
commands and reference changes never happen inside a stage, and it acts on the loop only through its
lifecycle calls (``enable``/``disable``/``reset_faults``/``latch_now``/``stop``) and the pipeline's
reference calls. Each boundary:

1. drain the socketpair with non-blocking ``recv_into`` a preallocated buffer (commands, see
   :mod:`presscontrol.service.protocol`), act on each and answer with a non-blocking ACK. A command read
   after its deadline is refused (``R_EXPIRED``) WITHOUT acting on it, so a command the supervisor already
   answered "did not answer in time" never runs after a stall; every number is checked against its
   physical range again here (``R_BAD_VALUE``), and an ACK that does not fit into the socket is kept and
   re-sent before any further command is read (never dropped: the supervisor's answer must be the truth);
   what a command changes takes effect from the next cycle's read on;
2. run the operator modes (move finished -> HOLDING, jog lease expired or soft limit ahead -> controlled
   stop, stop finished -> HOLDING; while disabled the hold reference follows the measured position, and
   the enable cycle sets it to that cycle's sample, so that the enable is bumpless);
3. every ``status_every_cycles`` cycles pack a status record into a preallocated buffer and send it
   non-blocking; when the socket is full the record is dropped (counted), never waited for;
4. EOF or a broken socketpair (the supervisor died) -> latch SUPERVISOR_LOST at once (valve null, holding
   valve closed written in that boundary) and stop the loop; the loop writes safe outputs and the process
   exits.

The operator state shown (``state()``): the loop's lifecycle (DISABLED / ENABLING / FAULT, closed loop)
refined, in closed loop, by the mode (HOLDING / MOVING / JOGGING / STOPPING / CYCLE).

Press cycles: the pipeline is a :class:`~presscontrol.cycle.pipeline.CyclePipeline` without a recipe (the
configured controller's force-capable variant, in position mode without limits). A ``C_CYCLE`` record
brings the validated recipe (pickled by the supervisor, never YAML); it is compiled and started at the
boundary it arrives in (the axis enabled and holding), so the sequencer acts from the next cycle on.
``stop`` decompresses, then holds (``stop_cycle``); a fault or a disable ends the cycle NOK (the fault
table's reaction acts as always). At the cycle's end one ``M_RESULT`` record goes to the supervisor
(non-blocking; kept and re-sent next cycle when the socket is full); the curve stays in the shared ring,
where the supervisor reads it.

Nothing in the cycle logs, blocks or allocates beyond the unpacking of an arriving command.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import signal
import socket
import sys
import time

from presscontrol.params import Move
from presscontrol.rt.loop import DEVICE_FAULT, ENABLING, HOLDING, fault_names
from presscontrol.safety.faults import SUPERVISOR_LOST
from presscontrol.trajectory import MovesTrajectory
from presscontrol.service import protocol as P
from presscontrol.service.motion import MutableHold, VelocityProfile

M_HOLD, M_MOVE, M_JOG, M_STOP, M_CYCLE, M_IDENT = 0, 1, 2, 3, 4, 5
#: points of the sequencer's own curve buffer in the daemon (the stored curve comes from the shared ring)
DAEMON_CURVE_POINTS = 16


class RecordingIO:
    """A PlantIO decorator that remembers the last command handed to the backend (``last_u_v``,
    ``last_holding_valve_open``), including the shutdown's safe output. Two attribute stores per cycle."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.health = inner.health
        self.extra_columns = getattr(inner, "extra_columns", ())
        self.extra_values = getattr(inner, "extra_values", [])
        self.read = inner.read
        self.wait_feedback = inner.wait_feedback
        self.last_u_v = math.nan
        self.last_holding_valve_open = False
        self.writes = 0

    def open(self):
        self.inner.open()

    def write(self, u_v, holding_valve_open):
        self.last_u_v = u_v
        self.last_holding_valve_open = holding_valve_open
        self.writes += 1
        return self.inner.write(u_v, holding_valve_open)

    def safe_output(self):
        self.last_u_v = 0.0
        self.last_holding_valve_open = False
        self.inner.safe_output()

    def close(self):
        self.last_u_v = 0.0
        self.last_holding_valve_open = False
        self.inner.close()

    def __getattr__(self, name):  # anything else (plant, channel, ...) from the backend
        return getattr(self.inner, name)


class RtService:
    """The daemon's mode manager, run at the cycle boundary (``boundary(loop)``). See the module docstring."""

    def __init__(self, sock: socket.socket, pipeline, backend, limits, sp, sim_faults=()):
        sock.setblocking(False)
        self.sock = sock
        self.fd = sock.fileno()
        self.pipe = pipeline
        self.backend = backend
        self.lim = limits
        self.sim_faults = tuple(sim_faults)
        self.hold = MutableHold(0.0)
        pipeline.trajectory = self.hold
        self.profile = VelocityProfile(0.0, 0.0, 0.0, sp.jog_accel_mps2, sp.jog_jerk_mps3)
        self.move_a = float(sp.move_accel_mps2)
        self.move_j = float(sp.move_jerk_mps3)
        self.jog_a = float(sp.jog_accel_mps2)
        self.jog_j = float(sp.jog_jerk_mps3)
        self.every = int(sp.status_every_cycles)
        self.mode = M_HOLD
        self.lease_until = -math.inf
        self.move_end_s = 0.0
        self.target_m = math.nan
        self.limit_hit = 0  # +1/-1: a jog was stopped by the upper/lower soft limit (no more jogs that way)
        self.jog_token = 0  # the request id of the running continuous jog's start (renewals must carry it)
        self.lost = False
        self.dropped = 0
        self._rx = bytearray(P.MAX_CYCLE_RECORD)
        self.cycles = 0  # press cycles ended since the start (the result records' sequence number)
        self._result = None  # an M_RESULT record not yet accepted by the socket
        self._result_pending = False
        self.can_cycle = hasattr(pipeline, "start_cycle")
        self._ack = bytearray(P.ACK.size)
        self._ack_pending = False
        self.expired = 0
        self.clock = time.monotonic  # the deadlines' clock (CLOCK_MONOTONIC, shared with the supervisor)
        self._st = bytearray(P.STATUS.size)
        self._vals = [0] * (len(P.STATUS_INTS) + len(P.STATUS_FLOATS) + 3)
        self._vals[0] = P.M_STATUS
        self._count = 0
        self._pmax = 0.0
        self._lmax = 0.0
        self._cmax = 0.0
        self._enable_seen = -1  # the loop's enable_cycle this manager last started the modes from
        self.can_ident = hasattr(pipeline, "start_stroke")
        self.idents = 0  # identification strokes ended since the start
        plant = getattr(backend, "plant", None)
        self._kl0 = float(getattr(plant, "_kl", 0.0))  # the scenario's null leakage (sim_param's reference)

    # ------------------------------------------------------------------ per cycle (the boundary)
    def on_enable(self, loop) -> None:
        """The loop's enable transition (its supervise stage, right after the pipeline's reset): hold exactly
        where this cycle measured, the bumpless start."""
        self.hold.x = loop.fb.x1_m

    def boundary(self, loop) -> None:
        if self.lost:
            self._lose(loop)
            return
        sock = self.sock
        rx = self._rx
        if self._ack_pending:
            self._send_ack()
        if self._result_pending:
            self._send_result()
        for _ in range(8):  # at most a few commands per cycle
            if self._ack_pending:  # the supervisor is not reading: no new command until it has our answer
                break
            try:
                n = sock.recv_into(rx)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                n = 0
            if n == 0:
                self._lose(loop)
                return
            if n == P.CMD.size:
                self._command(loop, *P.CMD.unpack_from(rx))
            elif n > P.CMD.size and rx[0] == P.C_CYCLE:
                self._cycle_command(loop, n)
            elif n > P.CMD.size and rx[0] == P.C_IDENTIFY:
                self._cycle_command(loop, n, ident=True)
            # (a record of another size is not a command of this protocol: ignored)
        self._step(loop)
        dt_us = loop.dt_s * 1e6
        if dt_us > self._pmax:
            self._pmax = dt_us
        la = loop.lateness.last
        if la > self._lmax:
            self._lmax = la
        c = loop.compute.last
        if c > self._cmax:
            self._cmax = c
        self._count += 1
        if self._count >= self.every:
            self._count = 0
            self._send_status(loop)
        if self.lost:  # a send (ACK, result, status) found the socketpair broken: in this very cycle
            self._lose(loop)

    def _lose(self, loop) -> None:
        self.lost = True
        loop.latch_now(SUPERVISOR_LOST)
        loop.stop()

    def _step(self, loop) -> None:
        pipe = self.pipe
        if self.mode == M_CYCLE:
            seq = pipe.seq
            if not seq.done and (loop.fault_bits or not loop.enabled):
                # the sequencer cannot act any more (valve at null, or the hold reaction's stop): NOK
                pipe.end_cycle("fault: " + ", ".join(fault_names(loop.fault_bits)) if loop.fault_bits
                               else "disabled during the cycle")
            if seq.done:
                self._cycle_ended(loop)
                self.mode = M_HOLD
                self.target_m = math.nan
        elif self.mode == M_IDENT:
            if not pipe.stroke_running:  # a controlled_stop reaction ended it
                self._ident_ended(loop, "held (safety reaction)")
            elif loop.fault_bits or not loop.enabled:
                self._ident_ended(loop, "fault: " + ", ".join(fault_names(loop.fault_bits)) if loop.fault_bits
                                  else "disabled during the stroke")
            elif pipe.stroke_done:
                self._ident_ended(loop, "")
        if loop.state == HOLDING:
            self.mode = M_HOLD  # a fault reacting 'controlled_stop': the loop brought the reference to rest
            return
        if loop.fault_bits or not loop.enabled:
            if self.mode != M_HOLD or pipe.trajectory is not self.hold:
                self.mode = M_HOLD
                pipe.trajectory = self.hold
                self.target_m = math.nan
            self.hold.x = loop.fb.x1_m
            return
        if loop.enable_cycle != self._enable_seen:  # closed loop since this cycle: holding where it enabled
            self._enable_seen = loop.enable_cycle
            self.mode = M_HOLD
        mode = self.mode
        if mode == M_MOVE:
            if loop.t_s - pipe.t0 >= self.move_end_s:
                self.mode = M_HOLD
        elif mode == M_JOG:
            pr = self.profile
            if loop.t_s >= self.lease_until:
                pr.target_v = 0.0
                self.mode = M_STOP
            elif pr.v > 0.0 and pr.x + pr.braking_distance() >= self.lim.soft_max_m:
                pr.target_v = 0.0
                self.mode = M_STOP
                self.limit_hit = 1
            elif pr.v < 0.0 and pr.x - pr.braking_distance() <= self.lim.soft_min_m:
                pr.target_v = 0.0
                self.mode = M_STOP
                self.limit_hit = -1
        elif mode == M_STOP:
            if self.profile.at_rest:
                self.mode = M_HOLD
                self.target_m = self.profile.x

    def state(self, loop) -> int:
        if loop.fault_bits:
            return P.S_FAULT
        if not loop.enabled:
            return P.S_ENABLING if loop.state == ENABLING else P.S_DISABLED
        m = self.mode
        if m == M_MOVE:
            return P.S_MOVING
        if m == M_JOG:
            return P.S_JOGGING
        if m == M_STOP:
            return P.S_STOPPING
        if m == M_CYCLE:
            return P.S_CYCLE
        if m == M_IDENT:
            return P.S_IDENTIFY
        return P.S_HOLDING

    # ------------------------------------------------------------------ commands (when one arrives)
    def _command(self, loop, code, req_id, token, a, b, c, deadline) -> None:
        if not (self.clock() <= deadline):  # also NaN: a command without a deadline is not carried out
            self.expired += 1
            r, extra = P.R_EXPIRED, 0
        else:
            try:
                r, extra = self._do(loop, code, a, b, c, token, req_id)
            except (ArithmeticError, ValueError):  # a value the checks let through: refused, the loop goes on
                r, extra = P.R_BAD_VALUE, 0
        P.ACK.pack_into(self._ack, 0, P.M_ACK, req_id, r, extra)
        self._ack_pending = True
        self._send_ack()

    def _cycle_command(self, loop, n, ident: bool = False) -> None:
        """A press cycle (or an identification stroke): the CMD header, then the pickled Recipe (IdentStroke)
        from the supervisor, already validated."""
        _, req_id, _token, _a, _b, _c, deadline = P.CMD.unpack_from(self._rx)
        if not (self.clock() <= deadline):
            self.expired += 1
            r, extra = P.R_EXPIRED, 0
        else:
            r, extra = self._start_ident(loop, n) if ident else self._start_cycle(loop, n)
        P.ACK.pack_into(self._ack, 0, P.M_ACK, req_id, r, extra)
        self._ack_pending = True
        self._send_ack()

    def _motion_refused(self, loop):
        """Why no motion command may start now (a refusal code and its extra), or None."""
        if loop.fault_bits:
            return P.R_FAULT, loop.fault_bits
        if not loop.enabled:
            return P.R_NOT_ENABLED, 0
        if self.mode == M_CYCLE:
            return P.R_IN_CYCLE, 0
        if self.mode == M_IDENT:
            return P.R_BUSY, 0
        return None

    def _start_refused(self, loop, capable: bool):
        """Why a press cycle or an identification stroke may not start now (code, extra), or None."""
        if not capable:
            return P.R_NO_FORCE, 0
        why = self._motion_refused(loop)
        if why is not None:
            return why
        if self.mode != M_HOLD:
            return P.R_BUSY, 0
        return None

    def _start_cycle(self, loop, n):
        why = self._start_refused(loop, self.can_cycle)
        if why is not None:
            return why
        import pickle

        from presscontrol.cycle.recipe import Recipe

        try:
            recipe = pickle.loads(bytes(self._rx[P.CMD.size:n]))
            if not isinstance(recipe, Recipe):
                return P.R_RECIPE, 0
            self.pipe.load(recipe, DAEMON_CURVE_POINTS)
            self.pipe.start_cycle(loop.t_s)
        except Exception:  # noqa: BLE001 - a recipe that cannot run is refused; the axis keeps holding
            self.pipe.end_cycle("not started")
            self.hold.x = self.pipe.x1d
            self.pipe.set_trajectory(self.hold, loop.t_s)
            return P.R_RECIPE, 0
        self.mode = M_CYCLE
        self.target_m = math.nan
        self.limit_hit = 0
        return P.R_OK, 0

    def _start_ident(self, loop, n):
        why = self._start_refused(loop, self.can_ident)
        if why is not None:
            return why
        import pickle

        from presscontrol.ident.stroke import IdentStroke, StrokeGenerator

        try:
            stroke = pickle.loads(bytes(self._rx[P.CMD.size:n]))
            if not isinstance(stroke, IdentStroke):
                return P.R_IDENT, 0
            if not abs(loop.fb.x1_m - stroke.centre_m) <= stroke.window_m:
                return P.R_IDENT_WINDOW, 0
            gen = StrokeGenerator(stroke)
        except Exception:  # noqa: BLE001 - a stroke that cannot run is refused; the axis keeps holding
            return P.R_IDENT, 0
        self.pipe.start_stroke(gen, loop.t_s)
        self.mode = M_IDENT
        self.target_m = math.nan
        self.limit_hit = 0
        return P.R_OK, 0

    def _ident_ended(self, loop, reason: str) -> None:
        """Once per identification stroke: back to the controller, holding; the record for the supervisor
        (which writes the stroke's rows from the shared ring)."""
        pipe = self.pipe
        t0 = pipe.stroke_t0_s
        pipe.end_stroke(self.hold, loop.t_s)
        self.mode = M_HOLD
        self.target_m = math.nan
        self.idents += 1
        rec = {"kind": "identify", "n": self.idents, "done": not reason, "reason": reason, "t_start_s": t0,
               "t_end_s": loop.t_s, "fault_bits": loop.fault_bits}
        self._result = bytes([P.M_RESULT]) + json.dumps(rec).encode()
        self._result_pending = True
        self._send_result()

    def _cycle_ended(self, loop) -> None:
        """Once per press cycle (not per control cycle): the result record for the supervisor."""
        seq = self.pipe.seq
        self.cycles += 1
        rec = {"n": self.cycles, "recipe": seq.recipe.name, "done": seq.done, "nok_reason": seq.nok_reason,
               "values": seq.key_values(), "steps": seq.step_times(), "t_start_s": seq.t_cycle0,
               "t_end_s": seq.t_cycle1 if seq.t_cycle1 == seq.t_cycle1 else loop.t_s,
               "fault_bits": loop.fault_bits}
        self._result = bytes([P.M_RESULT]) + json.dumps(rec, default=str).encode()[: P.MAX_CYCLE_RECORD - 1]
        self._result_pending = True
        self._send_result()

    def _send_result(self) -> None:
        try:
            self.sock.send(self._result)
            self._result_pending = False
        except (BlockingIOError, InterruptedError):
            pass  # kept; re-sent next cycle
        except OSError:
            self._result_pending = False
            self.lost = True

    def _send_ack(self) -> None:
        try:
            self.sock.send(self._ack)
            self._ack_pending = False
        except (BlockingIOError, InterruptedError):
            pass  # kept; re-sent next cycle before any further command is read
        except OSError:
            self._ack_pending = False
            self.lost = True

    def _values_ok(self, code, a, b, c) -> bool:
        """Every number in its physical range (the supervisor checked them already; this is the RT side's own
        check, so that no record can reach the move profile with a value that overflows it)."""
        lim = self.lim
        if code == P.C_START:
            return -1e3 < a < 1e3 and lim.move_speed_min_mps <= b <= lim.move_speed_max_mps  # (soft limits: below)
        if code == P.C_JOG:
            if not (lim.jog_speed_min_mps <= abs(a) <= lim.jog_speed_max_mps):
                return False
            if c != c:
                return lim.jog_lease_min_s <= b <= lim.jog_lease_max_s
            return lim.jog_distance_min_m <= c <= lim.stroke_m
        return True

    def _feedback_ok(self, loop) -> bool:
        return loop.armed and loop.fb.valid and loop.stale_cycles == 0 and not loop.active_bits

    def _do(self, loop, code, a, b, c, token=0, req_id=0):
        pipe = self.pipe
        active = loop.enabled and not loop.fault_bits
        if not self._values_ok(code, a, b, c):
            return P.R_BAD_VALUE, 0
        if code == P.C_ENABLE:
            if loop.fault_bits:
                return P.R_FAULT, loop.fault_bits
            if loop.enabled:
                return P.R_OK, 0
            if not self._feedback_ok(loop):
                return P.R_FEEDBACK, loop.active_bits
            self.mode = M_HOLD
            pipe.trajectory = self.hold
            loop.enable()
            return P.R_OK, 0
        if code == P.C_DISABLE:
            loop.disable()
            return P.R_OK, 0
        if code == P.C_RESET:
            if not loop.fault_bits:
                return P.R_OK, 0
            if hasattr(self.backend, "reset_faults") and not self.backend.reset_faults():
                loop.active_bits &= ~DEVICE_FAULT  # the backend's own latch (a node) cleared: its cause is gone
            left = loop.reset_faults()
            if left:
                return P.R_CAUSE_PRESENT, left
            return P.R_OK, 0
        if code == P.C_STOP:
            if active and self.mode == M_CYCLE:
                pipe.stop_cycle()  # decompress, then hold (the sequencer)
                return P.R_OK, 0
            if active and self.mode == M_IDENT:
                self._ident_ended(loop, "stopped by the operator")  # the controller holds where the ram is
                return P.R_OK, 0
            if active and self.mode in (M_MOVE, M_JOG):
                self._decelerate(loop, self.move_a if self.mode == M_MOVE else self.jog_a,
                                 self.move_j if self.mode == M_MOVE else self.jog_j)
            return P.R_OK, 0
        if code == P.C_JOG_END:
            if token == 0 or token != self.jog_token:
                return P.R_NO_JOG, 0  # only the jog's own client (its token) may end it; stop always works
            if active and self.mode == M_JOG:
                self.profile.target_v = 0.0
                self.mode = M_STOP
            return P.R_OK, 0
        if code == P.C_SIM_PARAM:
            plant = getattr(self.backend, "plant", None)
            if plant is None or int(a) != 0 or not (0.0 <= b <= P.SIM_PARAM_MAX):
                return P.R_NOT_SIM, 0
            plant._kl = self._kl0 * b  # null_leakage_factor: the valve's leakage per edge (sim/plant.py integrates _kl)
            return P.R_OK, 0
        if code == P.C_SIM_FAULT:
            plant = getattr(self.backend, "plant", None)
            i = int(a)
            if plant is None or not (0 <= i < len(self.sim_faults)):
                return P.R_NOT_SIM, 0
            if b > 0.5:
                plant.inject_fault(self.sim_faults[i])
            else:
                plant.clear_fault(self.sim_faults[i])
            return P.R_OK, 0
        if code in (P.C_START, P.C_JOG):
            why = self._motion_refused(loop)
            if why is not None:
                return why
            lo, hi = self.lim.soft_min_m, self.lim.soft_max_m
            if code == P.C_JOG and c != c:  # continuous jog (distance NaN)
                if token:  # a renewal: only of the running jog it belongs to, never a (re)start
                    if self.mode != M_JOG or token != self.jog_token or loop.t_s >= self.lease_until:
                        return P.R_NO_JOG, 0
                    if self.limit_hit and (a > 0.0) == (self.limit_hit > 0):
                        return P.R_SOFT_LIMIT, 0
                    self.profile.target_v = a
                    self.lease_until = loop.t_s + b
                    return P.R_OK, 0
                if self.limit_hit and (a > 0.0) == (self.limit_hit > 0):
                    return P.R_SOFT_LIMIT, 0
                if self.mode != M_HOLD:
                    return P.R_BUSY, 0
                x = pipe.x1d
                if (a > 0.0 and x >= hi) or (a < 0.0 and x <= lo):
                    return P.R_SOFT_LIMIT, 0
                pr = self.profile
                pr.x, pr.v, pr.a, pr.j = x, 0.0, 0.0, 0.0
                pr.a_max, pr.j_max = self.jog_a, self.jog_j
                pr.target_v = a
                pr.t_last = 0.0
                pipe.set_trajectory(pr, loop.t_s)
                self.lease_until = loop.t_s + b
                self.mode = M_JOG
                self.jog_token = req_id
                self.limit_hit = 0
                self.target_m = math.nan
                return P.R_OK, 0
            if self.mode != M_HOLD:
                return P.R_BUSY, 0
            x = pipe.x1d
            if code == P.C_START:
                to, v, acc, jerk = a, b, self.move_a, self.move_j
            else:
                to = x + (c if a > 0.0 else -c)
                v, acc, jerk = abs(a), self.jog_a, self.jog_j
            if not (lo <= to <= hi):
                return P.R_SOFT_LIMIT, 0
            traj = MovesTrajectory(x, [Move(to_m=to, v_max_mps=v, a_max_mps2=acc, j_max_mps3=jerk, dwell_s=0.0)])
            self.move_end_s = traj.duration_s
            self.target_m = to
            pipe.set_trajectory(traj, loop.t_s)
            self.mode = M_MOVE
            self.limit_hit = 0
            return P.R_OK, 0
        return P.R_UNKNOWN, 0

    def _decelerate(self, loop, a_max, j_max) -> None:
        """Controlled stop from the present reference state (position, velocity, acceleration)."""
        pipe = self.pipe
        pr = self.profile
        pr.x, pr.v, pr.a, pr.j = pipe.x1d, pipe.v1d, pipe.a1d, 0.0
        pr.a_max, pr.j_max = a_max, j_max
        pr.target_v = 0.0
        pr.t_last = 0.0
        pipe.set_trajectory(pr, loop.t_s)
        self.mode = M_STOP
        self.target_m = math.nan

    # ------------------------------------------------------------------ status
    def _send(self, buf) -> None:
        try:
            self.sock.send(buf)
        except (BlockingIOError, InterruptedError):
            self.dropped += 1
        except OSError:
            self.lost = True

    def _send_status(self, loop) -> None:
        v = self._vals
        fb = loop.fb
        h = self.backend.health
        v[1] = self.state(loop)
        v[2] = ((P.F_ENABLED if loop.enabled else 0) | (P.F_ARMED if loop.armed else 0)
                | (P.F_FRESH if loop.stale_cycles == 0 else 0) | (P.F_HOLD_OPEN if loop.holding_valve_open else 0)
                | (P.F_VALID if fb.valid else 0))
        v[3] = loop.cycle
        v[4] = loop.fault_bits
        v[5] = loop.active_bits
        v[6] = loop.overruns
        v[7] = loop.missed_slots
        v[8] = loop.bus_timeouts
        pipe = self.pipe
        run = loop.enabled and not loop.fault_bits
        v[9] = loop.t_s
        v[10] = fb.x1_m
        v[11] = fb.p1_pa
        v[12] = fb.p2_pa
        v[13] = loop.u_v
        v[14] = pipe.x1d if run else math.nan
        v[15] = pipe.v1d if run else math.nan
        v[16] = self.target_m
        v[17] = (self.lease_until - loop.t_s) if self.mode == M_JOG else math.nan
        v[18] = loop.dt_s * 1e6
        v[19] = self._pmax
        v[20] = loop.lateness.last
        v[21] = self._lmax
        v[22] = self._cmax
        v[23] = loop.first_fault_t_s if loop.first_fault_cycle >= 0 else math.nan
        v[24] = self.lim.soft_min_m
        v[25] = self.lim.soft_max_m
        v[26] = h.rx_frames
        v[27] = h.tx_frames
        v[28] = h.tx_fail
        v[29] = h.rx_missed_cycles
        v[30] = h.sensor_age_s
        v[31] = h.bus_off
        v[32] = h.error_passive
        v[33] = h.device_state
        v[34] = h.emcy_code
        v[35] = pipe.model.hydraulic_force_n(fb.p1_pa, fb.p2_pa)
        if self.mode == M_CYCLE:
            seq = pipe.seq
            v[36] = seq.k
            v[37] = seq.phase
            v[38] = loop.t_s - seq.t_cycle0
            v[39] = seq.peak_force
        else:
            v[36] = v[37] = v[38] = v[39] = math.nan
        P.STATUS.pack_into(self._st, 0, *v)
        self._pmax = 0.0
        self._lmax = 0.0
        self._cmax = 0.0
        self._send(self._st)


# ---------------------------------------------------------------------------------------------- process
def _pdeathsig() -> None:
    """Linux: SIGTERM to this process when the supervisor dies (besides the socketpair EOF)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort
        pass


def build(args, sock, shared_ring: bool = False):
    """(cfg, loop, svc, backend). ``shared_ring``: the loop records into a shared-memory ring
    (``loop.shared_ring``, :class:`SharedRing`; the caller destroys it), else into a private one. The loop
    is the one :mod:`presscontrol.rt.assemble` builds for ``pressctl run`` (the backend from the registry,
    the safety monitors, the sensors' validity ranges), with this process's mode manager at its boundary."""
    from presscontrol.rt import assemble
    from presscontrol.service.settings import limits_of, load_daemon_config

    cfg, sp = load_daemon_config(args.config)
    scenario = None
    if args.backend == "inprocess":
        from presscontrol.config import load_scenario

        if not args.scenario:
            raise SystemExit("pressd: --backend inprocess needs --scenario FILE (which simulated press)")
        scenario = load_scenario(args.scenario)
    # wall: the simulated press moves on while the loop stalls (as a real one); paced: lock-step, paced
    ctx = assemble.context(cfg, args.config, cfg.loop, scenario=scenario,
                           plant_clock=getattr(args, "plant_clock", "wall") or "wall")
    inner, lp = assemble.make_backend(args.backend, ctx)
    backend = RecordingIO(inner)
    backend.open()
    x0 = float(getattr(getattr(inner, "plant", None), "x1_m", 0.1))
    x0 = min(max(x0, 0.0), 10.0)
    pipe = assemble.make_pipeline(cfg, press_cycles=True, x0_m=x0)
    lim = limits_of(cfg, sp)
    svc = RtService(sock, pipe, backend, lim, sp, sim_faults=lim.sim_faults)
    # the ring the loop records into lives in shared memory (the supervisor reads it for captures)
    capacity = max(1, int(round(sp.capture_ring_s * cfg.loop.rate_hz)))
    loop = assemble.assemble_loop(cfg, backend, pipe, lp, ring_capacity=capacity, on_enable=svc.on_enable,
                                  boundary=(svc.boundary,),
                                  make_ring=(lambda cols: SharedRing.create(cols, capacity)) if shared_ring else None)
    loop.shared_ring = loop.ring_owner
    return cfg, loop, svc, backend


class SharedRing:
    """The loop's per-cycle ring in a POSIX shared-memory segment (``/dev/shm/pressd-<supervisor pid>-<pid>``),
    created and unlinked by this process; the supervisor maps it read-only by name (sent in HELLO with the
    column names). If the RT child is killed outright, multiprocessing's resource tracker (started here at
    creation, before the loop) unlinks the segment."""

    def __init__(self, shm, ring, error=""):
        self.shm = shm
        self.ring = ring
        self.error = error

    @classmethod
    def create(cls, columns, capacity):
        from multiprocessing import shared_memory

        from presscontrol.record import RingBuffer, shared_nbytes

        name = f"pressd-{os.getppid()}-{os.getpid()}"
        try:
            shm = shared_memory.SharedMemory(name=name, create=True, size=shared_nbytes(len(columns), capacity))
        except OSError as exc:
            print(json.dumps({"event": "capture_ring_unavailable", "error": str(exc)}), file=sys.stderr)
            return None
        try:  # the service's group (operators) may map it read-only: pressctl watch
            os.chmod(os.path.join("/dev/shm", name), 0o640)
        except OSError:
            pass
        try:
            ring = RingBuffer(columns, capacity, buffer=shm.buf)
        except BaseException:
            shm.close()
            shm.unlink()
            raise
        return cls(shm, ring)

    def hello(self) -> dict:
        return {"name": self.shm.name, "columns": list(self.ring.columns), "capacity": self.ring.capacity}

    def destroy(self) -> None:
        shm, self.shm = self.shm, None
        if shm is None:
            return
        try:
            shm.unlink()
        except OSError:
            pass
        self.ring.release()
        try:
            shm.close()
        except BufferError:  # a numpy view still alive somewhere: the mapping goes with the process
            pass


def _supervisor_gone(sock, parent_pid: int, wait_s: float = 0.3) -> bool:
    """After the loop stopped without having seen the supervisor go: did it die all the same?

    PR_SET_PDEATHSIG fires when the *thread* that started this process exits, which can be a moment before
    the supervisor process is gone and its end of the socketpair closed; so a SIGTERM stop is checked
    against the socketpair's EOF and the parent pid for a short while (outside the cycle: outputs are safe).
    """
    import select

    deadline = time.monotonic() + wait_s
    while True:
        if os.getppid() != parent_pid:
            return True
        try:
            readable, _, _ = select.select([sock], [], [], 0.02)
        except (OSError, ValueError):
            return True
        if readable:
            try:
                data = sock.recv(1, socket.MSG_PEEK)
            except BlockingIOError:
                data = b"?"
            except OSError:
                return True
            return not data  # EOF: gone; data waiting: the supervisor is alive and talking
        if time.monotonic() >= deadline:
            return False


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pressd-rt")
    ap.add_argument("--fd", type=int, required=True)
    ap.add_argument("--config", required=True)
    ap.add_argument("--backend", default="can")
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--no-rt", action="store_true")
    ap.add_argument("--plant-clock", choices=("wall", "paced"), default="wall")
    args = ap.parse_args(argv)
    _pdeathsig()
    sock = socket.socket(fileno=args.fd)
    if os.getppid() == 1:
        return 1
    from presscontrol.errors import PressControlError

    try:
        cfg, loop, svc, backend = build(args, sock, shared_ring=True)
    except (PressControlError, SystemExit) as exc:
        msg = str(exc)
        print(json.dumps({"event": "rt_setup_failed", "error": msg}), file=sys.stderr)
        try:
            sock.setblocking(True)
            sock.send(bytes([P.M_BYE]) + json.dumps({"setup_error": msg}).encode()[:60000])
        except OSError:
            pass
        return 2
    try:
        return _serve(args, sock, cfg, loop, svc, backend)
    finally:
        if loop.shared_ring is not None:
            loop.shared_ring.destroy()


def _serve(args, sock, cfg, loop, svc, backend) -> int:
    from presscontrol.rt.loop import install_stop_handlers
    from presscontrol.rt.setup import apply_rt, restore_rt

    parent_pid = os.getppid()
    rep = apply_rt(cfg.loop, enabled=not args.no_rt)
    # SIGQUIT stops the loop like SIGTERM (safe outputs on the way out); SIGHUP (a hang-up of the terminal
    # pressd was started from) and SIGUSR1/2 are the supervisor's business: they must not kill the loop
    restore_sig = install_stop_handlers(loop, signals=(signal.SIGINT, signal.SIGTERM, signal.SIGQUIT))
    for s in (signal.SIGHUP, signal.SIGUSR1, signal.SIGUSR2, signal.SIGPIPE):
        signal.signal(s, signal.SIG_IGN)
    # the RT report goes to the supervisor (it logs it); then the cycle
    ring = loop.shared_ring.hello() if loop.shared_ring is not None else None
    hello = json.dumps({"rt": rep.as_json(), "pid": os.getpid(), "ring": ring,
                        "rate_hz": cfg.loop.rate_hz}).encode()
    try:
        sock.setblocking(True)
        sock.send(bytes([P.M_HELLO]) + hello[:60000])
        sock.setblocking(False)
    except OSError:
        pass
    summary = loop.run()
    # the outputs are safe now; a late SIGTERM (PR_SET_PDEATHSIG arriving just after the socketpair's EOF
    # already stopped the loop) must not kill the process before it has reported why it stopped, so the
    # stop handlers give way to SIG_IGN, not to the default action
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGQUIT):
        signal.signal(s, signal.SIG_IGN)
    del restore_sig
    if not svc.lost:
        svc.lost = _supervisor_gone(sock, parent_pid)
    try:
        restore_rt(rep)
    except Exception:  # noqa: BLE001
        pass
    bye = {"summary": summary, "last_u_v": backend.last_u_v, "last_holding_valve_open": backend.last_holding_valve_open,
           "supervisor_lost": svc.lost, "status_dropped": svc.dropped, "commands_expired": svc.expired,
           "error_text": loop.error_text[-4000:] if loop.error_text else ""}
    if not svc.lost:
        try:
            sock.setblocking(True)
            sock.settimeout(1.0)
            sock.send(bytes([P.M_BYE]) + json.dumps(bye, default=str).encode()[:60000])
        except OSError:
            pass
    try:
        sock.close()
    except OSError:
        pass
    if svc.lost:
        print(json.dumps({"event": "supervisor_lost", "action": "safe outputs written, exiting",
                          "last_u_v": backend.last_u_v, "last_holding_valve_open": backend.last_holding_valve_open}), file=sys.stderr)
        return 3
    return 0 if loop.error is None else 1


if __name__ == "__main__":
    sys.exit(main())
