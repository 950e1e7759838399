"""The simulated press as a CAN device: the plant behind the frame map, behaving as the analog I/O node would.

:class:`CanDevice` wraps a :class:`~presscontrol.sim.plant.Plant` and a python-can bus and speaks the frame map
from the node's side (the map's ``rx`` frames are what the node sends):

* **NMT (CiA 301).** Boots (boot-up heartbeat, state 0) into pre-operational (127): no PDOs are sent, commands
  are ignored, outputs safe. NMT start (0x01) -> operational (5); stop (0x02) -> stopped (4); 0x80 ->
  pre-operational; reset node/communication (0x81/0x82) -> boot-up then pre-operational. A heartbeat goes out
  at every state change and every heartbeat period (the map's heartbeat ``period_s``, wall clock).
* **PDOs.** Operational: TPDO1 (x1, p1, p2 from ``plant.measure()``) on each SYNC (``tpdo_trigger='sync'``),
  after each plant step (``'step'``, the CiA 406 cyclic timer) or, by default (``'auto'``), on SYNC while
  SYNCs arrive and after each step otherwise; frames with a longer period (TPDO2: the node's alive counter
  and status bits) every ``round(period / cycle)``-th time. One TPDO1 is sent at NMT start, so that a
  bus-paced controller gets its first sample.
* **Command timeout.** The command's monitoring starts with its first reception (CiA 301 RPDO event timer).
  A command is *fresh* when its alive count differs from the previous one; a repeated count is not (a frozen
  controller). After ``command_timeout_cycles`` plant steps without a fresh command the node forces its
  outputs safe BY ITSELF: valve null, holding valve closed (EMCY 0x8250); they stay safe until a fresh
  command (new alive count) arrives (EMCY 0x0000, error reset). Alive gaps count as lost frames.
* **Safe outputs** also whenever the node is not operational or has had no command since NMT start. NMT stop
  sends EMCY 0x8100 first (a strict CiA 301 node would be silent; the controller should know its outputs
  were taken away).
* **Valve enable.** The valve's enable input is wired to this node: safe outputs also REMOVE the enable
  (``plant.valve_enabled = False``), so the valve takes its own fail-safe position (``valve.fail_safe``:
  null, or P blocked and A, B to tank), as a real valve whose enable is an output of the I/O node does. The
  controller's own safe output (a live command of null with the holding valve closed) keeps the enable on.
  Plants without a ``valve_enabled`` attribute (test doubles) get only the command and the holding valve.
* **Permissive input** (the e-stop / safety chain, ``set_permissive`` or the node events
  ``permissive_open``/``permissive_close``): open, the outputs are safe at once (the chain takes the valve's
  enable and the holding valve by wire), ``dev_status`` bit 3 is set, and the status PDO (with its
  ``permissive`` signal) goes out at once, event-driven; closed again, the commands apply again.
* **Lost sensor frames** (node event ``drop_sensor_frames`` with a count): a burst of TPDO1s that never
  reach the bus (``sensor_frames_dropped``).
* **Sensor faults** (``schedule_fault(name, at_s)`` -> ``plant.inject_fault``): those a 4-20 mA input module
  detects (wire break, short: the loop current leaves the NAMUR range) send EMCY 0x7302/0x7303 and set the
  status bit; frozen readings and offsets are invisible to a real module, so they send nothing (they are
  for the controller's plausibility monitors).

Pacing (:meth:`CanDevice.run`):

* ``wallclock``: one plant step per ``dt_s`` of wall time, sleeping in ``select``/``recv`` until the next
  step (no spin: the HIL guest is uniprocessor); after a stall the missed steps are run at once (up to
  ``max_catch_up_steps``, then skipped), so plant time follows wall time.
* ``lockstep``: one plant step per received command frame (also when its alive count repeats), then TPDOs
  at once; SYNCs are counted only. Results do not depend on machine stalls. When commands stop for
  ``lockstep_idle_s`` after the first one (the controller died), the node free-runs on the wall clock (the
  press does not stop physically), so its command timeout applies as on the real machine.

The status snapshot (:meth:`status`, written atomically as JSON by ``pressctl plant --status-file``) has the
true state and what the node applies: ``t_s, x1_true_m, x2_true_mps, p1_true_pa, p2_true_pa, u_v, holding_valve_open, valve_enabled,
safe_state, nmt_state`` and the counters ``frames: {received, lost}``, ``commands``, ``timeouts``, ...
"""

from __future__ import annotations

import json
import math
import os
import select
import time
from pathlib import Path

from presscontrol.frames import (
    DEV_CMD_TIMEOUT,
    DEV_PERMISSIVE_OPEN,
    DEV_SAFE_STATE,
    DEV_SENSOR_FAULT,
    DEVICE_ALIVE_SIGNAL,
    DEVICE_STATUS_SIGNAL,
    EMCY_COMMUNICATION,
    EMCY_NO_ERROR,
    EMCY_RPDO_TIMEOUT,
    EMCY_SENSOR,
    NMT_PRE_OPERATIONAL,
    NMT_RESET_COMM,
    NMT_RESET_NODE,
    NMT_START,
    NMT_STOP,
    PERMISSIVE_SIGNAL,
    STATE_BOOTUP,
    STATE_OPERATIONAL,
    STATE_PRE_OPERATIONAL,
    STATE_STOPPED,
    FrameMap,
)

#: faults an analog input module detects itself, and the EMCY code it sends for each
DETECTED_FAULTS = {"p1_wire_break": EMCY_SENSOR + 2, "p1_short": EMCY_SENSOR + 2,
                   "p2_wire_break": EMCY_SENSOR + 3, "p2_short": EMCY_SENSOR + 3}
TELEMETRY_COLUMNS = ("t_s", "x1_true_m", "x2_true_mps", "p1_true_pa", "p2_true_pa", "u_v", "holding_valve_open", "safe_state", "nmt_state",
                     "commands", "frames_lost", "missed_steps", "timeouts", "permissive", "sensor_frames_dropped")
#: events of the node itself (``schedule_event``): its permissive input (the e-stop chain) opening and closing,
#: and a burst of N sensor frames that never reach the bus (``drop_sensor_frames``, N given as ``count``)
NODE_EVENTS = ("permissive_open", "permissive_close", "drop_sensor_frames")


class CanDevice:
    """The simulated I/O node. ``plant``: a Plant (or anything with ``step``, ``measure``, ``inject_fault``,
    ``t_s``, ``x1_m``, ``x2_mps``, ``p1_pa``, ``p2_pa``, ``dt_s``); ``bus``: a python-can bus."""

    def __init__(self, plant, frame_map: FrameMap, bus, command_timeout_cycles: int | None = None,
                 tpdo_trigger: str = "auto", clock=time.monotonic, telemetry=None):
        import can

        if tpdo_trigger not in ("auto", "sync", "step"):
            raise ValueError(f"tpdo_trigger: got {tpdo_trigger!r}, expected 'auto', 'sync' or 'step'")
        self._Message = can.Message
        self.plant = plant
        self.fm = frame_map
        self.bus = bus
        self.clock = clock
        self.tpdo_trigger = tpdo_trigger
        self.dt_s = float(getattr(plant, "dt_s", None) or frame_map.cycle_s or 1e-3)
        cmd = frame_map.command_frame
        if command_timeout_cycles is None:
            command_timeout_cycles = max(1, int(round((cmd.timeout_s or 5 * self.dt_s) / self.dt_s)))
        if int(command_timeout_cycles) < 1:
            raise ValueError(f"command_timeout_cycles: got {command_timeout_cycles!r}, expected an integer >= 1")
        self.command_timeout_cycles = int(command_timeout_cycles)
        self.telemetry = telemetry
        self._wired_enable = hasattr(plant, "valve_enabled")

        # what we receive (the map's tx frames) and send (its rx frames)
        self._cmd_id = cmd.id
        self._cmd_decode = cmd.codec.decode_into
        self._cmd_out = [0.0] * len(cmd.signals)
        self._i_u = cmd.by_name["u_v"].index
        self._i_hold = cmd.by_name["holding_valve_open"].index
        self._i_alive = cmd.by_name["alive"].index
        self._alive_mod = 1 << cmd.by_name["alive"].length_bits
        self._cmd_dlc = cmd.dlc
        nmt = frame_map.service("nmt")
        self._nmt_id = nmt.id
        self._nmt_dlc = nmt.dlc
        self._nmt_decode = nmt.codec.decode_into
        self._nmt_out = [0.0] * len(nmt.signals)
        self._i_nmt_cmd = nmt.by_name["nmt_command"].index
        self._i_nmt_node = nmt.by_name["nmt_node"].index
        self._sync_id = frame_map.service("sync").id
        self._hb = frame_map.service("heartbeat")
        self._hb_period = self._hb.period_s or 0.1
        self._emcy = frame_map.service("emcy")
        # TPDOs: every rx pdo of the map. Sensor signals come from measure(); dev_alive/dev_status from us.
        self._tpdos = []
        for f in frame_map.frames_for("rx"):
            if f.kind != "pdo":
                continue
            every = max(1, int(round((f.period_s or self.dt_s) / self.dt_s)))
            msg = can.Message(arbitration_id=f.id, is_extended_id=False, data=f.codec.new_buffer())
            self._tpdos.append([f, every, msg, [0.0] * len(f.signals), 0])
        self.node_id = frame_map.node_id
        self.reset_counters()
        self.state = STATE_BOOTUP
        self._faults_pending: list[tuple[float, str]] = []
        self._events_pending: list[tuple[float, str, int]] = []
        self.active_faults: list[str] = []
        self.emcy_code = EMCY_NO_ERROR
        self.permissive = True          # the permissive input (e-stop chain) closed
        self._drop_sensor = 0           # sensor frames still to drop (a burst)
        self.sensor_frames_dropped = 0
        self._status_tpdo = None
        for entry in self._tpdos:
            if PERMISSIVE_SIGNAL in entry[0].by_name or DEVICE_STATUS_SIGNAL in entry[0].by_name:
                self._status_tpdo = entry

    def reset_counters(self) -> None:
        self.commands = 0           # command frames received while operational (fresh or not)
        self.fresh_commands = 0
        self.frames_lost = 0        # alive-count gaps
        self.alive_repeats = 0      # commands with a repeated alive count (not fresh)
        self.ignored = 0            # commands received while not operational
        self.syncs = 0
        self.tpdos_sent = 0
        self.tx_fail = 0
        self.timeouts = 0           # command timeouts fired
        self.missed_steps = 0       # steps without a fresh command since the last one (operational)
        self.steps = 0
        self.decode_errors = 0
        self.emcy_sent = 0
        self._last_alive = None
        self._have_command = False
        self._timed_out = False
        self._last_fresh_t = -math.inf
        self.u_cmd_v = 0.0
        self.hold_cmd = False
        self.u_v = 0.0              # what the node applies
        self.holding_valve_open = False
        self.valve_enabled = False  # the valve's enable output
        self._dev_alive = 0
        self._last_sync_wall = -math.inf
        self._next_hb = -math.inf

    # ------------------------------------------------------------------------------------------ state
    @property
    def safe_state(self) -> bool:
        """The outputs are forced safe by the node itself (not operational, no command yet, timed out)."""
        return self.state != STATE_OPERATIONAL or not self._have_command or self._timed_out or not self.permissive

    def status_bits(self) -> int:
        b = 0
        if self.safe_state:
            b |= DEV_SAFE_STATE
        if self._timed_out:
            b |= DEV_CMD_TIMEOUT
        if any(f in DETECTED_FAULTS for f in self.active_faults):
            b |= DEV_SENSOR_FAULT
        if not self.permissive:
            b |= DEV_PERMISSIVE_OPEN
        return b

    def set_permissive(self, closed: bool) -> None:
        """The permissive input (the e-stop / safety chain) closes or opens. Open: the outputs are safe at once
        (the chain takes the valve's enable and the holding valve's supply by wire, whatever is commanded), and
        the status PDO goes out at once (event-driven), so that the controller learns it in its next cycle."""
        closed = bool(closed)
        if closed == self.permissive:
            return
        self.permissive = closed
        self._apply_outputs()
        if self._status_tpdo is not None and self.state == STATE_OPERATIONAL:
            self._send_tpdo(self._status_tpdo, *self.plant.measure())

    def boot(self) -> None:
        """Power-on / reset: boot-up heartbeat, then pre-operational."""
        self.state = STATE_BOOTUP
        self._have_command = False
        self._timed_out = False
        self._last_alive = None
        self._send_heartbeat()
        self.state = STATE_PRE_OPERATIONAL
        self._next_hb = self.clock() + self._hb_period

    def _enter(self, state: int) -> None:
        if state == self.state:
            return
        if state == STATE_STOPPED and self.state == STATE_OPERATIONAL:
            self._send_emcy(EMCY_COMMUNICATION, 0x11)
        self.state = state
        self._have_command = False
        self._timed_out = False
        self._last_alive = None
        self._apply_outputs()
        self._send_heartbeat()
        self._next_hb = self.clock() + self._hb_period
        if state == STATE_OPERATIONAL:
            self.send_tpdos(first=True)

    def _apply_outputs(self) -> None:
        if self.safe_state:
            self.u_v = 0.0
            self.holding_valve_open = False
            self.valve_enabled = False
        else:
            self.u_v = self.u_cmd_v
            self.holding_valve_open = self.hold_cmd
            self.valve_enabled = True
        if self._wired_enable:
            self.plant.valve_enabled = self.valve_enabled

    # ------------------------------------------------------------------------------------------ frames
    TRIG_NONE, TRIG_SYNC, TRIG_COMMAND = 0, 1, 2

    def handle(self, msg, t_arrival: float | None = None) -> int:
        """Process one received frame; returns what it triggers (TRIG_SYNC, TRIG_COMMAND or TRIG_NONE).
        ``t_arrival``: when it arrived, on ``clock`` (default: now)."""
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            return self.TRIG_NONE
        cid = msg.arbitration_id
        data = msg.data
        if cid == self._cmd_id:
            if len(data) != self._cmd_dlc:
                self.decode_errors += 1
                return self.TRIG_NONE
            if self.state != STATE_OPERATIONAL:
                self.ignored += 1
                return self.TRIG_NONE
            out = self._cmd_out
            self._cmd_decode(data, out)
            self.commands += 1
            alive = int(out[self._i_alive])
            last = self._last_alive
            if last is not None and alive == last:
                self.alive_repeats += 1
                return self.TRIG_COMMAND
            if last is not None:
                self.frames_lost += (alive - last - 1) % self._alive_mod
            self._last_alive = alive
            self.fresh_commands += 1
            self.u_cmd_v = float(out[self._i_u])
            self.hold_cmd = bool(out[self._i_hold])
            self._have_command = True
            self.missed_steps = 0
            self._last_fresh_t = self.clock() if t_arrival is None else t_arrival
            if self._timed_out:
                self._timed_out = False
                if not any(f in DETECTED_FAULTS for f in self.active_faults):
                    self._send_emcy(EMCY_NO_ERROR, 0)
            self._apply_outputs()
            return self.TRIG_COMMAND
        if cid == self._sync_id:
            self.syncs += 1
            self._last_sync_wall = self.clock()
            return self.TRIG_SYNC
        if cid == self._nmt_id:
            if len(data) != self._nmt_dlc:
                self.decode_errors += 1
                return self.TRIG_NONE
            out = self._nmt_out
            self._nmt_decode(data, out)
            node = int(out[self._i_nmt_node])
            if node not in (0, self.node_id):
                return self.TRIG_NONE
            c = int(out[self._i_nmt_cmd])
            if c == NMT_START:
                self._enter(STATE_OPERATIONAL)
            elif c == NMT_STOP:
                self._enter(STATE_STOPPED)
            elif c == NMT_PRE_OPERATIONAL:
                self._enter(STATE_PRE_OPERATIONAL)
            elif c in (NMT_RESET_NODE, NMT_RESET_COMM):
                self.boot()
                self._apply_outputs()
        return self.TRIG_NONE

    def _send(self, msg) -> bool:
        try:
            self.bus.send(msg)
            return True
        except Exception:  # noqa: BLE001 - a full queue must not kill the device
            self.tx_fail += 1
            return False

    def _send_heartbeat(self) -> None:
        hb = self._hb
        self._send(self._Message(arbitration_id=hb.id, is_extended_id=False,
                                 data=hb.codec.encode({"nmt_state": self.state})))

    def _send_emcy(self, code: int, register: int) -> None:
        e = self._emcy
        values = {"emcy_code": code}
        if "emcy_register" in e.by_name:
            values["emcy_register"] = register
        self.emcy_code = code
        self.emcy_sent += 1
        self._send(self._Message(arbitration_id=e.id, is_extended_id=False, data=e.codec.encode(values)))

    def send_tpdos(self, first: bool = False) -> None:
        """The TPDOs due now (all of them with ``first``), in operational only."""
        if self.state != STATE_OPERATIONAL:
            return
        x1, p1, p2 = self.plant.measure()
        for entry in self._tpdos:
            count = entry[4]
            entry[4] = count + 1
            if not first and count % entry[1]:
                continue
            self._send_tpdo(entry, x1, p1, p2)

    def _send_tpdo(self, entry, x1, p1, p2) -> None:
        f, _, msg, vals, _ = entry
        for s in f.signals:
            n = s.name
            if n == "x1_m":
                vals[s.index] = x1
            elif n == "p1_pa":
                vals[s.index] = p1
            elif n == "p2_pa":
                vals[s.index] = p2
            elif n == DEVICE_ALIVE_SIGNAL:
                vals[s.index] = self._dev_alive
                self._dev_alive = (self._dev_alive + 1) % (1 << s.length_bits)
            elif n == DEVICE_STATUS_SIGNAL:
                vals[s.index] = self.status_bits()
            elif n == PERMISSIVE_SIGNAL:
                vals[s.index] = 1.0 if self.permissive else 0.0
        f.codec.encode_into(msg.data, vals)
        if self._drop_sensor > 0 and f in self.fm.sensor_frames:
            self._drop_sensor -= 1
            self.sensor_frames_dropped += 1
            return
        if self._send(msg):
            self.tpdos_sent += 1

    def tick(self) -> None:
        """Heartbeat when due (wall clock)."""
        now = self.clock()
        if now >= self._next_hb:
            self._send_heartbeat()
            self._next_hb = max(self._next_hb + self._hb_period, now)

    # ------------------------------------------------------------------------------------------ physics
    def schedule_fault(self, name: str, at_s: float) -> None:
        self._faults_pending.append((float(at_s), name))
        self._faults_pending.sort()

    def schedule_event(self, name: str, at_s: float, count: int = 1) -> None:
        """A node event (:data:`NODE_EVENTS`) at plant time ``at_s``; ``count``: frames to drop."""
        if name not in NODE_EVENTS:
            raise ValueError(f"node event: got {name!r}, expected one of {', '.join(NODE_EVENTS)}")
        self._events_pending.append((float(at_s), name, int(count)))
        self._events_pending.sort()

    def step(self, t_step: float | None = None) -> None:
        """One plant sample with what the node applies. The command timeout counts these steps; with
        ``t_step`` (the wall time the step stands for, on ``clock``: wall-clock pacing) it is judged by time
        instead, the age of the last fresh command at ``t_step`` against (N + 1/2) cycles, so that steps run
        in a burst after the node itself stalled do not count commands that were waiting in its queue as
        missed."""
        if self.state == STATE_OPERATIONAL and self._have_command and not self._timed_out:
            if t_step is None:
                late = self.missed_steps >= self.command_timeout_cycles
            else:
                late = t_step - self._last_fresh_t > (self.command_timeout_cycles + 0.5) * self.dt_s
            if late:
                self._timed_out = True
                self.timeouts += 1
                self._send_emcy(EMCY_RPDO_TIMEOUT, 0x11)
            self.missed_steps += 1
        self._apply_outputs()
        self.plant.step(self.u_v, self.holding_valve_open)
        self.steps += 1
        while self._faults_pending and self._faults_pending[0][0] <= self.plant.t_s + 1e-12:
            _, name = self._faults_pending.pop(0)
            self.plant.inject_fault(name)
            self.active_faults.append(name)
            code = DETECTED_FAULTS.get(name)
            if code is not None and self.state == STATE_OPERATIONAL:
                self._send_emcy(code, 0x81)
        while self._events_pending and self._events_pending[0][0] <= self.plant.t_s + 1e-12:
            _, name, count = self._events_pending.pop(0)
            if name == "permissive_open":
                self.set_permissive(False)
            elif name == "permissive_close":
                self.set_permissive(True)
            else:
                self._drop_sensor += count
        tel = self.telemetry
        if tel is not None:
            p = self.plant
            tel.write(f"{p.t_s:.6f},{p.x1_m:.9g},{p.x2_mps:.9g},{p.p1_pa:.9g},{p.p2_pa:.9g},{self.u_v:.9g},"
                      f"{int(self.holding_valve_open)},{int(self.safe_state)},{self.state},{self.commands},"
                      f"{self.frames_lost},{self.missed_steps},{self.timeouts},{int(self.permissive)},"
                      f"{self.sensor_frames_dropped}\n")

    # ------------------------------------------------------------------------------------------ status
    def status(self) -> dict:
        p = self.plant
        return {
            "t_s": round(p.t_s, 9), "x1_true_m": p.x1_m, "x2_true_mps": p.x2_mps, "p1_true_pa": p.p1_pa, "p2_true_pa": p.p2_pa,
            "u_v": self.u_v, "holding_valve_open": bool(self.holding_valve_open), "valve_enabled": bool(self.valve_enabled),
            "safe_state": bool(self.safe_state),
            "timed_out": bool(self._timed_out), "nmt_state": self.state, "status_bits": self.status_bits(),
            "frames": {"received": self.commands, "lost": self.frames_lost},
            "commands": self.commands, "fresh_commands": self.fresh_commands, "alive_repeats": self.alive_repeats,
            "ignored_commands": self.ignored, "syncs": self.syncs, "tpdos_sent": self.tpdos_sent,
            "tx_fail": self.tx_fail, "timeouts": self.timeouts, "missed_steps": self.missed_steps,
            "steps": self.steps, "decode_errors": self.decode_errors, "emcy_sent": self.emcy_sent,
            "emcy_code": self.emcy_code, "faults": list(self.active_faults),
            "permissive": bool(self.permissive), "sensor_frames_dropped": self.sensor_frames_dropped,
            "command_timeout_cycles": self.command_timeout_cycles,
        }

    # ------------------------------------------------------------------------------------------ running
    def _wait(self, timeout_s: float, fd) -> list:
        """Messages that arrive within ``timeout_s`` (sleeping, never spinning), then all queued ones."""
        bus = self.bus
        out = []
        if timeout_s > 0.0:
            if fd is not None:
                try:
                    select.select((fd,), (), (), timeout_s)
                except (OSError, ValueError):
                    time.sleep(timeout_s)
            else:
                msg = bus.recv(timeout=timeout_s)
                if msg is not None:
                    out.append(msg)
        while (msg := bus.recv(timeout=0)) is not None:
            out.append(msg)
        return out

    def run(self, pacing: str = "wallclock", duration_s: float = math.inf, stop=lambda: False,
            on_status=None, status_interval_s: float = 0.05, lockstep_idle_s: float = 1.0,
            max_catch_up_steps: int = 200, to_wallclock=lambda: False) -> dict:
        """Run until ``duration_s`` of plant time or of wall time has passed, or ``stop()`` is true.
        ``on_status(dict)`` is called every ``status_interval_s`` of wall time and at the end.
        ``to_wallclock()`` true: lock-step ends for good, the plant runs on the wall clock from then on (a HIL
        test warms the controller up in lock-step, then lets the press run in real time)."""
        if pacing not in ("wallclock", "lockstep"):
            raise ValueError(f"pacing: got {pacing!r}, expected 'wallclock' or 'lockstep'")
        try:
            fd = self.bus.fileno()
            fd = fd if isinstance(fd, int) and fd >= 0 else None
        except (NotImplementedError, AttributeError, OSError, ValueError):
            fd = None
        clock = self.clock
        dt = self.dt_s
        t_wall0 = clock()
        t_plant0 = self.plant.t_s
        next_status = t_wall0
        next_step = t_wall0 + dt
        last_cmd_wall = None
        free_run = pacing == "wallclock"
        if self.state == STATE_BOOTUP:
            self.boot()
        while not stop():
            now = clock()
            if pacing == "lockstep" and to_wallclock():
                pacing = "wallclock"
                free_run = True
                next_step = now + dt
            if now - t_wall0 >= duration_s or self.plant.t_s - t_plant0 >= duration_s - 1e-9:
                break
            if on_status is not None and now >= next_status:
                on_status(self.status())
                next_status = now + status_interval_s
            self.tick()
            if free_run:
                wait = next_step - now
            else:
                wait = min(self._next_hb - now, max(0.0, next_status - now) if on_status else math.inf, 0.05)
                if last_cmd_wall is not None:
                    wait = min(wait, last_cmd_wall + lockstep_idle_s - now)
            msgs = self._wait(max(0.0, min(wait, 0.05)), fd)
            if msgs:
                now_c = clock()
                offset = time.time() - now_c          # wall (kernel stamps) -> clock
            for msg in msgs:
                t_arr = msg.timestamp - offset
                if not (now_c - 60.0 <= t_arr <= now_c):
                    t_arr = now_c
                trig = self.handle(msg, t_arr)
                if trig == self.TRIG_COMMAND and pacing == "lockstep":
                    last_cmd_wall = clock()
                    if free_run:
                        free_run = False          # the controller is back: lock-step again
                    self.step()
                    self.send_tpdos()
                elif trig == self.TRIG_SYNC and free_run and self._tpdo_on_sync():
                    self.send_tpdos()
            now = clock()
            if pacing == "lockstep" and not free_run and last_cmd_wall is not None \
                    and now - last_cmd_wall >= lockstep_idle_s:
                free_run = True                   # the controller went quiet: the press keeps moving
                next_step = now + dt
            if free_run and now >= next_step:
                n = 0
                while now >= next_step and n < max_catch_up_steps:
                    self.step(next_step)
                    n += 1
                    next_step += dt
                    if not self._tpdo_on_sync():
                        self.send_tpdos()
                if now >= next_step:              # a long stall: skip, do not burst further
                    next_step = now + dt
        final = self.status()
        if on_status is not None:
            on_status(final)
        return final

    def _tpdo_on_sync(self) -> bool:
        if self.tpdo_trigger == "sync":
            return True
        if self.tpdo_trigger == "step":
            return False
        return self.clock() - self._last_sync_wall < 0.05


def write_status(path, status: dict) -> None:
    """Write the snapshot atomically (readers never see half a file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(status, fh)
    os.replace(tmp, path)


__all__ = ["CanDevice", "write_status", "DETECTED_FAULTS", "NODE_EVENTS", "TELEMETRY_COLUMNS"]
