"""External loads: step, sine, contact spring, CSV series (relative to the scenario file), and their effect."""

import math

import pytest

from presscontrol.config import load_scenario
from presscontrol.errors import ConfigError
from presscontrol.params import ContactLoad, CsvLoad, PlantParams, PressParams, SineLoad, StepLoad, ValveParams
from presscontrol.sim.loads import ContactForce, SineForce, StepForce, TableForce, read_force_csv
from presscontrol.sim.plant import Plant

PRESS = PressParams()


def test_step_and_sine_forces():
    s = StepForce(StepLoad(force_n=5000.0, on_s=9.0, off_s=15.0))
    assert [s.force(t) for t in (8.999, 9.0, 14.999, 15.0)] == [0.0, 5000.0, 5000.0, 0.0]
    assert s.edges() == (9.0, 15.0)
    w = SineForce(SineLoad(amplitude_n=1000.0, frequency_hz=0.05, offset_n=10.0))
    assert w.force(5.0) == pytest.approx(1010.0) and w.force(15.0) == pytest.approx(-990.0)


def test_contact_spring_and_damper():
    c = ContactForce(ContactLoad(onset_m=0.12, stiffness_npm=2e7, damping_nspm=1e4))
    assert c.force(0.0, 0.119, 0.01) == 0.0
    assert c.force(0.0, 0.121, 0.0) == pytest.approx(2e4)
    assert c.force(0.0, 0.121, 0.01) == pytest.approx(2e4 + 100.0)
    assert c.force(0.0, 0.121, -0.01) == pytest.approx(2e4)  # damper only while compressing


def test_csv_load_interpolates_and_holds(tmp_path):
    f = tmp_path / "f.csv"
    f.write_text("t_s,force_n\n0,0\n1,1000\n3,-1000\n")
    t = TableForce(CsvLoad(file="f.csv", scale=2.0), base_dir=tmp_path)
    assert [t.force(x) for x in (-1.0, 0.5, 2.0, 3.0, 10.0)] == pytest.approx([0.0, 1000.0, 0.0, -2000.0, -2000.0])
    assert t.force(0.25) == pytest.approx(500.0)  # going back in time still works


@pytest.mark.parametrize("text,where", [
    ("time,force_n\n0,1\n", "t_s"),
    ("t_s,force_n\n0,1\nx,2\n", "line 3, column t_s"),
    ("t_s,force_n\n0,1\n0,2\n", "line 3, column t_s"),
    ("t_s,force_n\n0,1\n1,inf\n", "line 3, column force_n"),
])
def test_csv_load_errors_name_line_and_column(tmp_path, text, where):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        read_force_csv(f)
    assert where in str(ei.value) and "bad.csv" in str(ei.value)


def test_loads_act_on_the_plant():
    pp = PlantParams(valve=ValveParams(null_leakage=0.0))
    p = Plant(PRESS, pp, loads=(StepLoad(force_n=5000.0, on_s=0.1, off_s=1e9),))
    p.reset(0.1)
    for _ in range(100):
        p.step(p.rest_command_v)
    assert p.load_n == 5000.0 and abs(p.x1_m - 0.1) < 1e-9
    for _ in range(100):
        p.step(p.rest_command_v)
    assert p.x1_m < 0.1 - 1e-6  # the load pushes the ram up (positive opposes +x)
    # rest pressures balance a load present at t = 0
    q = Plant(PRESS, pp, loads=(StepLoad(force_n=3000.0, on_s=0.0),))
    q.reset(0.1)
    m = q.model
    assert m.A1 * q.p1_pa - m.A2 * q.p2_pa + m.G - 3000.0 == pytest.approx(0.0, abs=1e-6)


def test_workpiece_contact_stops_the_ram():
    pp = PlantParams(valve=ValveParams(null_leakage=0.0))
    p = Plant(PRESS, pp, loads=(ContactLoad(onset_m=0.12, stiffness_npm=2e7),))
    p.reset(0.11)
    for _ in range(1500):
        p.step(0.5)
    # against the part: force balance with the spring, no motion; max press force ~ A1 ps + G (relief at 14 MPa)
    assert abs(p.x2_mps) < 1e-4
    pen = p.x1_m - 0.12
    assert 0.0 < pen < (p.model.A1 * 14.5e6 + p.model.G) / 2e7
    assert p.load_n == pytest.approx(2e7 * pen, rel=1e-6)


def test_csv_load_relative_to_scenario_file(tmp_path):
    (tmp_path / "press.yaml").write_text((__import__("pathlib").Path(__file__).parents[2] / "config/press.yaml").read_text().replace("frame_map: frames/canopen-aio.yaml", ""))
    (tmp_path / "loads").mkdir()
    (tmp_path / "loads" / "f.csv").write_text("t_s,force_n\n0,0\n0.5,2000\n")
    (tmp_path / "s.yaml").write_text(
        "press_config: press.yaml\nduration_s: 1.0\ntrajectory: {kind: hold, start_m: 0.1}\n"
        "loads:\n  - type: csv\n    file: loads/f.csv\n")
    ls = load_scenario(tmp_path / "s.yaml")
    p = Plant.from_scenario(ls)
    for _ in range(250):
        p.step(0.0)
    assert p.load_n == pytest.approx(1000.0)
    assert not math.isnan(p.x1_m)
