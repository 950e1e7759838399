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

In the RT loop (:func:`open_backend`, ``pressctl run --backend canopen`` and pressd): :meth:`open` opens the
bus, configures every node through ``canopen`` on that same bus (:func:`presscontrol.devices.setup.configure`;
its Notifier is stopped again before the cycle) and the first :meth:`write` sends NMT start, so the nodes'
consumers of the controller's heartbeat start with the cycle that feeds them; :meth:`close` sends them NMT stop
(valve Disabled, I/O outputs to their error values). The valve's enable follows the
loop (``enable_on_hold``): the loop opens the holding valve exactly while it runs closed loop, so a write with
``holding_valve_open`` requests Device mode active (granted as by :meth:`enable`) and one without it disables the valve.
The controller's heartbeat goes out every ``master_heartbeat_s`` of wall time (also in bus pacing, where
cycles follow the devices); :meth:`wait_feedback` (bus pacing) sleeps in ``select`` until the next complete
sensor sample.

Per-node health: the backend's ``extra_columns`` (recorded every cycle, read by pressd's status) are, per node
``co_<name>_nmt`` (NMT state of its last heartbeat, -1 before one), ``co_<name>_hb_age_s`` (age of that
heartbeat), ``co_<name>_emcy`` (code of its last EMCY, 0 none) and ``co_<name>_lost`` (1 once its loss or
leaving OPERATIONAL latched). :class:`~presscontrol.io.base.Health` carries the summary: ``device_state`` (5
while every node is operational, else the first other state), ``heartbeat_age_s`` (the oldest),
``heartbeat_lost`` (node-id of the node whose fault latched), ``emcy_code``, ``permissive``. A node's
heartbeat must report OPERATIONAL within its consumer time after NMT start and never leave it after.
"""

from __future__ import annotations

import os
import dataclasses
import select
import time
from pathlib import Path

from presscontrol.errors import ConfigError
from presscontrol.io.base import OK, ST_CLOSED, ST_DEVICE_FAULT, ST_NO_NEW_DATA, ST_STALE, ST_TX_FAILED, Feedback, PlantIO

from . import profiles as P
from .framemap import derive_frame_map
from .params import CanopenConfig, load_canopen_config
from .setup import bus_kwargs, configure

PERMISSIVE_SIGNALS = ("estop_ok", "enable_permissive")


class CanopenIO(PlantIO):
    name = "canopen"

    def __init__(self, cfg: CanopenConfig, bus=None, clock=time.monotonic, set_up_nodes: bool = False,
                 enable_on_hold: bool = False):
        super().__init__()
        import can

        self.cfg = cfg
        self.set_up_nodes = bool(set_up_nodes)
        self.enable_on_hold = bool(enable_on_hold)
        self.setup_reports = []
        self._start_msgs = tuple(can.Message(arbitration_id=0x000, data=bytearray([0x01, n.node_id]), is_extended_id=False)
                                 for n in cfg.nodes) if set_up_nodes else ()
        self._started = not set_up_nodes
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
        self._hb_period = cfg.params.master_heartbeat_s
        self._next_hb = -1.0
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
        self._op_seen = [False] * len(cfg.nodes)   # OPERATIONAL reported since the start
        self._emcy = [0] * len(cfg.nodes)
        self._lost_node = -1                       # index of the node whose fault latched
        self._opened_at = 0.0
        self._started_at = 0.0
        self.extra_columns = tuple(f"co_{n.name}_{k}" for n in cfg.nodes for k in ("nmt", "hb_age_s", "emcy", "lost"))
        self.extra_values = [0.0] * len(self.extra_columns)
        for k in range(len(cfg.nodes)):
            self.extra_values[4 * k] = -1.0
            self.extra_values[4 * k + 1] = float("inf")
        self._pending = []
        self._fileno = None
        self._sensor_frames = tuple({self._sig[s][0] for s in ("x1_m", "p1_pa", "p2_pa")})
        self._perm = tuple((*self._sig[s], self._node_of(self._sig[s][0]).heartbeat_consumer_s)
                           for s in PERMISSIVE_SIGNALS if s in self._sig)
        self._status = self._sig.get("valve_statusword")
        self._x1, self._p1, self._p2 = ((self._rx[self._sig[n][0]][1], self._sig[n][1]) for n in ("x1_m", "p1_pa", "p2_pa"))
        self._seq_frame = self._sig["x1_m"][0]
        self._sensor_timeout = min(fm.by_id[fid].timeout_s for fid in self._sensor_frames)

    def _node_of(self, frame_id: int):
        k = self._rx[frame_id][3]
        return self.cfg.nodes[k]

    # --- outside the cycle --------------------------------------------------------------------------------
    def open(self) -> None:
        import can

        from presscontrol.io.base import IOSetupError

        if self.bus is None:
            try:
                self.bus = can.Bus(**bus_kwargs(self.cfg.params))
            except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
                hint = ""
                if not self.cfg.params.interface or not self.cfg.params.channel:  # null: python-can's own configuration
                    hint = (f" (interface/channel are null in {self.cfg.source}: python-can's configuration was used; set "
                            f"them there, or pass --interface and --channel)")
                raise IOSetupError(f"cannot open the CAN bus ({bus_kwargs(self.cfg.params)}): {exc}{hint}") from None
        if self.set_up_nodes:
            try:
                self.setup_reports = configure(self.bus, self.cfg)
            except BaseException:
                if self._own_bus:
                    self.bus.shutdown()
                    self.bus = None
                raise
        try:
            fd = self.bus.fileno()
            self._fileno = fd if isinstance(fd, int) and fd >= 0 else None
        except (NotImplementedError, AttributeError, OSError, ValueError):
            self._fileno = None
        self._open = True
        self._opened_at = self.clock()
        self._started_at = self._opened_at

    def close(self) -> None:
        self.safe_output()
        if self.set_up_nodes and self._started and self.bus is not None:
            # we started the nodes: NMT stop them (valve Disabled, I/O outputs to their error values) rather than
            # leave them to time out on the controller's heartbeat
            for n in self.cfg.nodes:
                self._send(_nmt_stop(n.node_id))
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
        self._lost_node = -1
        self.health.heartbeat_lost = 0.0
        ev = self.extra_values
        for k in range(len(self.cfg.nodes)):
            ev[4 * k + 3] = 0.0
        return ""

    def reset_faults(self) -> str:
        """The loop's fault reset (pressd's ``reset``): :meth:`reset`."""
        return self.reset()

    def nodes_status(self, now: float | None = None) -> list[dict]:
        """Per-node health now (tools, tests, ``pressctl run``'s summary; not for the cycle)."""
        now = self.clock() if now is None else now
        out = []
        for k, n in enumerate(self.cfg.nodes):
            seen = self._hb_seen[k]
            out.append({"name": n.name, "node_id": n.node_id, "nmt_state": P.NMT_STATE_NAMES.get(self._nmt[k], self._nmt[k]) if seen >= 0.0 else None,
                        "heartbeat_age_s": None if seen < 0.0 else round(now - seen, 4), "emcy_code": self._emcy[k],
                        "lost": self._lost_node == k})
        return out

    _reset_cycles = 0

    def value(self, name: str) -> float:
        """The newest received value of an rx signal (tools, tests; not for the cycle)."""
        fid, i = self._sig[name]
        return self._rx[fid][1][i]

    # --- the cycle ----------------------------------------------------------------------------------------
    def _cause(self, now: float) -> str:
        """The first present fault cause, '' when there is none (builds text: only when latching); sets
        ``_cause_node`` to the index of the node it names (-1: none)."""
        self._cause_node = -1
        started = self._started
        for k, n in enumerate(self.cfg.nodes):
            seen = self._hb_seen[k]
            since = seen if seen >= 0.0 else self._opened_at
            if now - since > n.heartbeat_consumer_s:
                self._cause_node = k
                return (f"node {n.name} (0x{n.node_id:02X}) lost: no heartbeat for {now - since:.3f} s "
                        f"(consumer time {n.heartbeat_consumer_s:g} s)")
            if not started or seen < 0.0 or self._nmt[k] == 5:
                continue
            if self._op_seen[k]:
                self._cause_node = k
                return (f"node {n.name} (0x{n.node_id:02X}) left OPERATIONAL: heartbeat reports "
                        f"{P.NMT_STATE_NAMES.get(self._nmt[k], self._nmt[k])}")
            if now - self._started_at > n.heartbeat_consumer_s:
                self._cause_node = k
                return (f"node {n.name} (0x{n.node_id:02X}) not operational {now - self._started_at:.3f} s after NMT start "
                        f"(heartbeat reports {P.NMT_STATE_NAMES.get(self._nmt[k], self._nmt[k])})")
        if self._status is not None:
            fid, i = self._status
            if self._last_rx[fid] >= 0.0 and int(self._rx[fid][1][i]) & P.SW_FAULT:
                valve = next((k for k, n in enumerate(self.cfg.nodes) if n.profile == "valve_cia408"), -1)
                self._cause_node = valve
                name = self.cfg.nodes[valve].name if valve >= 0 else "valve"
                return f"node {name} reports Fault (statusword bit 3)"
        return ""

    _cause_node = -1

    def _check(self, now: float) -> bool:
        """True when the outputs must be safe now."""
        perm = True
        last = self._last_rx
        for fid, i, stale_s in self._perm:       # a permissive not heard of for its node's consumer time is open
            t = last[fid]
            if t < 0.0 or now - t > stale_s or not self._rx[fid][1][i]:
                perm = False
        self.permissive = perm
        if not perm:
            self.enabled = False
        if not self.fault:
            cause = self._cause(now)
            if cause:
                self.fault = cause
                self.enabled = False
                k = self._cause_node
                self._lost_node = k
                if k >= 0:
                    self.health.heartbeat_lost = float(self.cfg.nodes[k].node_id)
                    self.extra_values[4 * k + 3] = 1.0
        return not perm or bool(self.fault) or not self.enabled

    def read(self, now_s: float, fb: Feedback) -> int:
        h = self.health
        if not self._open:
            fb.fresh = False
            return ST_CLOSED | ST_NO_NEW_DATA
        now = self.clock()
        rx, last = self._rx, self._last_rx
        pending = self._pending
        recv = self.bus.recv
        seq_frame = self._seq_frame
        samples = 0
        while True:
            if pending:
                msg = pending.pop(0)
            else:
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
            if msg.arbitration_id == seq_frame:
                samples += 1
            if kind == "heartbeat" and node >= 0:
                self._hb_seen[node] = now
                state = int(out[0]) & 0x7F
                self._nmt[node] = state
                if state == 5 and self._started:
                    self._op_seen[node] = True
            elif kind == "emcy":
                h.emcy_count += 1.0
                h.emcy_code = out[0]
                if node >= 0:
                    self._emcy[node] = int(out[0])
        ev = self.extra_values
        state = 5.0
        oldest = 0.0
        for k in range(len(self._nmt)):
            seen = self._hb_seen[k]
            if seen >= 0.0:
                age = now - seen
                ev[4 * k] = self._nmt[k]
                ev[4 * k + 1] = age
                if age > oldest:
                    oldest = age
            else:
                oldest = float("inf")
            ev[4 * k + 2] = self._emcy[k]
            if state == 5.0 and self._nmt[k] != 5:
                state = float(self._nmt[k])
        h.device_state = state
        h.heartbeat_age_s = oldest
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
            # valid only while every node's heartbeat says OPERATIONAL: before that a node ignores its RPDOs (a
            # valve not yet started would not take the command), so the loop must not arm and enable on the
            # transducers' samples alone; after the arm, a node leaving OPERATIONAL latches MEASUREMENT_INVALID
            fb.valid = state == 5.0
            if fb.fresh:
                fb.seq += samples if samples > 0 else 1   # one per displacement sample: bus pacing's time base
            h.sensor_age_s = fb.age_s
            if fb.age_s > self._sensor_timeout:
                st |= ST_STALE
        else:
            fb.fresh = False
            st |= ST_NO_NEW_DATA
        if self._check(now) and self.fault:
            st |= ST_DEVICE_FAULT
        h.permissive = 1.0 if self.permissive else 0.0
        return st

    def wait_feedback(self, timeout_s: float) -> bool:
        """Bus pacing: sleep (``select``, never spinning) until a sensor TPDO is waiting, at most ``timeout_s``.
        Frames that are not sensor TPDOs are left queued for :meth:`read`, which drains everything."""
        if not self._open or self.bus is None:
            return False
        if not self._started:
            return True           # the nodes start (and SYNC comes) with the first write: nothing to wait for
        if self._last_rx[self._seq_frame] < 0.0:
            # starting: the nodes answer their first SYNC only once they have processed NMT start; until the
            # first sample, wait one SYNC period at a time (each cycle sends SYNC again), so that a slow start
            # is not one long wait (the loop would count it as an overrun)
            timeout_s = min(timeout_s, self.cfg.params.sync_period_s)
        fd = self._fileno
        sensors = self._sensor_frames
        for msg in self._pending:
            if msg.arbitration_id in sensors and not msg.is_error_frame:
                return True
        deadline = time.monotonic() + timeout_s
        # python-can has no peek: frames taken here are handed to read() through _pending, in order
        while True:
            left = deadline - time.monotonic()
            if fd is None:        # an interface without a file descriptor (virtual, some adapters): its recv waits
                msg = self._take(max(0.0, left))
                if msg is None:
                    return False
            else:
                try:
                    ready, _, _ = select.select((fd,), (), (), max(0.0, left))
                except (OSError, ValueError):
                    return False
                if not ready:
                    return False
                msg = self._take()
            while msg is not None:
                if msg.arbitration_id in sensors and not msg.is_error_frame:
                    return True
                msg = self._take()
            if time.monotonic() >= deadline:
                return False

    def write(self, u_v: float, holding_valve_open: bool) -> int:
        h = self.health
        if not self._open:
            h.tx_fail += 1.0
            return ST_CLOSED | ST_TX_FAILED
        now = self.clock()
        if self.enable_on_hold:
            if not holding_valve_open:
                self.enabled = False
            elif not self.enabled and not self.fault and self.permissive:
                self.enabled = True
        safe = self._check(now)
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
        if not self._started:
            self._started = True
            self._started_at = now
            self._next_hb = now
            for msg in self._start_msgs:     # a failed start shows in the nodes' heartbeats
                st |= self._send(msg)
        for encode, msg, vals in self._tx:
            encode(msg.data, vals)
            try:
                send(msg)
                h.tx_frames += 1.0
            except Exception:  # noqa: BLE001 - queue full, bus off: counted
                h.tx_fail += 1.0
                st |= ST_TX_FAILED
        self._cycle += 1
        st |= self._send(self._sync)
        if now >= self._next_hb:
            self._next_hb = now + self._hb_period if now - self._next_hb > self._hb_period else self._next_hb + self._hb_period
            st |= self._send(self._hb)
        return st

    def safe_output(self) -> None:
        self.enabled = False
        try:
            self.write(0.0, False)
        except Exception:  # noqa: BLE001 - a shutdown path must not fail
            pass

    def _send(self, msg) -> int:
        """Send one frame; OK, or ST_TX_FAILED counted (queue full, bus off)."""
        try:
            self.bus.send(msg)
            self.health.tx_frames += 1.0
            return OK
        except Exception:  # noqa: BLE001 - counted; COMMAND_LOST in the loop after command_fail_cycles
            self.health.tx_fail += 1.0
            return ST_TX_FAILED

    def _take(self, timeout_s: float = 0.0):
        """One frame from the bus into the pending list (for :meth:`read`), or None when none came."""
        try:
            msg = self.bus.recv(timeout=timeout_s)
        except Exception:  # noqa: BLE001 - interface down: counted; read() sees the stale sample
            self.health.rx_fail += 1.0
            return None
        if msg is not None:
            self._pending.append(msg)
        return msg


def _nmt_stop(node_id: int):
    import can

    return can.Message(arbitration_id=0x000, data=bytes([0x02, node_id]), is_extended_id=False)


def create_backend(ctx):
    """The backend registry's factory (``presscontrol/rt/backends.py``): :func:`open_backend` with the entry
    point's channel and interface (None: the CANopen configuration's own). Returns ``(backend, loop params)``."""
    from types import SimpleNamespace

    args = SimpleNamespace(channel=ctx.channel, interface=ctx.interface)
    return open_backend(ctx.cfg, ctx.cfg_path, args), ctx.loop


def controller_signal_problems(co: CanopenConfig) -> list:
    """(key, value, expected) for each signal the loop needs (frames.CONTROLLER_RX_SIGNALS from the nodes'
    TPDOs, CONTROLLER_TX_SIGNALS in their RPDOs) that no mapped entry carries: a missing command signal was
    written into a dummy slot (``signal: hold_open``, its old name: the holding valve never commanded), a
    missing feedback one failed with a KeyError. An old name gets its "did you mean"."""
    from presscontrol.frames import CONTROLLER_RX_SIGNALS, CONTROLLER_TX_SIGNALS, RENAMED_SIGNALS

    from .framemap import derive_frames

    have = {"rx": set(), "tx": set()}
    for f in derive_frames(co):
        have.setdefault(f.direction, set()).update(s.name for s in f.signals)
    out = []
    for want, names in (("rx", CONTROLLER_RX_SIGNALS), ("tx", CONTROLLER_TX_SIGNALS)):
        for sig in names:
            if sig in have[want]:
                continue
            old = [o for o, new in RENAMED_SIGNALS.items() if new == sig and o in have["rx"] | have["tx"]]
            hint = f" (did you mean to rename {old[0]!r}? it is called {sig!r} now)" if old else ""
            pdo = "a TPDO (node -> controller)" if want == "rx" else "an RPDO (controller -> node)"
            out.append(("nodes", sig, f"a mapped entry with signal: {sig} in {pdo}{hint}: the loop needs "
                                      f"{', '.join(CONTROLLER_RX_SIGNALS)} and {', '.join(CONTROLLER_TX_SIGNALS)}"))
    return out


def open_backend(cfg, cfg_path, args=None) -> CanopenIO:
    """The ``canopen`` backend of a press configuration (``pressctl run --backend canopen``, pressd).

    ``devices.canopen`` of the press configuration names the CANopen configuration (relative to the press
    configuration's file); ``args.interface`` / ``args.channel`` (when given and not None) override its
    ``interface``/``channel``. Its ``sync_period_s`` must be the loop's period. The backend is returned
    unopened: :meth:`CanopenIO.open` sets the nodes up (exit 2 naming a missing or wrong node)."""
    cfg_path = Path(cfg_path)
    dev = getattr(cfg, "devices", None)
    rel = getattr(dev, "canopen", None)
    if not rel:
        raise ConfigError([("devices.canopen", rel, "a CANopen configuration (e.g. canopen/press-3nodes.yaml, relative to "
                            "this file) for --backend canopen")], source=str(cfg_path))
    path = Path(rel) if Path(rel).is_absolute() else cfg_path.parent / rel
    if not os.path.isfile(path):  # (os.path: False, never OSError, for a name too long)
        raise ConfigError([("devices.canopen", rel, f"an existing CANopen configuration file ({path} is not one)")], source=str(cfg_path))
    co = load_canopen_config(path)
    changes = {k: getattr(args, k) for k in ("interface", "channel") if getattr(args, k, None) is not None}
    if changes:
        co = CanopenConfig(dataclasses.replace(co.params, **changes), co.source, co.ods, co.eds_paths)
    problems = controller_signal_problems(co)
    if problems:
        raise ConfigError(problems, source=co.source)
    period = 1.0 / cfg.loop.rate_hz
    if abs(co.params.sync_period_s - period) > 1e-9 * period:
        raise ConfigError([("sync_period_s", co.params.sync_period_s, f"the loop's period 1/loop.rate_hz = {period:g} s "
                            f"(the press configuration {cfg_path})")], source=co.source)
    return CanopenIO(co, set_up_nodes=True, enable_on_hold=True)


def nodes_from_row(newest, columns) -> list[dict]:
    """Per-node health from the newest recorded row of a loop with this backend: ``newest(column)`` reads one
    value (pressd's status from its shared ring). [] when the columns are not this backend's."""
    out = []
    for c in columns:
        if c.startswith("co_") and c.endswith("_nmt"):
            name = c[3:-4]
            nmt = newest(c)
            age = newest(f"co_{name}_hb_age_s")
            emcy = newest(f"co_{name}_emcy")
            lost = newest(f"co_{name}_lost")
            ok = nmt == nmt and nmt >= 0
            out.append({"name": name, "nmt_state": P.NMT_STATE_NAMES.get(int(nmt), int(nmt)) if ok else None,
                        "heartbeat_age_s": round(age, 4) if ok and age == age and age != float("inf") else None,
                        "emcy_code": int(emcy) if emcy == emcy else None, "lost": bool(lost == lost and lost > 0.5)})
    return out


def format_nodes(nodes: list[dict]) -> list[str]:
    """``pressctl status`` lines, one per node (from :func:`nodes_from_row`)."""
    out = []
    for n in nodes:
        age = n.get("heartbeat_age_s")
        emcy = n.get("emcy_code")
        out.append(f"node       {n['name']:<12} {str(n.get('nmt_state') or 'no heartbeat'):<16} heartbeat "
                   + ("-" if age is None else f"{age * 1e3:.0f} ms ago") + "  EMCY "
                   + ("-" if emcy is None else f"0x{emcy:04X}") + ("   LOST (fault latched)" if n.get("lost") else ""))
    return out
