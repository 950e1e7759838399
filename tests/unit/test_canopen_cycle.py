"""The multi-node cycle backend (presscontrol/devices/backend.py) against the simulated CiA 408/404/401 nodes
on python-can's virtual bus, after set-up by SDO: feedback through the derived frame map's struct codecs, the
valve brought to Device mode active only when enabled, and back to a safe state on disable, on the permissive
dropping (enable refused until it returns), on a node's heartbeat loss and on a valve fault."""

from __future__ import annotations

import time

import can
import pytest

pytest.importorskip("canopen")

from presscontrol.devices import profiles as P  # noqa: E402
from presscontrol.devices.backend import CanopenIO  # noqa: E402
from presscontrol.io.base import ST_DEVICE_FAULT, Feedback  # noqa: E402

from canopen_bench import Bench, cfg_data, relax_timeouts  # noqa: E402

ESTOP_OK, PERMISSIVE = 0x01, 0x02


def rig_data():
    """The shipped configuration with the device-side timeouts the test loop (which VM stalls interrupt
    for 5-100 ms) can keep: the valve's setpoint timeout 0x2011 500 ms, the controller-heartbeat consumers 1 s."""
    return relax_timeouts(cfg_data())


@pytest.fixture
def rig():
    b = Bench(rig_data())
    b.up()
    b.heartbeat.stop()                 # from here on the cycle backend produces the controller's heartbeat
    b.heartbeat = None
    bus = can.Bus(interface="virtual", channel=b.channel)
    io = CanopenIO(b.cfg, bus=bus)
    io.open()
    b.devices["io"].set_inputs(ESTOP_OK | PERMISSIVE)
    b.devices["transducers"].set_values(0.2, 5.0e6, 1.0e6)
    yield b, io
    io.close()
    bus.shutdown()
    b.close()


def cycles(b, io, n, u_v=0.0, hold=False, fb=None):
    fb = fb or Feedback()
    st = 0
    for _ in range(n):
        io.write(u_v, hold)
        time.sleep(0.001)
        for d in b.devices.values():
            d.poll()
        st = io.read(0.0, fb)
    return st, fb


def run_until(b, io, cond, u_v=0.0, hold=False, limit=2000):
    fb = Feedback()
    for _ in range(limit):
        cycles(b, io, 1, u_v, hold, fb)
        if cond(fb):
            return fb
    raise AssertionError("condition not reached")


def test_feedback_through_the_derived_codecs_and_enable_to_device_mode_active(rig):
    b, io = rig
    valve, dio = b.devices["valve"], b.devices["io"]
    fb = run_until(b, io, lambda fb: fb.valid and io.permissive)
    assert fb.x1_m == pytest.approx(0.2) and fb.p1_pa == pytest.approx(5.0e6) and fb.p2_pa == pytest.approx(1.0e6)
    cycles(b, io, 5, u_v=5.0, hold=True)
    assert valve.state == P.VALVE_DISABLED and valve.spool_raw == 0 and dio.outputs == 0   # not enabled: safe
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE and dio.outputs == 1, u_v=5.0, hold=True)
    run_until(b, io, lambda fb: valve.spool_raw == 8192, u_v=5.0, hold=True)
    run_until(b, io, lambda fb: abs(io.value("valve_spool_v") - 5.0) < 1e-3, u_v=5.0, hold=True)
    io.disable()
    run_until(b, io, lambda fb: valve.state == P.VALVE_DISABLED and valve.spool_raw == 0 and dio.outputs == 0, u_v=5.0, hold=True)


def test_permissive_drop_makes_the_outputs_safe_at_once_and_refuses_enable_until_it_returns(rig):
    b, io = rig
    valve, dio = b.devices["valve"], b.devices["io"]
    run_until(b, io, lambda fb: io.permissive)
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE, u_v=3.0, hold=True)
    dio.set_inputs(ESTOP_OK)                                    # enable permissive drops
    run_until(b, io, lambda fb: not io.permissive, u_v=3.0, hold=True)
    assert not io.enabled
    cycles(b, io, 3, u_v=3.0, hold=True)                       # the very next writes are safe
    assert valve.state == P.VALVE_DISABLED and valve.spool_raw == 0 and dio.outputs == 0
    assert "permissive" in io.enable()
    dio.set_inputs(PERMISSIVE)                                  # e-stop chain open, enable closed: still refused
    cycles(b, io, 5)
    assert "permissive" in io.enable()
    dio.set_inputs(ESTOP_OK | PERMISSIVE)
    run_until(b, io, lambda fb: io.permissive)
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE, u_v=3.0, hold=True)


def test_heartbeat_loss_latches_a_fault_naming_the_node_and_makes_the_outputs_safe(rig):
    b, io = rig
    valve, dio = b.devices["valve"], b.devices["io"]
    run_until(b, io, lambda fb: io.permissive)
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE and dio.outputs == 1, u_v=2.0, hold=True)
    b.devices["transducers"].stop()                            # its heartbeat stops (PDOs still come)
    t0 = time.monotonic()
    fb = Feedback()
    st = 0
    while not st & ST_DEVICE_FAULT:
        st, fb = cycles(b, io, 1, u_v=2.0, hold=True, fb=fb)
        assert time.monotonic() - t0 < 5.0
    assert io.fault.startswith("node transducers (0x30) lost") and "consumer time 0.35 s" in io.fault
    cycles(b, io, 3, u_v=2.0, hold=True)
    assert valve.state == P.VALVE_DISABLED and dio.outputs == 0
    assert "node transducers (0x30) lost" in io.enable()
    assert io.reset().startswith("refused: node transducers (0x30) lost")


def test_valve_fault_latches_and_needs_a_reset_that_sends_the_fault_reset(rig):
    b, io = rig
    valve = b.devices["valve"]
    run_until(b, io, lambda fb: io.permissive)
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE, u_v=2.0)
    valve.fault("injected valve fault", P.EMCY_VALVE_CONTROL)
    run_until(b, io, lambda fb: bool(io.fault), u_v=2.0)
    assert "node valve reports Fault" in io.fault and not io.enabled and io.health.emcy_count >= 1
    cycles(b, io, 5, u_v=2.0)
    assert valve.state == P.VALVE_FAULT                              # nothing but a reset leaves Fault
    assert io.reset().startswith("refused: node valve reports Fault")   # still in Fault: the latch stays, but
    run_until(b, io, lambda fb: valve.state == P.VALVE_DISABLED)   # the fault reset went out with it
    run_until(b, io, lambda fb: io.reset() == "")
    assert io.enable() == ""
    run_until(b, io, lambda fb: valve.state == P.VALVE_ACTIVE, u_v=2.0)
