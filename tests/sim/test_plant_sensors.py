"""Sensor models: quantisation, range, 4-20 mA loop, wire break, frozen readings, offsets, seeded noise."""

import math

import numpy as np
import pytest

from presscontrol.errors import ConfigError
from presscontrol.params import PlantParams, PositionSensor, PressParams, PressureSensor, SensorParams, ValveParams
from presscontrol.sim.plant import Plant

PRESS = PressParams()
QUIET = PlantParams(valve=ValveParams(null_leakage=0.0))


def plant(pos=None, pres=None, seed=1):
    s = SensorParams(position=pos or PositionSensor(), pressure=pres or PressureSensor())
    p = Plant(PRESS, QUIET, s, seed=seed)
    p.reset(0.1)
    return p


def test_position_quantisation_offset_and_range():
    p = plant(PositionSensor(resolution_m=1e-5, noise_rms_m=0.0, offset_m=2e-5, range_min_m=0.0, range_max_m=0.15))
    p.reset(0.1234567)
    x, _, _ = p.measure()
    assert x == pytest.approx(round((0.1234567 + 2e-5) / 1e-5) * 1e-5, abs=1e-15)
    assert abs(x / 1e-5 - round(x / 1e-5)) < 1e-9
    p.reset(0.2)
    assert p.measure()[0] == 0.15  # clamped to the transducer's range


def test_position_noise_statistics_and_seed():
    p = plant(PositionSensor(resolution_m=0.0, noise_rms_m=1e-6))
    xs = []
    for _ in range(3000):
        xs.append(p.measure()[0] - p.x1_m)
        p.step(p.rest_command_v)
    xs = np.asarray(xs)
    assert abs(xs.mean()) < 1e-7 and xs.std() == pytest.approx(1e-6, rel=0.08)
    a = plant(seed=11)
    b = plant(seed=11)
    c = plant(seed=12)
    ra = [a.measure() for _ in range(1)] + [(a.step(0.0), a.measure())[1] for _ in range(50)]
    rb = [b.measure() for _ in range(1)] + [(b.step(0.0), b.measure())[1] for _ in range(50)]
    rc = [c.measure() for _ in range(1)] + [(c.step(0.0), c.measure())[1] for _ in range(50)]
    assert ra == rb and ra != rc


def test_measure_is_one_sample_per_cycle():
    p = plant()
    assert p.measure() == p.measure()


def test_pressure_4_20_ma_and_adc_step():
    pres = PressureSensor(range_pa=25e6, adc_bits=16, noise_rms_pa=0.0)
    p = plant(pres=pres)
    p.reset(0.1, 12.5e6, None)
    i1, i2 = p.currents_ma()
    assert i1 == pytest.approx(12.0, abs=1e-12)  # half range = 12 mA
    x, r1, r2 = p.measure()
    lsb = 25e6 / 2 ** 16
    assert r1 == pytest.approx(12.5e6, abs=lsb / 2 + 1e-6)
    assert abs(r1 / lsb - round(r1 / lsb)) < 1e-9 and abs(r2 / lsb - round(r2 / lsb)) < 1e-9
    assert i2 == pytest.approx(4.0 + 16.0 * p.p2_pa / 25e6, abs=1e-12)


def test_pressure_offsets_and_noise():
    pres = PressureSensor(noise_rms_pa=10e3, offset_p1_pa=15e3, offset_p2_pa=-20e3)
    p = plant(pres=pres)
    e1, e2 = [], []
    for _ in range(3000):
        _, r1, r2 = p.measure()
        e1.append(r1 - p.p1_pa)
        e2.append(r2 - p.p2_pa)
        p.step(p.rest_command_v)
    assert np.mean(e1) == pytest.approx(15e3, abs=1e3) and np.mean(e2) == pytest.approx(-20e3, abs=1e3)
    assert np.std(e1) == pytest.approx(10e3, rel=0.1)


def test_overrange_saturates_the_transmitter():
    p = plant(pres=PressureSensor(range_pa=10e6, noise_rms_pa=0.0))
    p.reset(0.1, 15e6, None)  # above the 10 MPa range
    i1, _ = p.currents_ma()
    assert i1 == pytest.approx(20.5)
    assert p.measure()[1] == pytest.approx(10e6 * 16.5 / 16.0, abs=200.0)


@pytest.mark.parametrize("which", ["p1", "p2"])
def test_wire_break_reads_zero_ma_and_negative(which):
    p = plant(pres=PressureSensor(range_pa=25e6, noise_rms_pa=0.0))
    p.inject_fault(f"{which}_wire_break")
    i = p.currents_ma()[0 if which == "p1" else 1]
    r = p.measure()[1 if which == "p1" else 2]
    assert i == 0.0
    assert r == pytest.approx(-25e6 / 4)  # 0 mA -> (0 - 4)/16 of the range: out of range, negative
    assert p.params is not None and f"{which}_wire_break" in p.faults
    p.clear_fault(f"{which}_wire_break")
    assert p.measure()[1 if which == "p1" else 2] > 0


def test_short_frozen_and_offset_faults():
    p = plant(PositionSensor(noise_rms_m=0.0), PressureSensor(noise_rms_pa=0.0))
    p.inject_fault("p2_short")
    assert p.currents_ma()[1] == 25.0
    p.clear_fault()
    x0, p10, _ = p.measure()
    p.inject_fault("x1_frozen")
    p.inject_fault("p1_frozen")
    for _ in range(300):
        p.step(1.0)
    x, r1, _ = p.measure()
    assert x == x0 and r1 == p10 and p.x1_m > x0 + 1e-3
    p.clear_fault("x1_frozen")
    assert p.measure()[0] == pytest.approx(p.x1_m, abs=1e-6)
    p.inject_fault("x1_offset", offset_m=2e-3)
    assert p.measure()[0] == pytest.approx(p.x1_m + 2e-3, abs=1e-6)


def test_fault_names_are_checked():
    p = plant()
    with pytest.raises(ConfigError, match="p3_wire_break"):
        p.inject_fault("p3_wire_break")
    with pytest.raises(ConfigError, match="bogus"):
        p.inject_fault("x1_offset", bogus=1.0)
    with pytest.raises(ConfigError):
        p.inject_fault("x1_offset", offset_m=math.nan)
