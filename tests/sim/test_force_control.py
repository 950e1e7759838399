"""Force control on the simulated press: a position move into a part under a force limit (the override), the
force loop holding a force, bumpless handovers both ways; EDO (its own inner loop) and PID (PI force loop)."""

import pytest

from presscontrol.config import load_scenario
from presscontrol.control.force import (
    MODE_FORCE,
    MODE_POSITION,
    SEL_FMAX,
    SEL_FORCE,
    SEL_POSITION,
    make_force_controller,
)
from presscontrol.control.pipeline import make_pipeline
from presscontrol.errors import ConfigError
from presscontrol.params import Move, TrajectoryParams
from presscontrol.sim.plant import Plant

WORKPIECE = "config/scenarios/workpiece.yaml"  # a 2e7 N/m part at 120 mm


def _run(name, moves, limit_n, seconds, scenario=WORKPIECE, start=0.115, setup=None):
    ld = load_scenario(scenario)
    tp = TrajectoryParams(kind="moves", start_m=start, moves=moves)
    pipe = make_pipeline(ld.config, name, tp)
    pipe._use(make_force_controller(name, pipe.model, ld.config.control))
    c = pipe.controller
    c.set_force(MODE_POSITION, fmax=limit_n)
    plant = Plant.from_scenario(ld, x1_m=start)
    x, p1, p2 = plant.measure()
    pipe.reset(0.0, x, p1, p2)
    rows = []
    for k in range(int(seconds / 1e-3)):
        t = k * 1e-3
        if setup is not None:
            setup(t, c)
        x, p1, p2 = plant.measure()
        u = pipe.step(t, 1e-3, x, p1, p2)
        rows.append((t, plant.model.hydraulic_force_n(plant.p1_pa, plant.p2_pa), u, c.sel, plant.x1_m))
        plant.step(u)
    return rows


def _handovers(rows):
    return [(r[0], abs(r[2] - p[2])) for p, r in zip(rows, rows[1:]) if r[3] != p[3]]


@pytest.mark.parametrize("name", ["edo", "pid_ff"])
def test_position_move_into_a_part_under_a_20kN_force_limit(name):
    """10 mm down at 5 mm/s from 5 mm above a 2e7 N/m part (it would take 100 kN), limit 20 kN, then back up:
    the force never exceeds 20.4 kN (TRUE chamber pressures), the force loop takes over and hands back, and
    the command steps by at most 0.1 V at each handover."""
    moves = (Move(to_m=0.125, v_max_mps=0.005, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.5),
             Move(to_m=0.11, v_max_mps=0.02, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.5))
    rows = _run(name, moves, 2e4, 4.5)
    fmax = max(r[1] for r in rows)
    assert 1.9e4 < fmax <= 2.04e4
    hand = _handovers(rows)
    sels = [r[3] for r in rows]
    assert SEL_FMAX in sels and sels[-1] == SEL_POSITION
    assert hand and max(d for _, d in hand) <= 0.1, hand
    assert abs(rows[-1][4] - 0.11) < 2e-4  # the position loop got the move back


def test_without_the_limit_the_same_move_crushes_the_part():
    """The test above can fail: without the override the position loop pushes far past 20 kN."""
    moves = (Move(to_m=0.125, v_max_mps=0.005, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.2),)
    rows = _run("edo", moves, float("inf"), 2.0)
    assert max(r[1] for r in rows) > 6e4


@pytest.mark.parametrize("name", ["edo", "pid_ff"])
def test_force_mode_holds_a_force(name):
    """Through the narrow entry by hand: a slow move onto the part, force mode at 30 kN for 1 s (a step of the
    force reference: the loop, not a ramp), then position again. The cycle's ramps and bumpless hand-backs
    are in tests/sim/test_press_cycle.py."""
    moves = (Move(to_m=0.1205, v_max_mps=0.005, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=3.0),)
    def setup(t, c):
        if 1.2 <= t < 2.2:
            c.set_force(MODE_FORCE, 3e4, 0.0)
        elif t >= 2.2 and c.fmode == MODE_FORCE:
            c.set_force(MODE_POSITION)

    rows = _run(name, moves, float("inf"), 3.0, setup=setup)
    held = [r[1] for r in rows if 1.9 <= r[0] < 2.2]
    assert max(abs(f - 3e4) for f in held) < 600.0
    assert all(r[3] == SEL_FORCE for r in rows if 1.3 <= r[0] < 2.2)


def test_controllers_without_a_force_variant_are_refused():
    from presscontrol.hydraulics import HydraulicModel
    from presscontrol.params import PressParams

    with pytest.raises(ConfigError, match="controller"):
        make_force_controller("arc", HydraulicModel(PressParams()))
