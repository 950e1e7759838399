"""The simulated press as a CAN device (virtual bus): NMT states, command timeout and recovery, EMCY, TPDOs,
lock-step and wall-clock running against the real CanIO, and the ``pressctl plant`` argument errors."""

from __future__ import annotations

import itertools
import json
import threading
import time

import can
import pytest

from presscontrol import frames as F
from presscontrol.io.base import ST_DEVICE_FAULT, Feedback
from presscontrol.io.can import CanIO, CanParams
from presscontrol.sim.can_device import CanDevice

FM = F.load_frame_map()
CMD = FM.command_frame
SENS = FM.by_name["tpdo1_sensors"]
STATUS = FM.by_name["tpdo2_status"]
HB = FM.service("heartbeat")
EMCY = FM.service("emcy")
_ids = itertools.count()


class FakePlant:
    """The Plant's interface, trivially: the ram moves at 0.01 m/s per volt while the holding valve is open."""

    FAULT_NAMES = ("p1_wire_break", "x1_frozen")

    def __init__(self, dt_s=1e-3):
        self.dt_s = dt_s
        self.t_s = 0.0
        self.x1_m = 0.1
        self.x2_mps = 0.0
        self.p1_pa = 5e6
        self.p2_pa = 3e6
        self.applied = []
        self.faults = []

    def step(self, u_v, holding_valve_open=True):
        self.applied.append((u_v, holding_valve_open))
        self.x2_mps = 0.01 * u_v if holding_valve_open else 0.0
        self.x1_m += self.x2_mps * self.dt_s
        self.t_s += self.dt_s

    def measure(self):
        return self.x1_m, self.p1_pa, self.p2_pa

    def inject_fault(self, name, **kw):
        self.faults.append(name)


@pytest.fixture
def rig():
    channel = f"test_can_device_{next(_ids)}"
    ctl = can.Bus(interface="virtual", channel=channel)      # plays the controller
    node_bus = can.Bus(interface="virtual", channel=channel)
    plant = FakePlant()
    dev = CanDevice(plant, FM, node_bus, command_timeout_cycles=5)
    yield dev, ctl, plant
    ctl.shutdown()
    node_bus.shutdown()


def msgs_of(bus):
    out = []
    while (m := bus.recv(timeout=0)) is not None:
        out.append(m)
    return out


def feed(dev, bus_from):
    """Deliver what the controller sent to the device."""
    for m in msgs_of(bus_from):
        dev.handle(m)


def nmt(cmd, node=0x10):
    return can.Message(arbitration_id=0, is_extended_id=False, data=bytes([cmd, node]))


def command(u, hold, alive):
    return can.Message(arbitration_id=CMD.id, is_extended_id=False,
                       data=CMD.codec.encode({"u_v": u, "holding_valve_open": hold, "alive": alive}))


def sync():
    return can.Message(arbitration_id=0x080, is_extended_id=False, data=b"")


def start(dev, ctl):
    dev.boot()
    dev.handle(nmt(F.NMT_START))
    msgs_of(ctl)


# ------------------------------------------------------------------------------------------------ NMT


def test_boots_pre_operational_sends_no_pdos_and_ignores_commands(rig):
    dev, ctl, plant = rig
    dev.boot()
    assert [(m.arbitration_id, bytes(m.data)) for m in msgs_of(ctl)] == [(HB.id, bytes([F.STATE_BOOTUP]))]
    assert dev.state == F.STATE_PRE_OPERATIONAL
    dev.handle(command(5.0, True, 1))
    dev.handle(sync())
    dev.send_tpdos()
    dev.step()
    assert msgs_of(ctl) == []
    assert dev.ignored == 1 and dev.safe_state and plant.applied == [(0.0, False)]


def test_nmt_start_goes_operational_with_a_heartbeat_and_a_first_tpdo(rig):
    dev, ctl, plant = rig
    dev.boot()
    msgs_of(ctl)
    dev.handle(nmt(F.NMT_START, node=0x11))   # another node: ignored
    assert dev.state == F.STATE_PRE_OPERATIONAL
    dev.handle(nmt(F.NMT_START, node=0))      # all nodes
    got = msgs_of(ctl)
    assert got[0].arbitration_id == HB.id and got[0].data[0] == F.STATE_OPERATIONAL
    assert {m.arbitration_id for m in got[1:]} == {SENS.id, STATUS.id}
    d = SENS.codec.decode(got[1].data)
    assert d["x1_m"] == pytest.approx(0.1) and d["p1_pa"] == pytest.approx(5e6)
    # operational, but outputs safe until the first command
    assert dev.safe_state
    dev.handle(command(2.0, True, 1))
    dev.step()
    assert not dev.safe_state and plant.applied[-1] == (pytest.approx(2.0, abs=1e-3), True)


def test_nmt_stop_sends_emcy_goes_safe_and_stops_pdos(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.handle(command(3.0, True, 1))
    dev.step()
    dev.handle(nmt(F.NMT_STOP))
    got = msgs_of(ctl)
    emcy = [m for m in got if m.arbitration_id == EMCY.id]
    assert emcy and EMCY.codec.decode(emcy[0].data)["emcy_code"] == F.EMCY_COMMUNICATION
    assert any(m.arbitration_id == HB.id and m.data[0] == F.STATE_STOPPED for m in got)
    dev.handle(command(3.0, True, 2))
    dev.send_tpdos()
    dev.step()
    assert plant.applied[-1] == (0.0, False) and dev.safe_state
    assert not [m for m in msgs_of(ctl) if m.arbitration_id == SENS.id]


def test_reset_node_boots_again(rig):
    dev, ctl, _ = rig
    start(dev, ctl)
    dev.handle(nmt(F.NMT_RESET_NODE))
    states = [m.data[0] for m in msgs_of(ctl) if m.arbitration_id == HB.id]
    assert states == [F.STATE_BOOTUP] and dev.state == F.STATE_PRE_OPERATIONAL


def test_heartbeat_on_the_wall_clock():
    channel = f"test_can_device_{next(_ids)}"
    ctl = can.Bus(interface="virtual", channel=channel)
    node = can.Bus(interface="virtual", channel=channel)
    now = [0.0]
    dev = CanDevice(FakePlant(), FM, node, clock=lambda: now[0])
    try:
        dev.boot()
        msgs_of(ctl)
        for t in (0.05, 0.099, 0.1, 0.15, 0.2):
            now[0] = t
            dev.tick()
        assert [m.data[0] for m in msgs_of(ctl)] == [F.STATE_PRE_OPERATIONAL] * 2
    finally:
        ctl.shutdown()
        node.shutdown()


# ------------------------------------------------------------------------------------------------ command timeout


def test_command_timeout_forces_null_and_closed_then_only_a_fresh_alive_recovers(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.handle(command(4.0, True, 10))
    for _ in range(5):                       # the command holds for 5 steps ...
        dev.step()
    assert all(h for _, h in plant.applied[-5:]) and dev.timeouts == 0
    dev.step()                               # ... the 6th step without a fresh one is safe
    assert plant.applied[-1] == (0.0, False) and dev.safe_state and dev.timeouts == 1
    emcy = [EMCY.codec.decode(m.data)["emcy_code"] for m in msgs_of(ctl) if m.arbitration_id == EMCY.id]
    assert emcy == [F.EMCY_RPDO_TIMEOUT]
    # the same alive count again (a frozen controller): stays safe
    for _ in range(3):
        dev.handle(command(4.0, True, 10))
        dev.step()
    assert plant.applied[-1] == (0.0, False) and dev.alive_repeats == 3 and dev.safe_state
    # a fresh alive count recovers, with an EMCY error reset
    dev.handle(command(-1.0, True, 11))
    dev.step()
    assert plant.applied[-1] == (pytest.approx(-1.0, abs=1e-3), True) and not dev.safe_state
    emcy = [EMCY.codec.decode(m.data)["emcy_code"] for m in msgs_of(ctl) if m.arbitration_id == EMCY.id]
    assert emcy == [F.EMCY_NO_ERROR]
    assert dev.timeouts == 1


def test_wallclock_timeout_is_judged_by_arrival_time_not_by_a_burst_of_catch_up_steps(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    t0 = 100.0
    # the node stalled 8 ms; commands arrived at 1 ms intervals meanwhile and are handled at once
    for k in range(8):
        dev.handle(command(1.0, True, k + 1), t_arrival=t0 + k * 1e-3)
    for k in range(1, 9):                     # the 8 catch-up steps
        dev.step(t0 + k * 1e-3)
    assert dev.timeouts == 0 and plant.applied[-1][1]
    for k in range(9, 13):                    # no command after t0 + 7 ms: still within 5.5 cycles
        dev.step(t0 + k * 1e-3)
    assert dev.timeouts == 0
    dev.step(t0 + 13e-3)                      # 6 ms after the last command
    assert dev.timeouts == 1 and plant.applied[-1] == (0.0, False)


def test_no_timeout_before_the_first_command(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    for _ in range(50):
        dev.step()
    assert dev.timeouts == 0 and not [m for m in msgs_of(ctl) if m.arbitration_id == EMCY.id]
    assert plant.applied[-1] == (0.0, False)


def test_fresh_commands_every_step_never_time_out_and_gaps_count_as_lost(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    alive = 250
    for k in range(20):
        alive = (alive + (2 if k == 10 else 1)) % 256   # one frame lost at k = 10, and a wrap
        dev.handle(command(1.0, True, alive))
        dev.step()
    assert dev.timeouts == 0 and dev.frames_lost == 1 and dev.commands == 20
    assert dev.status()["frames"] == {"received": 20, "lost": 1}


def test_command_timeout_default_comes_from_the_frame_map():
    bus = can.Bus(interface="virtual", channel=f"test_can_device_{next(_ids)}")
    try:
        assert CanDevice(FakePlant(), FM, bus).command_timeout_cycles == 5  # 5 ms / 1 ms
    finally:
        bus.shutdown()


# ------------------------------------------------------------------------------------------------ TPDOs, EMCY


def test_status_tpdo_every_tenth_with_alive_and_bits(rig):
    dev, ctl, _ = rig
    start(dev, ctl)
    for _ in range(30):
        dev.send_tpdos()
    got = msgs_of(ctl)
    assert sum(m.arbitration_id == SENS.id for m in got) == 30
    st = [STATUS.codec.decode(m.data) for m in got if m.arbitration_id == STATUS.id]
    assert [s["dev_alive"] for s in st] == [1, 2, 3]  # 0 went out with the first TPDOs at NMT start
    assert all(s["dev_status"] & F.DEV_SAFE_STATE for s in st)


def test_emcy_on_a_detected_sensor_fault_and_none_on_an_undetectable_one(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.schedule_fault("p1_wire_break", 0.003)
    dev.schedule_fault("x1_frozen", 0.001)
    for _ in range(5):
        dev.step()
    assert plant.faults == ["x1_frozen", "p1_wire_break"]
    codes = [EMCY.codec.decode(m.data)["emcy_code"] for m in msgs_of(ctl) if m.arbitration_id == EMCY.id]
    assert codes == [F.EMCY_SENSOR + 2]
    assert dev.status_bits() & F.DEV_SENSOR_FAULT


def test_wrong_length_command_is_counted_not_applied(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.handle(can.Message(arbitration_id=CMD.id, is_extended_id=False, data=b"\x01"))
    assert dev.decode_errors == 1 and dev.commands == 0


# ------------------------------------------------------------------------------------------------ running with CanIO


def _run_device_in_thread(dev, pacing, **kw):
    stop = threading.Event()
    result = {}

    def target():
        result["final"] = dev.run(pacing, stop=stop.is_set, **kw)

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return stop, th, result


def test_lockstep_against_canio_bus_pacing_loses_nothing():
    channel = f"test_can_device_{next(_ids)}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    plant = FakePlant()
    dev = CanDevice(plant, FM, node_bus, command_timeout_cycles=5)
    dev.boot()
    io = CanIO(FM, CanParams(interface="virtual", channel=channel), pacing="bus")
    stop, th, result = _run_device_in_thread(dev, "lockstep", lockstep_idle_s=30.0)
    try:
        io.open()
        fb = Feedback()
        n, fresh = 300, 0
        for k in range(n):
            assert io.wait_feedback(5.0), f"no sensor frame in cycle {k}"
            st = io.read(k * 1e-3, fb)
            fresh += fb.fresh
            assert not st & ST_DEVICE_FAULT, (k, st, io.health.as_dict())
            io.write(1.0, True)
        assert io.wait_feedback(5.0)
        io.read(n * 1e-3, fb)
        assert fresh == n
        # 300 steps at 1 V (on the wire 1638/1638.4 V): 0.01 m/s per V for 0.3 s, one step per command
        u_wire = round(1.0 * 1638.4) / 1638.4
        assert fb.x1_m == pytest.approx(0.1 + 0.01 * u_wire * 0.3, abs=1e-7)
        assert io.health.alive_errors == 0 and io.health.decode_errors == 0
        io.close()                   # safe_output: one more command (null, closed), one more step
        deadline = time.monotonic() + 5
        while dev.steps < n + 1 and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        stop.set()
        th.join(5)
        io.close()
        node_bus.shutdown()
    final = result["final"]
    assert final["frames"]["lost"] == 0 and final["timeouts"] == 0
    assert final["steps"] == n + 1  # + the safe_output at close
    assert plant.applied[-1] == (0.0, False)


def test_lockstep_free_runs_when_the_controller_dies_and_goes_safe():
    channel = f"test_can_device_{next(_ids)}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    ctl = can.Bus(interface="virtual", channel=channel)
    plant = FakePlant()
    dev = CanDevice(plant, FM, node_bus, command_timeout_cycles=5)
    dev.boot()
    stop, th, result = _run_device_in_thread(dev, "lockstep", lockstep_idle_s=0.05)
    try:
        ctl.send(nmt(F.NMT_START))
        for a in range(1, 21):
            ctl.send(command(2.0, True, a))
        deadline = time.monotonic() + 10
        while dev.steps < 20 and time.monotonic() < deadline:
            time.sleep(0.005)
        assert dev.steps >= 20
        # the controller is gone: after 50 ms the node free-runs, times out and applies safe outputs
        while not dev.timeouts and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        th.join(5)
        ctl.shutdown()
        node_bus.shutdown()
    final = result["final"]
    assert final["timeouts"] == 1 and final["safe_state"] and final["u_v"] == 0.0 and not final["holding_valve_open"]
    held = [a for a in plant.applied if a[1]]
    # 20 lock-step steps; the free-run steps start 50 ms after the last command, long past its timeout: safe
    assert len(held) == 20


def test_wallclock_with_timer_paced_canio_and_real_plant_then_controller_dies():
    from presscontrol.config import load_scenario
    from presscontrol.sim.plant import Plant

    loaded = load_scenario(F.DEFAULT_FRAME_MAP.parent.parent / "scenarios" / "paper-II.yaml")
    plant = Plant.from_scenario(loaded, dt_s=1e-3)
    channel = f"test_can_device_{next(_ids)}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    dev = CanDevice(plant, FM, node_bus, command_timeout_cycles=5)
    dev.boot()
    statuses = []
    stop, th, result = _run_device_in_thread(dev, "wallclock", on_status=statuses.append, status_interval_s=0.01)
    io = CanIO(FM, CanParams(interface="virtual", channel=channel), pacing="timer")
    try:
        io.open()
        fb = Feedback()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:
            io.read(time.monotonic(), fb)
            io.write(0.0, True)   # valve null, holding valve open: the ram stays about where it is
            time.sleep(0.001)
        assert fb.valid and io.health.rx_frames > 0
        # the controller dies without a word
        x_kill = plant.x1_m
        deadline = time.monotonic() + 10
        while not dev.timeouts and time.monotonic() < deadline:
            time.sleep(0.005)
        t_safe = plant.t_s
        while plant.t_s < t_safe + 0.3 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        th.join(5)
        node_bus.shutdown()
        io.bus.shutdown()
    final = result["final"]
    assert final["timeouts"] >= 1 and final["safe_state"] and not final["holding_valve_open"]
    assert abs(final["x1_true_m"] - x_kill) < 1e-3
    assert statuses and all(isinstance(s["t_s"], float) for s in statuses)
    json.dumps(final)


# ------------------------------------------------------------------------------------------------ pressctl plant


def test_pressctl_plant_bad_arguments_name_the_option(capsys):
    from presscontrol.cli import main

    scn = str(F.DEFAULT_FRAME_MAP.parent.parent / "scenarios" / "paper-II.yaml")
    rc = main(["plant", "--channel", "x", "--scenario", scn, "--pacing", "fast", "--command-timeout-cycles", "0",
               "--fault", "nosuch@1", "--duration", "-3"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--pacing: got 'fast', expected 'wallclock' or 'lockstep'" in err
    assert "--command-timeout-cycles: got '0'" in err
    assert "--fault: got 'nosuch@1'" in err and "p1_wire_break" in err
    assert "--duration: got '-3'" in err


def test_pressctl_plant_runs_on_a_virtual_bus_and_writes_its_status(tmp_path, capsys):
    from presscontrol.cli import main

    scn = str(F.DEFAULT_FRAME_MAP.parent.parent / "scenarios" / "paper-II.yaml")
    status = tmp_path / "status.json"
    tel = tmp_path / "tel.csv"
    rc = main(["plant", "--channel", f"test_can_device_{next(_ids)}", "--interface", "virtual", "--scenario", scn,
               "--duration", "0.05", "--status-file", str(status), "--telemetry", str(tel)])
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("READY")
    st = json.loads(status.read_text())
    assert st["nmt_state"] == F.STATE_PRE_OPERATIONAL and st["safe_state"] and st["u_v"] == 0.0
    assert st["frames"] == {"received": 0, "lost": 0}
    lines = tel.read_text().splitlines()
    assert lines[0].startswith("t_s,x1_true_m,x2_true_mps") and len(lines) > 5


# ------------------------------------------------------------------------------------------------ node events


def test_permissive_open_makes_the_outputs_safe_at_once_and_reports_it_event_driven(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.handle(command(3.0, True, 1))
    dev.step()
    assert plant.applied[-1] == (pytest.approx(3.0, abs=1e-3), True)
    msgs_of(ctl)
    dev.set_permissive(False)
    # the status PDO at once (not on the 10th SYNC), naming the open chain
    got = [STATUS.codec.decode(m.data) for m in msgs_of(ctl) if m.arbitration_id == STATUS.id]
    assert len(got) == 1 and got[0]["permissive"] == 0 and got[0]["dev_status"] & F.DEV_PERMISSIVE_OPEN
    assert dev.safe_state and dev.u_v == 0.0 and not dev.holding_valve_open and not dev.valve_enabled
    dev.handle(command(3.0, True, 2))          # commands do not override the chain
    dev.step()
    assert plant.applied[-1] == (0.0, False)
    dev.set_permissive(True)
    got = [STATUS.codec.decode(m.data) for m in msgs_of(ctl) if m.arbitration_id == STATUS.id]
    assert got[-1]["permissive"] == 1 and not got[-1]["dev_status"] & F.DEV_PERMISSIVE_OPEN
    dev.handle(command(1.0, True, 3))
    dev.step()
    assert plant.applied[-1] == (pytest.approx(1.0, abs=1e-3), True)


def test_scheduled_events_permissive_and_a_burst_of_lost_sensor_frames(rig):
    dev, ctl, plant = rig
    start(dev, ctl)
    dev.schedule_event("drop_sensor_frames", 0.002, count=4)
    dev.schedule_event("permissive_open", 0.010)
    dev.schedule_event("permissive_close", 0.012)
    with pytest.raises(ValueError):
        dev.schedule_event("nosuch", 0.0)
    sens = []
    for k in range(15):
        dev.step()
        dev.send_tpdos()
        sens.append(sum(m.arbitration_id == SENS.id for m in msgs_of(ctl)))
        if k == 10:
            assert not dev.permissive and dev.safe_state
    assert sens == [1, 0, 0, 0, 0] + [1] * 10 and dev.sensor_frames_dropped == 4
    assert dev.permissive and dev.status()["permissive"] is True


def test_canio_reads_the_permissive_input_and_the_loop_latches_permissive_lost_until_it_returns():
    from presscontrol.io.base import Feedback
    from presscontrol.rt.loop import BUS_PASSIVE, PERMISSIVE_LOST, RtLoop

    channel = f"test_can_device_{next(_ids)}"
    node_bus = can.Bus(interface="virtual", channel=channel)
    io = CanIO(FM, CanParams(interface="virtual", channel=channel), pacing="timer")
    io.open()
    fb = Feedback()
    try:
        def status(permissive):
            node_bus.send(can.Message(arbitration_id=STATUS.id, is_extended_id=False,
                                      data=STATUS.codec.encode({"dev_alive": 0, "permissive": permissive})))
        status(1)
        io.read(1.0, fb)
        assert io.health.permissive == 1.0
        status(0)
        io.read(1.001, fb)
        assert io.health.permissive == 0.0
    finally:
        io.close()
        node_bus.shutdown()

    # the loop: PERMISSIVE_LOST latches in the cycle the input reads open, outputs safe; a reset is refused while
    # it stays open and accepted once it has closed; error-passive latches BUS_PASSIVE likewise
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from rt_doubles import RecordingPipeline, ScriptedIO

    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.params import LoopParams
    from presscontrol.safety.monitor import FunctionMonitor

    for field, bit, bad, good in (("permissive", PERMISSIVE_LOST, 0.0, 1.0), ("error_passive", BUS_PASSIVE, 1.0, 0.0)):
        sio = ScriptedIO()
        loop = RtLoop(sio, RecordingPipeline(), LoopParams(settle_cycles=0), clock=FakeClock(), auto_enable=True)
        loop.monitors = (FunctionMonitor("inject", ("cycle",), lambda c, f=field, b=bad, sio=sio: (setattr(sio.health, f, b) if c == 20 else None) or 0),)
        loop.run(max_cycles=40)
        assert loop.fault_bits == bit
        # set in cycle 20's supervise stage after the loop's own checks: seen, latched and safe in cycle 21
        i = [k for k, b in enumerate(loop.ring.column("fault_bits")) if b][0]
        assert i == 21 and sio.writes[21] == (0.0, False) and sio.writes[20][1] is True
        assert loop.reset_faults() == bit                       # the cause is still there
        setattr(sio.health, field, good)
        loop.monitors = ()
        loop.step_cycle(0.05, 0.05, 1e-3, 0.0)
        assert loop.fault_bits == bit and loop.reset_faults() == 0


def test_pressctl_plant_event_option_is_validated(capsys):
    from presscontrol.cli import main

    scn = str(F.DEFAULT_FRAME_MAP.parent.parent / "scenarios" / "paper-II.yaml")
    rc = main(["plant", "--channel", "x", "--scenario", scn, "--event", "estop@1", "--event",
               "drop_sensor_frames=0@1", "--event", "permissive_open=3@1", "--event", "permissive_open"])
    err = capsys.readouterr().err
    assert rc == 2
    for bad in ("estop@1", "drop_sensor_frames=0@1", "permissive_open=3@1", "'permissive_open'"):
        assert f"--event: got {bad if bad.startswith(chr(39)) else repr(bad)}" in err, err
