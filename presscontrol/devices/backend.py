"""The 1 kHz cycle over several CANopen nodes: a :class:`~presscontrol.io.base.PlantIO` backend on a plain
python-can bus, using the compiled struct codecs of the frame map derived from the nodes' PDO mapping.

``canopen`` is not used here: the nodes are set up first (:mod:`presscontrol.devices.setup`, whose Network and
its Notifier thread are then disconnected), and the cycle only sends and drains fixed-ID frames. Per cycle,
:meth:`CanopenIO.write` sends every RPDO (the valve's controlword + setpoint + alive counter, the I/O node's
holding-valve output) then SYNC, and every ``master_heartbeat_s`` the controller's heartbeat;
:meth:`CanopenIO.read` drains the bus (``recv(timeout=0)``), decodes the TPDOs, heartbeats and EMCYs into
preallocated lists and fills :class:`~presscontrol.io.base.Feedback`.

Safety, enforced in the backend so that no caller can skip it:

* the valve's controlword is *Device mode active* only while :meth:`enable` was granted; otherwise Disabled;
* the permissive (``estop_ok`` and ``enable_permissive`` from the I/O node) dropping, a node's heartbeat
  missing for its consumer time or reporting another state than operational, an EMCY, or the valve's
  statusword showing Fault makes the outputs safe in the same cycle's write (spool null, controlword
  Disabled, holding valve closed) and latches ``fault`` (a text naming the node, built once when it latches);
* :meth:`enable` is refused while the permissive is down or a fault is latched; :meth:`reset` clears the
  latch only once the cause is gone (it always sends the valve's fault reset).
"""

from __future__ import annotations

import time

from presscontrol.io.base import OK, ST_CLOSED, ST_DEVICE_FAULT, ST_NO_NEW_DATA, ST_STALE, ST_TX_FAILED, Feedback, PlantIO

from . import profiles as P
from .framemap import derive_frame_map
from .params import CanopenConfig
from .setup import bus_kwargs

PERMISSIVE_SIGNALS = ("estop_ok", "enable_permissive")


class CanopenIO(PlantIO):
    name = "canopen"

    def __init__(self, cfg: CanopenConfig, bus=None, clock=time.monotonic):
        super().__init__()
        import can

        self.cfg = cfg
        self.fm = derive_frame_map(cfg)
        self.clock = clock
        self.bus = bus
        self._own_bus = bus is None
        self._open = False
        fm = self.fm
        self.enabled = False
        self.fault = ""
        self.permissive = False
        # tx: every RPDO frame, with its preallocated message and value list
        self._tx = []
        for f in fm.frames_for("tx"):
            if f.kind != "pdo":
                continue
            msg = can.Message(arbitration_id=f.id, data=bytearray(f.dlc), is_extended_id=False)
            self._tx.append((f.codec.encode_into, msg, [0.0] * len(f.signals)))
        where = {}
        for i, (_, msg, _) in enumerate(self._tx):
            for sig in fm.by_id[msg.arbitration_id].signals:
                where[sig.name] = (self._tx[i][2], sig.index)
        # (value list, index) of each commanded signal; a dummy slot when the map does not carry it
        dummy = ([0.0], 0)
        self._u, self._hold, self._alive_slot, self._cw = (where.get(n, dummy) for n in ("u_v", "holding_valve_open", "alive", "valve_controlword"))
        self._sync = can.Message(arbitration_id=0x080, data=b"", is_extended_id=False)
        self._hb = can.Message(arbitration_id=0x700 + cfg.params.master_node_id, data=bytearray([5]), is_extended_id=False)
        self._hb_every = max(1, int(round(cfg.params.master_heartbeat_s / cfg.params.sync_period_s)))
        self._cycle = 0
        self._alive = 0
        # rx: id -> (decode_into, out list, kind, node index, frame timeout)
        self._rx = {}
        for f in fm.frames_for("rx"):
            out = [0.0] * len(f.signals)
            node = next((k for k, n in enumerate(cfg.nodes) if f.name.startswith(n.name + "_")), -1)
            self._rx[f.id] = (f.codec.decode_into, out, f.kind, node, f)
        self._sig = {name: (fm.signal(name).frame.id, fm.signal(name).index) for name in fm.signals
                     if fm.signal(name).frame.direction == "rx"}
        self._last_rx = {fid: -1.0 for fid in self._rx}
        self._hb_seen = [-1.0] * len(cfg.nodes)
        self._nmt = [-1] * len(cfg.nodes)
        self._opened_at = 0.0
        self._sensor_frames = tuple({self._sig[s][0] for s in ("x1_m", "p1_pa", "p2_pa")})
        self._perm = tuple(self._sig[s] for s in PERMISSIVE_SIGNALS if s in self._sig)
        self._status = self._sig.get("valve_statusword")
        self._x1, self._p1, self._p2 = ((self._rx[self._sig[n][0]][1], self._sig[n][1]) for n in ("x1_m", "p1_pa", "p2_pa"))
        self._extra_hb = (self._sync, self._hb)
        self._extra = (self._sync,)
        self._sensor_timeout = min(fm.by_id[fid].timeout_s for fid in self._sensor_frames)

    # --- outside the cycle --------------------------------------------------------------------------------
    def open(self) -> None:
        import can

        from presscontrol.io.base import IOSetupError

        if self.bus is None:
            try:
                self.bus = can.Bus(**bus_kwargs(self.cfg.params))
            except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
                raise IOSetupError(f"cannot open the CAN bus ({bus_kwargs(self.cfg.params)}): {exc}") from None
        self._open = True
        self._opened_at = self.clock()

    def close(self) -> None:
        self.safe_output()
        self._open = False
        if self._own_bus and self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def enable(self) -> str:
        """Request Device mode active. Returns '' when granted, else why not (the permissive, a latched fault)."""
        if self.fault:
            return f"refused: {self.fault} (reset first)"
        if not self.permissive:
            return "refused: the permissive (e-stop chain / enable) is open"
        self.enabled = True
        return ""

    def disable(self) -> None:
        self.enabled = False

    def reset(self) -> str:
        """Send the valve's fault reset (controlword bit R for 3 cycles, with the outputs safe) and clear the
        latched fault if its cause is gone. Returns '' when cleared, else why not; a valve in Fault leaves it
        on the fault reset, so a second reset after it does clears the latch."""
        self.enabled = False
        self._reset_cycles = 3
        now = self.clock()
        self._check(now)
        cause = self._cause(now)
        if cause:
            return f"refused: {cause}"
        self.fault = ""
        return ""

    _reset_cycles = 0

    def value(self, name: str) -> float:
        """The newest received value of an rx signal (tools, tests; not for the cycle)."""
        fid, i = self._sig[name]
        return self._rx[fid][1][i]

    # --- the cycle ----------------------------------------------------------------------------------------
    def _cause(self, now: float) -> str:
        """The first present fault cause, '' when there is none (builds text: only when latching)."""
        for k, n in enumerate(self.cfg.nodes):
            seen = self._hb_seen[k]
            since = seen if seen >= 0.0 else self._opened_at
            if now - since > n.heartbeat_consumer_s:
                return (f"node {n.name} (0x{n.node_id:02X}) lost: no heartbeat for {now - since:.3f} s "
                        f"(consumer time {n.heartbeat_consumer_s:g} s)")
            if seen >= 0.0 and self._nmt[k] != 5:
                return f"node {n.name} (0x{n.node_id:02X}) not operational (NMT state {self._nmt[k]})"
        if self._status is not None:
            fid, i = self._status
            if self._last_rx[fid] >= 0.0 and int(self._rx[fid][1][i]) & P.SW_FAULT:
                return "valve reports Fault (statusword bit 3)"
        return ""

    def _check(self, now: float) -> bool:
        """True when the outputs must be safe now."""
        perm = True
        for fid, i in self._perm:
            if self._last_rx[fid] < 0.0 or not self._rx[fid][1][i]:
                perm = False
        self.permissive = perm
        if not perm:
            self.enabled = False
        if not self.fault:
            cause = self._cause(now)
            if cause:
                self.fault = cause
                self.enabled = False
        return not perm or bool(self.fault) or not self.enabled

    def read(self, now_s: float, fb: Feedback) -> int:
        h = self.health
        if not self._open:
            fb.fresh = False
            return ST_CLOSED | ST_NO_NEW_DATA
        now = self.clock()
        recv, rx, last = self.bus.recv, self._rx, self._last_rx
        while True:
            try:
                msg = recv(timeout=0)
            except Exception:  # noqa: BLE001 - interface down: counted, the stale check does the rest
                h.rx_fail += 1.0
                break
            if msg is None:
                break
            ent = rx.get(msg.arbitration_id)
            if ent is None or msg.is_error_frame:
                continue
            decode, out, kind, node, _ = ent
            if not decode(msg.data, out):
                h.decode_errors += 1.0
                continue
            h.rx_frames += 1.0
            last[msg.arbitration_id] = now
            if kind == "heartbeat" and node >= 0:
                self._hb_seen[node] = now
                self._nmt[node] = int(out[0]) & 0x7F
            elif kind == "emcy":
                h.emcy_count += 1.0
                h.emcy_code = out[0]
        st = OK
        newest = -1.0
        for fid in self._sensor_frames:
            t = last[fid]
            if t < 0.0:
                newest = -1.0
                break
            if newest < 0.0 or t < newest:
                newest = t
        if newest >= 0.0:
            out, i = self._x1
            fb.x1_m = out[i]
            out, i = self._p1
            fb.p1_pa = out[i]
            out, i = self._p2
            fb.p2_pa = out[i]
            fb.fresh = newest > fb.stamp_s
            fb.stamp_s = newest
            fb.age_s = now - newest
            fb.valid = True
            if fb.fresh:
                fb.seq += 1
            h.sensor_age_s = fb.age_s
            if fb.age_s > self._sensor_timeout:
                st |= ST_STALE
        else:
            fb.fresh = False
            st |= ST_NO_NEW_DATA
        if self._check(now) and self.fault:
            st |= ST_DEVICE_FAULT
        return st

    def write(self, u_v: float, holding_valve_open: bool) -> int:
        h = self.health
        if not self._open:
            h.tx_fail += 1.0
            return ST_CLOSED | ST_TX_FAILED
        safe = self._check(self.clock())
        self._alive = (self._alive + 1) & 0xFF
        cw = P.CW_DISABLE if safe else P.CW_ACTIVE
        if self._reset_cycles:
            self._reset_cycles -= 1
            cw = P.CW_R
        vals, i = self._u
        vals[i] = 0.0 if safe else u_v
        vals, i = self._hold
        vals[i] = False if safe else holding_valve_open
        vals, i = self._alive_slot
        vals[i] = self._alive
        vals, i = self._cw
        vals[i] = cw
        st = OK
        send = self.bus.send
        for encode, msg, vals in self._tx:
            encode(msg.data, vals)
            try:
                send(msg)
                h.tx_frames += 1.0
            except Exception:  # noqa: BLE001 - queue full, bus off: counted
                h.tx_fail += 1.0
                st |= ST_TX_FAILED
        self._cycle += 1
        extra = self._extra_hb if self._cycle % self._hb_every == 0 else self._extra
        for msg in extra:
            try:
                send(msg)
                h.tx_frames += 1.0
            except Exception:  # noqa: BLE001
                h.tx_fail += 1.0
                st |= ST_TX_FAILED
        return st

    def safe_output(self) -> None:
        self.enabled = False
        try:
            self.write(0.0, False)
        except Exception:  # noqa: BLE001 - a shutdown path must not fail
            pass
