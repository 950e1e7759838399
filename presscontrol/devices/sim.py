"""The simulated press's devices as ``canopen`` LocalNodes built from the shipped EDS files (config/eds/).

A :class:`SimNode` is what a real node does that ``LocalNode`` does not do by itself: boot-up message and
NMT pre-operational at power-on, the heartbeat from 0x1017 (``LocalNode``'s own), TPDOs sent on SYNC from the
mapping the master wrote into 0x1800/0x1A00 by SDO, RPDOs applied from the mapping in 0x1400/0x1600, and the
consumer of the controller's heartbeat (0x1016:1). Its profile behaviour is a subclass:

* :class:`SimValve`: CiA 408, the device state machine of :mod:`presscontrol.devices.profiles` through
  0x6040/0x6041; a setpoint in Disabled is ignored; a communication timeout (the controller's heartbeat
  per 0x1016:1 or the setpoint RPDO per 0x2011) takes the fault reaction 0x2010 and sends EMCY.
* :class:`SimTransducers`: CiA 404, displacement and two pressures in 0x9130/0x7130, status in 0x6150.
* :class:`SimIo`: CiA 401, digital inputs 0x6000:1 (e-stop chain, enable permissive) and outputs 0x6200:1
  (holding valve); on a communication fault the outputs selected by 0x6206:1 take 0x6207:1.

Time: :meth:`SimNode.poll` (call it from the simulator's step, or a test) checks the timeouts against
``time.monotonic()``; SYNC and RPDO handling run in the canopen Notifier thread. This is the simulator,
not the controller: it may allocate and lock as it likes.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

from . import profiles as P

EDS_DIR = Path(__file__).resolve().parent.parent.parent / "config" / "eds"
VALVE_EDS = EDS_DIR / "sim-valve-cia408.eds"
TRANSDUCER_EDS = EDS_DIR / "sim-transducer-cia404.eds"
IO_EDS = EDS_DIR / "sim-io-cia401.eds"


class SimNode:
    """A CANopen slave around a LocalNode. ``network``: a connected canopen.Network (its own bus)."""

    eds_path: Path = IO_EDS

    def __init__(self, network, node_id: int, eds_path=None):
        import canopen

        self.lock = threading.RLock()
        self.network = network
        self.node = canopen.LocalNode(node_id, str(eds_path or self.eds_path))
        self.node_id = node_id
        network.add_node(self.node)
        self._rx: dict[int, list] = {}
        self._sync_count = 0
        self._tx_table = None
        self._last_master_hb: float | None = None
        self._comm_fault = False
        self.emcy_sent: list[int] = []
        self.tpdos_sent = 0
        self.node.add_write_callback(self._on_write)
        network.subscribe(0x080, self._on_sync)
        network.subscribe(0x000, self._on_nmt)
        self._subscribed_hb: int | None = None
        self._resubscribe_master_hb()

    # --- power-on ---------------------------------------------------------------------------------------
    def boot(self) -> None:
        """Power-on: boot-up message, then pre-operational (LocalNode starts the heartbeat of 0x1017)."""
        self.node.nmt.send_command(P_RESET_NODE)   # state INITIALISING: LocalNode sends the boot-up message
        self.node.nmt.send_command(P_PRE_OP)       # and starts the heartbeat of 0x1017 on this transition

    def stop(self) -> None:
        self.node.nmt.stop_heartbeat()

    silent = False

    def silence(self, why: str = "connector pulled") -> None:
        """The node falls off the bus (a pulled connector, a dead node): no heartbeat, no PDO, no EMCY from
        now on, and the node takes its own communication-fault reaction (it no longer sees the controller)."""
        with self.lock:
            self.node.nmt.stop_heartbeat()
            self.on_comm_fault(why, None)
            self.silent = True

    # --- object access ----------------------------------------------------------------------------------
    def read(self, index: int, subindex: int = 0):
        var = self.node.object_dictionary.get_variable(index, subindex)
        return var.decode_raw(self.node.get_data(index, subindex))

    def write(self, index: int, subindex: int, value) -> None:
        """Write an object locally (the device's own process, not an SDO: no write callbacks)."""
        var = self.node.object_dictionary.get_variable(index, subindex)
        self.node.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    @property
    def nmt_state(self) -> str:
        return self.node.nmt.state

    # --- PDO tables from the object dictionary, as the master configured them ---------------------------
    def _mapping(self, map_index: int) -> list[tuple[int, int, int]]:
        n = self.read(map_index, 0)
        out = []
        for sub in range(1, n + 1):
            v = self.read(map_index, sub)
            out.append((v >> 16, (v >> 8) & 0xFF, v & 0xFF))
        return out

    def _pdos(self, com_base: int, map_base: int) -> list[tuple[int, int, list]]:
        out = []
        for k in range(4):
            if com_base + k not in self.node.object_dictionary:
                break
            cob = self.read(com_base + k, 1)
            if cob & 0x80000000:
                continue
            out.append((cob & 0x7FF, self.read(com_base + k, 2), self._mapping(map_base + k)))
        return out

    def _rebuild_rx(self) -> None:
        for cob in list(self._rx):
            self.network.unsubscribe(cob, self._on_rpdo)
        self._rx = {cob: mapping for cob, _, mapping in self._pdos(0x1400, 0x1600)}
        for cob in self._rx:
            self.network.subscribe(cob, self._on_rpdo)

    def _resubscribe_master_hb(self) -> None:
        if self._subscribed_hb is not None:
            self.network.unsubscribe(self._subscribed_hb, self._on_master_hb)
            self._subscribed_hb = None
        if 0x1016 in self.node.object_dictionary:
            v = self.read(0x1016, 1)
            if v & 0xFFFF:
                self._subscribed_hb = 0x700 + ((v >> 16) & 0x7F)
                self.network.subscribe(self._subscribed_hb, self._on_master_hb)

    def master_hb_timeout_s(self) -> float:
        if 0x1016 not in self.node.object_dictionary:
            return 0.0
        return (self.read(0x1016, 1) & 0xFFFF) / 1000.0

    # --- callbacks (Notifier thread) ------------------------------------------------------------------
    def _on_write(self, index, subindex, od, data, **_):
        # LocalNode calls this before it stores the value: store it first so the hooks read the new value
        self.node.data_store.setdefault(index, {})[subindex] = bytes(data)
        with self.lock:
            if 0x1800 <= index <= 0x1BFF:
                self._tx_table = None          # the master changed a TPDO: rebuilt at the next SYNC
            if index == 0x1016:
                self._resubscribe_master_hb()
                self._last_master_hb = None
            else:
                self.on_object_written(index, subindex, od.decode_raw(data))

    def _on_nmt(self, can_id, data, timestamp):
        if self.silent:
            return
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        with self.lock:
            if data[0] == P_START:
                self._rebuild_rx()
                self._tx_table = None
                self._last_master_hb = time.monotonic() if self.master_hb_timeout_s() else None
            elif data[0] == P_STOP:
                self.on_nmt_stopped()

    def _on_master_hb(self, can_id, data, timestamp):
        self._last_master_hb = time.monotonic()

    def _on_sync(self, can_id, data, timestamp):
        if self.silent:
            return
        with self.lock:
            if self.node.nmt.state != "OPERATIONAL":
                return
            self._sync_count += 1
            self.on_sync()
            if self._tx_table is None:         # read from the object dictionary once per (re)configuration
                self._tx_table = self._pdos(0x1800, 0x1A00)
            for cob, ttype, mapping in self._tx_table:
                if 1 <= ttype <= 240 and self._sync_count % ttype == 0:
                    payload = b"".join(self.node.get_data(i, s)[: bits // 8] for i, s, bits in mapping)
                    self.network.send_message(cob, payload)
                    self.tpdos_sent += 1

    def _on_rpdo(self, can_id, data, timestamp):
        if self.silent:
            return
        with self.lock:
            if self.node.nmt.state != "OPERATIONAL":
                return
            mapping = self._rx.get(can_id)
            if mapping is None or len(data) != sum(b // 8 for _, _, b in mapping):
                return
            pos = 0
            for i, s, bits in mapping:
                chunk = bytes(data[pos: pos + bits // 8])
                pos += bits // 8
                var = self.node.object_dictionary.get_variable(i, s)
                self.node.data_store.setdefault(i, {})[s] = chunk
                self.on_object_written(i, s, var.decode_raw(chunk))
            self.on_rpdo(time.monotonic())

    # --- time -----------------------------------------------------------------------------------------
    def poll(self, now: float | None = None) -> None:
        """Check the communication timeouts (the controller's heartbeat per 0x1016:1, profile timeouts)."""
        now = time.monotonic() if now is None else now
        with self.lock:
            tmo = self.master_hb_timeout_s()
            if (tmo and self.node.nmt.state == "OPERATIONAL" and self._last_master_hb is not None
                    and now - self._last_master_hb > tmo):
                self._last_master_hb = None
                self.on_comm_fault("controller heartbeat lost", P.EMCY_HEARTBEAT)
            self.on_poll(now)

    def send_emcy(self, code: int, register: int = 0x11) -> None:
        if self.silent:
            return
        self.emcy_sent.append(code)
        self.network.send_message(0x80 + self.node_id, struct.pack("<HB5x", code, register))

    # --- profile hooks ----------------------------------------------------------------------------------
    def on_object_written(self, index, subindex, value) -> None: ...

    def on_rpdo(self, now: float) -> None: ...

    def on_sync(self) -> None: ...

    def on_poll(self, now: float) -> None: ...

    def on_nmt_stopped(self) -> None:
        self.on_comm_fault("NMT stopped", None)

    def on_comm_fault(self, why: str, emcy: int | None) -> None:
        self._comm_fault = True
        if emcy is not None:
            self.send_emcy(emcy)


P_START, P_STOP, P_PRE_OP, P_RESET_NODE = 0x01, 0x02, 0x80, 0x81


class SimValve(SimNode):
    """CiA 408 proportional valve (spool position control)."""

    eds_path = VALVE_EDS

    def __init__(self, network, node_id: int = 0x20, eds_path=None):
        super().__init__(network, node_id, eds_path)
        self.state = P.VALVE_DISABLED
        self.fault_pending = False
        self.fault_reason = ""
        self._last_cw = 0
        self._last_rpdo: float | None = None
        self.spool_raw = 0
        self._publish()

    def _publish(self) -> None:
        if self.state == P.VALVE_ACTIVE:
            self.spool_raw = self.read(P.OBJ_SETPOINT, 1)
        elif self.state == P.VALVE_HOLD:
            self.spool_raw = self.read(P.OBJ_HOLD_SETPOINT, 1)
        elif self.state == P.VALVE_FAULT and self.read(P.VALVE_FAULT_REACTION) == P.FAULT_REACTION_HOLD:
            self.spool_raw = self.read(P.OBJ_HOLD_SETPOINT, 1)
        else:
            self.spool_raw = 0
        self.write(P.OBJ_ACTUAL, 1, self.spool_raw)
        self.write(P.OBJ_STATUSWORD, 0, P.valve_statusword(self.state, self.fault_pending))

    @property
    def spool_fraction(self) -> float:
        """The spool position the valve applies, -1..1 (the simulator's valve input)."""
        return max(-1.0, min(1.0, self.spool_raw / P.SPOOL_FULL_SCALE))

    def _controlword(self, cw: int) -> None:
        rising_reset = bool(cw & P.CW_R) and not (self._last_cw & P.CW_R)
        self._last_cw = cw
        if self.state == P.VALVE_FAULT:
            if rising_reset:
                self.fault_pending = False
                self.fault_reason = ""
                self.state = P.VALVE_DISABLED
                self.send_emcy(0x0000, 0)
            return
        req = cw & (P.CW_D | P.CW_H | P.CW_M)
        if req == P.CW_DISABLE:
            self.state = P.VALVE_DISABLED
        elif req == P.CW_HOLD:
            self.state = P.VALVE_HOLD
        elif req == P.CW_ACTIVE:
            if self.read(P.OBJ_DEVICE_MODE) == 1:     # setpoint via the bus
                self.state = P.VALVE_ACTIVE

    def fault(self, reason: str, emcy: int) -> None:
        with self.lock:
            self.state = P.VALVE_FAULT
            self.fault_pending = True
            self.fault_reason = reason
            self._publish()
            self.send_emcy(emcy)

    def on_object_written(self, index, subindex, value) -> None:
        if index == P.OBJ_CONTROLWORD:
            self._controlword(int(value))
        self._publish()

    def on_rpdo(self, now: float) -> None:
        self._last_rpdo = now

    def on_poll(self, now: float) -> None:
        tmo = self.read(P.VALVE_RPDO_TIMEOUT) / 1000.0
        if (tmo and self.state == P.VALVE_ACTIVE and self._last_rpdo is not None and now - self._last_rpdo > tmo):
            self._last_rpdo = None
            self.fault("setpoint RPDO timeout", P.EMCY_RPDO_TIMEOUT)

    def on_nmt_stopped(self) -> None:
        if self.state != P.VALVE_FAULT:       # stopped by the master: spool to null, no fault
            self.state = P.VALVE_DISABLED
            self._publish()

    def on_comm_fault(self, why: str, emcy: int | None) -> None:
        self.fault(why, emcy if emcy is not None else P.EMCY_HEARTBEAT)


class SimTransducers(SimNode):
    """CiA 404 measuring node: channel 1 displacement, 2 and 3 the chamber pressures."""

    eds_path = TRANSDUCER_EDS

    def __init__(self, network, node_id: int = 0x30, eds_path=None, position_lsb_m: float = 1e-7,
                 pressure_lsb_pa: float = 800.0):
        super().__init__(network, node_id, eds_path)
        self.position_lsb_m, self.pressure_lsb_pa = position_lsb_m, pressure_lsb_pa

    def set_values(self, x1_m: float, p1_pa: float, p2_pa: float, status=(0, 0, 0)) -> None:
        with self.lock:
            raws = (x1_m / self.position_lsb_m, p1_pa / self.pressure_lsb_pa, p2_pa / self.pressure_lsb_pa)
            for ch, r in enumerate(raws, 1):
                self.write(P.OBJ_AI_PV32, ch, int(max(-2**31, min(2**31 - 1, round(r)))))
                self.write(P.OBJ_AI_PV16, ch, int(max(-2**15, min(2**15 - 1, round(r)))))
                self.write(P.OBJ_AI_STATUS, ch, status[ch - 1])


class SimIo(SimNode):
    """CiA 401 digital I/O node: inputs bit 0 e-stop chain closed, bit 1 enable permissive; output bit 0
    holding valve open."""

    eds_path = IO_EDS

    def __init__(self, network, node_id: int = 0x40, eds_path=None):
        super().__init__(network, node_id, eds_path)

    def set_inputs(self, bits: int) -> None:
        with self.lock:
            self.write(P.OBJ_DIGITAL_IN, 1, bits & 0xFF)

    @property
    def outputs(self) -> int:
        return self.read(P.OBJ_DIGITAL_OUT, 1)

    def on_comm_fault(self, why: str, emcy: int | None) -> None:
        mask = self.read(P.OBJ_ERROR_MODE_OUT, 1)
        value = self.read(P.OBJ_ERROR_VALUE_OUT, 1)
        self.write(P.OBJ_DIGITAL_OUT, 1, (self.outputs & ~mask) | (value & mask))
        if emcy is not None:
            self.send_emcy(emcy)


class PressCoupling:
    """The simulated press (:class:`presscontrol.sim.plant.Plant`) behind the simulated nodes, in lock-step
    with the controller's SYNC: on every SYNC, before any node answers it, the plant takes one sample with
    what the devices apply (the valve's spool actual value 0x6301:1, the I/O node's holding-valve output
    0x6200:1 bit 0), then the transducer node's channels take the plant's readings (``plant.measure()``: the
    sensor model's noise and resolution), which its TPDO of that SYNC carries. The controller's cycle and the
    press then share one time base, whatever the machines' stalls (the plant does not move while no SYNC
    comes, as the HIL rig's lock-step plant).

    Create it on the network BEFORE the nodes (so that its SYNC subscription runs first), then attach the
    nodes with :meth:`attach`. ``spool_v_per_lsb``: the valve's setpoint scaling (the configuration's ``u_v``
    entry), volts at the plant's valve input per raw spool unit."""

    def __init__(self, network, plant, spool_v_per_lsb: float, hold_bit: int = 0):
        self.plant = plant
        self.spool_v_per_lsb = float(spool_v_per_lsb)
        self.hold_mask = 1 << int(hold_bit)
        self.valve = self.transducers = self.io = None
        self.steps = 0
        self.lock = threading.Lock()
        network.subscribe(0x080, self._on_sync)

    def attach(self, valve=None, transducers=None, io=None) -> None:
        self.valve, self.transducers, self.io = valve, transducers, io
        self._publish()

    def _publish(self) -> None:
        if self.transducers is not None:
            x1, p1, p2 = self.plant.measure()
            self.transducers.set_values(x1, p1, p2)

    def _on_sync(self, can_id, data, timestamp):
        with self.lock:
            u = self.valve.spool_raw * self.spool_v_per_lsb if self.valve is not None else 0.0
            hold = bool(self.io.outputs & self.hold_mask) if self.io is not None else False
            self.plant.step(u, holding_valve_open=hold)
            self.steps += 1
            self._publish()

    def status(self) -> dict:
        p = self.plant
        return {"t_s": round(p.t_s, 9), "steps": self.steps, "x1_m": p.x1_m, "x2_mps": p.x2_mps,
                "p1_pa": p.p1_pa, "p2_pa": p.p2_pa}
