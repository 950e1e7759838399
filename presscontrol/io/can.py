"""``CanIO``: the plant I/O over CAN with python-can (``socketcan`` on the press, ``virtual`` in tests).

What it speaks is the frame map (:mod:`presscontrol.frames`); what it reports is :class:`~presscontrol.io.base.Health`.

``open()`` (outside the cycle; raises :class:`IOSetupError` with a clear message)
    On socketcan, first checks the link where the system shows it (``ip -details -json link show CHANNEL``):
    it must exist and be up, its bitrate must equal the frame map's (vcan has no bitrate: noted, not an
    error), a bus-off controller is refused; a short ``txqueuelen`` is noted. ``link`` keeps what was found
    and ``notes`` what the caller should print. Then opens the bus with kernel filters (``can_filters``) for
    the map's rx IDs (error frames come through python-can's error mask), asks for ``receive_buffer_bytes``
    and sends NMT start to the node.

``read(now_s, fb)`` (1 kHz; never blocks, raises or logs)
    Drains the socket with ``recv(timeout=0)`` until empty. Error frames are decoded at once into Health
    (linux/can/error.h: bus-off, controller warning/passive/active, RX/TX overflow, restarted, no-ACK, error
    counters); EMCY and heartbeat frames are handled at once (each counts); for the other frames the newest
    per ID is kept and only that one decoded. A frame with a known ID and the wrong length is dropped and
    counted (``decode_errors``). Sensor frames fill ``fb`` (SI units from the codecs), with
    ``stamp_s`` = the kernel's receive time expressed on the caller's clock, ``age_s``, ``fresh``, ``seq``,
    ``valid``; ``Health.rx_missed_cycles`` counts consecutive reads without a fresh sensor frame, so a silent
    plant shows after one cycle and the loop's ``feedback_timeout_cycles`` (<= 5) latches it.
    Status bits: ``ST_NO_NEW_DATA``; ``ST_STALE`` when no fresh sample came and the newest is older than its
    frame's ``timeout_s`` (a fresh sample is never stale: transport delay is in ``age_s``, controller stalls
    in the loop's overrun count); ``ST_BUS_ERROR`` while bus-off/error-passive or when error frames came;
    ``ST_DECODE_ERROR``; ``ST_DEVICE_FAULT`` while the node's last EMCY code is not 0 or its heartbeat reports
    a state other than operational (a received PDO implies operational: CiA 301 sends PDOs only then), and
    while one of the frame map's consumer timeouts has run out: no heartbeat for the heartbeat frame's
    ``timeout_s`` (0.35 s) of the controller's live time (a read-to-read gap counts at most 20 ms: a stall of
    the controller is not the node's), or no status PDO (``dev_alive``/``dev_status``) for its ``timeout_s``
    worth of sensor samples (50). ``Health.heartbeat_lost``/``status_lost`` then hold the node-id (the safety
    monitor names them HEARTBEAT_LOST / STATUS_PDO_LOST); they clear when the frame comes again. The status
    PDO's ``permissive`` signal (the node's e-stop chain input), where the map has it, goes to
    ``Health.permissive`` (the loop latches PERMISSIVE_LOST while it is 0).

``write(u_v, holding_valve_open)`` (1 kHz)
    Encodes into the preallocated command message with the next alive count and sends it once, without
    waiting; in timer pacing it then sends the preallocated SYNC. A failed send (``can.CanError``, e.g. "No
    buffer space available" when the queue is full or the bus is off) counts ``tx_fail`` and returns
    ``ST_TX_FAILED``; the alive count advances anyway, so the node sees the gap.

``wait_feedback(timeout_s)`` (bus pacing)
    Waits until a sensor frame has arrived: ``select`` on the socket (socketcan), ``recv(timeout)`` otherwise.

Settings: :class:`CanParams` (the ``can:`` section of ``press.yaml``). Pacing (``timer``/``bus``) comes from the
loop's settings (``loop.pacing``).
"""

from __future__ import annotations

import json
import math
import select
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from presscontrol.errors import ConfigError
from presscontrol.frames import (
    DEVICE_ALIVE_SIGNAL,
    DEVICE_STATUS_SIGNAL,
    NMT_START,
    PERMISSIVE_SIGNAL,
    STATE_OPERATIONAL,
    FrameMap,
)
from presscontrol.io.base import (
    OK,
    ST_BUS_ERROR,
    ST_CLOSED,
    ST_DECODE_ERROR,
    ST_DEVICE_FAULT,
    ST_NO_NEW_DATA,
    ST_STALE,
    ST_TX_FAILED,
    Feedback,
    IOSetupError,
    PlantIO,
)
from presscontrol.params import param

# linux/can/error.h: error class bits in the CAN ID of an error frame, and data[1] controller status bits
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

_SENSOR_SLOTS = ("x1_m", "p1_pa", "p2_pa")
_MAX_DELAY_S = 60.0  # a kernel timestamp further from now than this is not believed
_LIVE_STEP_MAX_S = 0.02  # the most one read-to-read interval adds to a consumer timeout (a longer gap is our own stall)


@dataclass(frozen=True)
class CanParams:
    """The CAN backend (``can:`` in press.yaml). The frames, IDs, node-id and bitrate are the frame map's
    (``frame_map:``); the cycle's pacing is the loop's (``loop.pacing``)."""

    interface: str = param("socketcan", "-", "python-can interface: socketcan on the press, virtual for in-process tests", choices=("socketcan", "virtual"))
    channel: str = param("can0", "-", "CAN network interface (can0 on the press, vcan0 for HIL tests)")
    node_id: int | None = param(None, "-", "node-id that NMT start addresses (null: the frame map's node_id; when given it must equal it)", 1, 127)
    nmt_start: bool = param(True, "-", "send NMT start to the node at open (false: another NMT master starts it)")
    check_link: bool = param(True, "-", "socketcan: at open, check that the link exists, is up, not bus-off and runs at the frame map's bitrate (ip -details -json link show)")
    receive_buffer_bytes: int = param(262144, "byte", "SO_RCVBUF asked for the socket (the kernel caps it at net.core.rmem_max; 0 = leave the default)", 0, 1 << 28)
    min_txqueuelen: int = param(100, "frames", "a link with a shorter transmit queue is noted at open (the default 10 overflows easily: python-can #310)", 0, 100000)

    def check_against(self, fm: FrameMap) -> list:
        if self.node_id is not None and self.node_id != fm.node_id:
            return [("node_id", self.node_id, f"the frame map's node_id 0x{fm.node_id:02X} ({fm.source}) or null")]
        return []


class CanIO(PlantIO):
    """The CAN backend. ``bus`` may be given (tests: a python-can bus, or any object with ``send``/``recv``/
    ``shutdown``); otherwise ``open()`` creates it from ``params``."""

    name = "can"

    def __init__(self, frame_map: FrameMap, params: CanParams | None = None, pacing: str = "timer", bus=None):
        super().__init__()
        import can  # noqa: F401 - fail at construction, not in the cycle, if python-can is missing

        params = params or CanParams()
        problems = params.check_against(frame_map)
        if pacing not in ("timer", "bus"):
            problems.append(("pacing", pacing, "'timer' or 'bus'"))
        if problems:
            raise ConfigError(problems)
        self.fm = frame_map
        self.params = params
        self.pacing = pacing
        self.bus = bus
        self._own_bus = bus is None
        self._open = False
        self._fileno = None
        self.link: dict = {}
        self.notes: list[str] = []

        rx = fm_rx = frame_map.frames_for("rx")
        self._slot = {f.id: i for i, f in enumerate(fm_rx)}   # rx ID -> slot
        self._dlc = [f.dlc for f in rx]
        self._latest = [None] * len(rx)                         # newest message per slot since the last read
        # sensor frames: slot, codec, out list, (out index, feedback slot) pairs
        self._sensor = []
        for f in frame_map.sensor_frames:
            pairs = [(s.index, _SENSOR_SLOTS.index(s.name)) for s in f.signals if s.name in _SENSOR_SLOTS]
            self._sensor.append((self._slot[f.id], f.codec.decode_into, [0.0] * len(f.signals), tuple(pairs)))
        self._is_sensor = [False] * len(rx)
        for slot, *_ in self._sensor:
            self._is_sensor[slot] = True
        self._sensor_stamp = [-math.inf] * len(self._sensor)     # per sensor frame, caller's clock
        self._sensor_seen = [False] * len(self._sensor)
        self._sensor_timeout = min(f.timeout_s for f in frame_map.sensor_frames)
        self._sensor_pending = 0
        # samples = frames of the first sensor frame received since the last read: Feedback.seq counts
        # samples, not reads, so that after a controller stall the bus-paced time base advances by every
        # sample the device sent (RtLoop: T x the increase of seq)
        self._primary_slot = self._sensor[0][0]
        self._samples_pending = 0
        self._values = [0.0, 0.0, 0.0]
        # device status frame (optional)
        self._status = None
        if DEVICE_ALIVE_SIGNAL in frame_map.signals or DEVICE_STATUS_SIGNAL in frame_map.signals:
            sig = frame_map.signals.get(DEVICE_ALIVE_SIGNAL) or frame_map.signals[DEVICE_STATUS_SIGNAL]
            f = sig.frame
            if f.direction == "rx":
                a = f.by_name.get(DEVICE_ALIVE_SIGNAL)
                s = f.by_name.get(DEVICE_STATUS_SIGNAL)
                pm = f.by_name.get(PERMISSIVE_SIGNAL)
                self._status = (self._slot[f.id], f.codec.decode_into, [0.0] * len(f.signals),
                                a.index if a else -1, s.index if s else -1,
                                (1 << a.length_bits) - 1 if a else 0, pm.index if pm else -1)
        self._dev_alive = -1
        # EMCY and heartbeat
        emcy = frame_map.service("emcy")
        self._emcy_slot = self._slot[emcy.id]
        self._emcy_decode = emcy.codec.decode_into
        self._emcy_out = [0.0] * len(emcy.signals)
        self._emcy_code_i = emcy.by_name["emcy_code"].index
        hb = frame_map.service("heartbeat")
        self._hb_slot = self._slot[hb.id]
        self._hb_decode = hb.codec.decode_into
        self._hb_out = [0.0] * len(hb.signals)
        self._hb_state_i = hb.by_name["nmt_state"].index
        self._hb_timeout = hb.timeout_s
        # the consumer side of the map's heartbeat and status-PDO timeouts (CiA 301 heartbeat consumer, RPDO
        # event timer): judged in the controller's live time (a read-to-read interval counts at most
        # _LIVE_STEP_MAX_S, so that a stall of the controller itself is not blamed on the node, whose frames
        # were waiting in the socket) and, for the status PDO, in sensor samples (it is sent on SYNC every
        # period_s / sensor period-th sample: a stall of the SYNC producer delays both alike)
        self._hb_live_s = 0.0
        self._last_read_s = None
        self._status_samples = 0
        self._status_limit = 0
        if self._status is not None:
            sf = frame_map.signals.get(DEVICE_ALIVE_SIGNAL, frame_map.signals.get(DEVICE_STATUS_SIGNAL)).frame
            sens_period = frame_map.sensor_frames[0].period_s or frame_map.cycle_s or 1e-3
            if sf.timeout_s:
                self._status_limit = max(1, int(math.ceil(sf.timeout_s / sens_period - 1e-9)))
        self._hb_msg = None
        self._hb_stamp = -math.inf
        self._hb_seen = False
        self._bus_error_seen = False
        self._decode_error_seen = False

        # preallocated transmit messages

        cmd = frame_map.command_frame
        self._cmd_encode = cmd.codec.encode_into
        self._cmd_vals = [0.0] * len(cmd.signals)
        self._i_u = cmd.by_name["u_v"].index
        self._i_hold = cmd.by_name["holding_valve_open"].index
        self._i_alive = cmd.by_name["alive"].index
        self._alive_mask = (1 << cmd.by_name["alive"].length_bits) - 1
        self._alive = 0
        self._cmd_msg = can.Message(arbitration_id=cmd.id, is_extended_id=False, data=cmd.codec.new_buffer())
        sync = frame_map.service("sync")
        self._sync_msg = can.Message(arbitration_id=sync.id, is_extended_id=False, data=sync.codec.new_buffer())
        self._send_sync = pacing == "timer"
        nmt = frame_map.service("nmt")
        self._nmt = nmt

    # ------------------------------------------------------------------------------------------ set-up
    def can_filters(self) -> list[dict]:
        """The kernel receive filters: the map's rx IDs, standard frames only."""
        return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in self.fm.rx_ids]

    def open(self) -> None:
        p = self.params
        if self.bus is None:
            import can

            if p.interface == "socketcan":
                if p.check_link:
                    self.link = check_socketcan_link(p.channel, self.fm.bitrate_bps, p.min_txqueuelen)
                    self.notes.extend(self.link.get("notes", []))
                kwargs = dict(can_filters=self.can_filters(), receive_own_messages=False)
            else:
                # virtual: filters would be applied in Python (no kernel) and would drop error frames; the
                # backend ignores unknown IDs itself
                kwargs = dict(receive_own_messages=False)
                self.link = {"channel": p.channel, "kind": p.interface, "notes": []}
            try:
                self.bus = can.Bus(interface=p.interface, channel=p.channel, **kwargs)
            except (OSError, can.CanError, ValueError, ImportError) as exc:
                raise IOSetupError(f"CAN channel {p.channel!r} ({p.interface}): cannot open it: {exc}. "
                                   + _setup_hint(p.channel)) from None
            self._own_bus = True
        sock = getattr(self.bus, "socket", None)
        if sock is not None and p.receive_buffer_bytes:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, p.receive_buffer_bytes)
                got = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
                self.link["rcvbuf_bytes"] = got
                if got < p.receive_buffer_bytes:  # Linux reports twice what it grants
                    self.notes.append(f"receive buffer {got} bytes < the {p.receive_buffer_bytes} asked for "
                                      f"(raise net.core.rmem_max)")
            except OSError as exc:
                self.notes.append(f"could not set SO_RCVBUF: {exc}")
        try:
            fileno = self.bus.fileno()
            self._fileno = fileno if isinstance(fileno, int) and fileno >= 0 else None
        except (NotImplementedError, AttributeError, OSError, ValueError):
            self._fileno = None
        self._open = True
        if p.nmt_start:
            if not self.send_nmt(NMT_START):
                raise IOSetupError(f"CAN channel {p.channel!r}: NMT start to node 0x{self.fm.node_id:02X} could "
                                   f"not be sent ({self._last_error}); is the bus off or the transmit queue full?")

    def send_nmt(self, command: int, node: int | None = None) -> bool:
        """Send an NMT command (outside the cycle). True if it went out."""
        import can

        nmt = self._nmt
        vals = [0.0] * len(nmt.signals)
        vals[nmt.by_name["nmt_command"].index] = command
        vals[nmt.by_name["nmt_node"].index] = self.fm.node_id if node is None else node
        msg = can.Message(arbitration_id=nmt.id, is_extended_id=False, data=nmt.codec.encode(vals))
        try:
            self.bus.send(msg)
            self.health.tx_frames += 1.0
            return True
        except Exception as exc:  # noqa: BLE001
            self._last_error = repr(exc)
            self.health.tx_fail += 1.0
            return False

    _last_error = ""

    def describe_link(self) -> str:
        """One line about the channel as found at open, plus the notes."""
        lk = self.link
        parts = [f"{self.params.interface} {self.params.channel}"]
        for k in ("kind", "state", "bitrate", "txqlen", "rcvbuf_bytes"):
            if lk.get(k) is not None:
                parts.append(f"{k} {lk[k]}")
        return ", ".join(parts) + "".join(f"\n  note: {n}" for n in self.notes)

    def close(self) -> None:
        if self.bus is not None:
            self.safe_output()
            if self._own_bus:
                try:
                    self.bus.shutdown()
                except Exception:  # noqa: BLE001 - closing must not fail
                    pass
                self.bus = None
        self._open = False

    def safe_output(self) -> None:
        if self.bus is None:
            return
        was_open = self._open
        self._open = True
        try:
            self.write(0.0, False)
        except Exception:  # noqa: BLE001
            pass
        self._open = was_open

    # ------------------------------------------------------------------------------------------ the cycle
    def _handle(self, msg) -> None:
        """One received message (drain and wait_feedback)."""
        h = self.health
        if msg.is_error_frame:
            self._error_frame(msg)
            return
        slot = self._slot.get(msg.arbitration_id)
        if slot is None or msg.is_extended_id or msg.is_remote_frame:
            return
        data = msg.data
        if len(data) != self._dlc[slot]:
            h.decode_errors += 1.0
            self._decode_error_seen = True
            return
        h.rx_frames += 1.0
        if slot == self._emcy_slot:
            out = self._emcy_out
            self._emcy_decode(data, out)
            h.emcy_count += 1.0
            h.emcy_code = out[self._emcy_code_i]
            return
        if slot == self._hb_slot:
            out = self._hb_out
            self._hb_decode(data, out)
            h.device_state = float(int(out[self._hb_state_i]) & 0x7F)
            self._hb_msg = msg
            return
        if self._is_sensor[slot]:
            self._sensor_pending += 1
            if slot == self._primary_slot:
                self._samples_pending += 1
            h.device_state = float(STATE_OPERATIONAL)   # PDOs are only sent in operational
        self._latest[slot] = msg

    def _error_frame(self, msg) -> None:
        h = self.health
        h.error_frames += 1.0
        self._bus_error_seen = True
        cls = msg.arbitration_id
        d = msg.data
        n = len(d)
        if cls & CAN_ERR_BUSOFF:
            h.bus_off = 1.0
        if cls & CAN_ERR_RESTARTED:
            h.bus_off = 0.0
            h.error_passive = 0.0
            h.error_warning = 0.0
            h.bus_restarts += 1.0
        if cls & CAN_ERR_CRTL and n > 1:
            c = d[1]
            if c & CAN_ERR_CRTL_RX_OVERFLOW:
                h.rx_overflow += 1.0
            if c & CAN_ERR_CRTL_TX_OVERFLOW:
                h.tx_overflow += 1.0
            if c & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
                h.error_warning = 1.0
            if c & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
                h.error_passive = 1.0
            if c & CAN_ERR_CRTL_ACTIVE:
                h.error_passive = 0.0
                h.error_warning = 0.0
                h.bus_off = 0.0
        if cls & CAN_ERR_ACK:
            h.ack_errors += 1.0
        if cls & CAN_ERR_CNT and n > 7:
            h.tx_error_counter = float(d[6])
            h.rx_error_counter = float(d[7])

    def _drain(self) -> None:
        recv = self.bus.recv
        handle = self._handle
        try:
            while True:
                msg = recv(timeout=0)
                if msg is None:
                    return
                handle(msg)
        except Exception:  # noqa: BLE001 - interface down etc.: counted, never raised in the cycle
            self.health.rx_fail += 1.0
            self._bus_error_seen = True

    def read(self, now_s: float, fb: Feedback) -> int:
        h = self.health
        if not self._open or self.bus is None:
            fb.fresh = False
            return ST_CLOSED | ST_NO_NEW_DATA
        self._drain()
        st = OK
        latest = self._latest
        wall = -1.0
        fresh = False
        values = self._values
        stamps = self._sensor_stamp
        for k, (slot, decode, out, pairs) in enumerate(self._sensor):
            msg = latest[slot]
            if msg is None:
                continue
            latest[slot] = None
            decode(msg.data, out)
            for i, j in pairs:
                values[j] = out[i]
            if wall < 0.0:
                wall = time.time()
            delay = wall - msg.timestamp
            if not 0.0 <= delay <= _MAX_DELAY_S:
                delay = 0.0
            stamps[k] = now_s - delay
            self._sensor_seen[k] = True
            fresh = True
        self._sensor_pending = 0
        if self._status is not None:
            slot, decode, out, ia, ist, mask, ipm = self._status
            msg = latest[slot]
            if msg is not None:
                latest[slot] = None
                self._status_samples = 0
                decode(msg.data, out)
                if ia >= 0:
                    a = int(out[ia])
                    if self._dev_alive >= 0 and a != ((self._dev_alive + 1) & mask):
                        h.alive_errors += 1.0
                    self._dev_alive = a
                if ist >= 0:
                    h.device_status = out[ist]
                if ipm >= 0:
                    h.permissive = 1.0 if out[ipm] else 0.0
        for i in range(len(latest)):  # anything else decoded only by tools; keep the slots clear
            latest[i] = None
        hb_new = self._hb_msg is not None
        if hb_new:
            if wall < 0.0:
                wall = time.time()
            delay = wall - self._hb_msg.timestamp
            if not 0.0 <= delay <= _MAX_DELAY_S:
                delay = 0.0
            self._hb_stamp = now_s - delay
            self._hb_seen = True
            self._hb_msg = None
        if self._hb_seen:
            h.heartbeat_age_s = now_s - self._hb_stamp
        # heartbeat consumer: live time since the newest heartbeat (or since the first read, if none came yet)
        last = self._last_read_s
        self._last_read_s = now_s
        if last is not None:
            d = now_s - last
            if d > _LIVE_STEP_MAX_S:
                d = _LIVE_STEP_MAX_S
            elif d < 0.0:
                d = 0.0
            self._hb_live_s += d
        if hb_new:
            d = now_s - self._hb_stamp
            self._hb_live_s = d if 0.0 <= d <= _LIVE_STEP_MAX_S else 0.0
        if self._hb_timeout is not None and self._hb_live_s > self._hb_timeout:
            h.heartbeat_lost = float(self.fm.node_id)
        else:
            h.heartbeat_lost = 0.0

        # the sample
        oldest = min(stamps)
        if fresh:
            fb.x1_m = values[0]
            fb.p1_pa = values[1]
            fb.p2_pa = values[2]
            n = self._samples_pending
            self._samples_pending = 0
            fb.seq += n if n > 0 else 1
            self._status_samples += n if n > 0 else 1
            fb.valid = all(self._sensor_seen)
            fb.stamp_s = oldest
            h.rx_missed_cycles = 0.0
        else:
            h.rx_missed_cycles += 1.0
            st |= ST_NO_NEW_DATA
        fb.fresh = fresh
        age = now_s - oldest
        fb.age_s = age
        h.sensor_age_s = age
        if not fresh and age > self._sensor_timeout:
            st |= ST_STALE
        if self._bus_error_seen or h.bus_off or h.error_passive:
            st |= ST_BUS_ERROR
            self._bus_error_seen = False
        if self._decode_error_seen:
            st |= ST_DECODE_ERROR
            self._decode_error_seen = False
        if self._status_limit and self._status_samples > self._status_limit:
            h.status_lost = float(self.fm.node_id)
        else:
            h.status_lost = 0.0
        ds = h.device_state
        if h.emcy_code != 0.0 or (ds >= 0.0 and ds != STATE_OPERATIONAL) or h.heartbeat_lost or h.status_lost:
            st |= ST_DEVICE_FAULT
        return st

    def write(self, u_v: float, holding_valve_open: bool) -> int:
        h = self.health
        if not self._open or self.bus is None:
            h.tx_fail += 1.0
            return ST_CLOSED | ST_TX_FAILED
        self._alive = a = (self._alive + 1) & self._alive_mask
        vals = self._cmd_vals
        vals[self._i_u] = u_v
        vals[self._i_hold] = holding_valve_open
        vals[self._i_alive] = a
        st = OK
        msg = self._cmd_msg
        try:
            self._cmd_encode(msg.data, vals)
            self.bus.send(msg)
            h.tx_frames += 1.0
        except Exception:  # noqa: BLE001 - can.CanOperationError (queue full, bus off) and anything else
            h.tx_fail += 1.0
            st = ST_TX_FAILED
        if self._send_sync:
            try:
                self.bus.send(self._sync_msg)
                h.tx_frames += 1.0
            except Exception:  # noqa: BLE001
                h.tx_fail += 1.0
                st = ST_TX_FAILED
        return st

    def wait_feedback(self, timeout_s: float) -> bool:
        if not self._open or self.bus is None:
            return False
        if self._sensor_pending:
            return True
        deadline = time.monotonic() + timeout_s
        fd = self._fileno
        while True:
            self._drain()
            if self._sensor_pending:
                return True
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            try:
                if fd is not None:
                    select.select((fd,), (), (), left)
                else:
                    msg = self.bus.recv(timeout=left)
                    if msg is not None:
                        self._handle(msg)
            except Exception:  # noqa: BLE001
                self.health.rx_fail += 1.0
                return False

    @property
    def alive(self) -> int:
        """The alive count of the last command sent."""
        return self._alive


# ---------------------------------------------------------------------------------------------- the link


def _setup_hint(channel: str) -> str:
    if channel.startswith("vcan"):
        return (f"Create it: sudo modprobe vcan && sudo ip link add dev {channel} type vcan && "
                f"sudo ip link set up {channel} (or run the HIL tests through hil/run)")
    return (f"Check the adapter and bring the link up at the frame map's bitrate: sudo ip link set {channel} "
            f"type can bitrate 1000000 restart-ms 100 && sudo ip link set up {channel} (or systemd-networkd "
            f"[CAN] BitRate=)")


def check_socketcan_link(channel: str, bitrate_bps: int, min_txqueuelen: int = 100, ip_json: str | None = None) -> dict:
    """What the system shows about ``channel``: kind (can/vcan), state, bitrate, txqueuelen; notes for the
    operator. Raises IOSetupError if it does not exist, is down, is bus-off or runs at another bitrate.
    ``ip_json`` (tests) replaces the output of ``ip -details -json link show CHANNEL``."""
    info: dict = {"channel": channel, "notes": []}
    if ip_json is None:
        ip = shutil.which("ip")
        if ip is None:
            if not Path(f"/sys/class/net/{channel}").exists():
                raise IOSetupError(f"CAN channel {channel!r} does not exist (no /sys/class/net/{channel}). "
                                   + _setup_hint(channel))
            info["notes"].append("the 'ip' tool (iproute2) is missing: link state and bitrate not checked")
            return info
        try:
            res = subprocess.run([ip, "-details", "-json", "link", "show", channel], capture_output=True,
                                 text=True, timeout=5)
        except (OSError, subprocess.SubprocessError) as exc:
            info["notes"].append(f"could not run ip: {exc}; link not checked")
            return info
        if res.returncode != 0:
            msg = (res.stderr or res.stdout).strip()
            raise IOSetupError(f"CAN channel {channel!r} does not exist ({msg or 'ip link show failed'}). "
                               + _setup_hint(channel))
        ip_json = res.stdout
    try:
        data = json.loads(ip_json)
        link = data[0] if isinstance(data, list) else data
    except (ValueError, IndexError, KeyError):
        info["notes"].append("could not parse 'ip -details -json link show' output; link not checked")
        return info
    linkinfo = link.get("linkinfo") or {}
    kind = linkinfo.get("info_kind")
    info["kind"] = kind
    flags = link.get("flags") or []
    operstate = link.get("operstate")
    info["txqlen"] = link.get("txqlen")
    up = "UP" in flags
    info["state"] = operstate if operstate and operstate != "UNKNOWN" else ("UP" if up else "DOWN")
    if link.get("link_type") not in (None, "can") or kind not in (None, "can", "vcan", "vxcan"):
        raise IOSetupError(f"network interface {channel!r} is not a CAN interface (link type "
                           f"{link.get('link_type')!r}, kind {kind!r})")
    if not up:
        raise IOSetupError(f"CAN channel {channel!r} is down. Bring it up: sudo ip link set up {channel}"
                           + ("" if kind == "vcan" else f" (after: sudo ip link set {channel} type can bitrate {bitrate_bps} restart-ms 100)"))
    data_ = linkinfo.get("info_data") or {}
    if kind == "can":
        can_state = data_.get("state")
        info["can_state"] = can_state
        bt = data_.get("bittiming") or {}
        rate = bt.get("bitrate")
        info["bitrate"] = rate
        if can_state == "BUS-OFF":
            raise IOSetupError(f"CAN channel {channel!r} is bus-off. Restart it (sudo ip link set {channel} type can "
                               f"restart) and set automatic restart (restart-ms 100); check wiring and termination")
        if can_state == "ERROR-PASSIVE":
            info["notes"].append(f"{channel} is error-passive at open: check wiring, termination and that the node is powered")
        if rate is None:
            info["notes"].append(f"{channel} shows no bitrate: not checked")
        elif int(rate) != int(bitrate_bps):
            raise IOSetupError(f"CAN channel {channel!r} runs at {rate} bit/s, the frame map needs {bitrate_bps} bit/s: "
                               f"sudo ip link set {channel} down && sudo ip link set {channel} type can bitrate "
                               f"{bitrate_bps} restart-ms 100 && sudo ip link set {channel} up")
        if not data_.get("restart_ms"):
            info["notes"].append(f"{channel} has no automatic bus-off restart (restart-ms 0): a bus-off stays until restarted by hand")
    else:
        info["notes"].append(f"{channel} is a {kind or 'non-CAN-controller'} link: no bitrate to check (the frame map says {bitrate_bps} bit/s)")
    q = info.get("txqlen")
    if isinstance(q, int) and q < min_txqueuelen:
        info["notes"].append(f"{channel} txqueuelen {q} < {min_txqueuelen}: sends fail with 'No buffer space available' "
                             f"under load; sudo ip link set {channel} txqueuelen 1000")
    return info


__all__ = ["CanIO", "CanParams", "check_socketcan_link"]
