"""The simulated I/O node drives the valve's enable: its safe outputs (command timeout, NMT stop, not
operational) take the enable away, so a real Plant's valve goes to its fail-safe position by itself; a live
command of null with the holding valve closed does not. With the vented fail-safe the ram settles once (the
trapped rod side decompresses, see tests/sim/test_plant_failsafe.py) and then holds."""

from __future__ import annotations

import itertools

import can
import pytest

from presscontrol import frames as F
from presscontrol.params import PlantParams, PressParams, ValveParams
from presscontrol.sim.can_device import CanDevice
from presscontrol.sim.plant import Plant

FM = F.load_frame_map()
CMD = FM.command_frame
PRESS = PressParams()
_ids = itertools.count()
TIMEOUT_CYCLES = 5


@pytest.fixture
def node():
    channel = f"test_can_device_failsafe_{next(_ids)}"
    ctl = can.Bus(interface="virtual", channel=channel)
    bus = can.Bus(interface="virtual", channel=channel)
    plant = Plant(PRESS, PlantParams(valve=ValveParams(fail_safe="vent")))
    plant.reset(0.1)
    dev = CanDevice(plant, FM, bus, command_timeout_cycles=TIMEOUT_CYCLES)
    dev.boot()
    dev.handle(can.Message(arbitration_id=0, is_extended_id=False, data=bytes([F.NMT_START, 0])))
    yield dev, plant
    ctl.shutdown()
    bus.shutdown()


def command(u, hold, alive):
    return can.Message(arbitration_id=CMD.id, is_extended_id=False,
                       data=CMD.codec.encode({"u_v": u, "holding_valve_open": hold, "alive": alive % 256}))


def drive(dev, u, hold, steps, alive0=1):
    for k in range(steps):
        dev.handle(command(u, hold, alive0 + k))
        dev.step()
    return alive0 + steps


def test_command_timeout_disables_the_valve_and_the_ram_holds(node):
    dev, plant = node
    alive = drive(dev, 1.1, True, 300)                # moving down at about 31 mm/s
    assert plant.valve_enabled and dev.valve_enabled and plant.x2_mps > 0.025
    m = plant.model
    # the controller goes quiet: the node times out by itself (the ram moves on meanwhile)
    for _k in range(TIMEOUT_CYCLES + 1):
        x_last, p2_last = plant.x1_m, plant.p2_pa     # the state the safe outputs start from
        dev.step()
        if dev.safe_state:
            break
    assert dev.timeouts == 1
    assert not plant.valve_enabled and not plant.holding_valve_open and dev.status()["valve_enabled"] is False
    for _ in range(2500):                              # the vented settle (about 2 s with the 2 % opening)
        dev.step()
    # one-time settle: upwards, by the decompression of the trapped rod side (6.3 MPa -> G/A2)
    rise = m.volumes(x_last)[1] * (p2_last - m.G / m.A2) / (m.beta * m.A2)
    assert plant.x1_m - x_last == pytest.approx(-rise, rel=0.05)
    assert plant.p1_pa - m.pt < 5e3 and plant.p2_pa == pytest.approx(m.G / m.A2, rel=0.01)
    # then the drift over 5 s stays below 0.1 mm (in fact micrometres)
    x_settled = plant.x1_m
    worst = 0.0
    for _ in range(5000):
        dev.step()
        worst = max(worst, abs(plant.x1_m - x_settled))
    assert worst < 0.1e-3 and worst < 5e-6
    # a fresh command gives the enable back
    dev.handle(command(0.0, False, alive + 1))
    assert dev.valve_enabled and plant.valve_enabled
    dev.step()
    assert plant.valve_enabled


def test_a_live_null_command_with_the_holding_valve_closed_keeps_the_valve_enabled(node):
    dev, plant = node
    drive(dev, 0.0, False, 50)
    assert not dev.safe_state and plant.valve_enabled and plant.fail_safe_pos == 0.0


def test_nmt_stop_and_pre_operational_disable_the_valve(node):
    dev, plant = node
    alive = drive(dev, 0.5, True, 20)
    dev.handle(can.Message(arbitration_id=0, is_extended_id=False, data=bytes([F.NMT_STOP, 0])))
    assert not plant.valve_enabled
    dev.step()
    assert plant.fail_safe_pos > 0.0 and plant.u_applied_v == 0.0
    dev.handle(can.Message(arbitration_id=0, is_extended_id=False, data=bytes([F.NMT_START, 0])))
    assert not plant.valve_enabled                    # operational, but no command since the start yet
    drive(dev, 0.5, True, 1, alive)
    assert plant.valve_enabled
    dev.handle(can.Message(arbitration_id=0, is_extended_id=False, data=bytes([F.NMT_PRE_OPERATIONAL, 0])))
    assert not plant.valve_enabled
