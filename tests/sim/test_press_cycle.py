"""The press cycle offline: config/recipes/press-50kN.yaml on the nominal press and on the mismatch-II plant
(config/scenarios/press-cycle*.yaml), through the same pipeline the RT loop runs; the must-show figures of
issue 10 on the TRUE chamber pressures, and the cycle's safe ends (no part, a stop, a hold)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.config import load_scenario
from presscontrol.cycle.result import part_result, sim_cycle_report
from presscontrol.sim import runner

SCENARIOS = ("config/scenarios/press-cycle.yaml", "config/scenarios/press-cycle-mismatch.yaml")


def _run(path, controller="edo", loaded=None, duration=None):
    ld = loaded or load_scenario(path)
    pipe = runner.make_controller(ld, controller)
    res = runner.simulate(ld, pipe, controller=controller, duration_s=duration)
    return ld, pipe, res


@pytest.fixture(scope="module", params=SCENARIOS, ids=["nominal", "mismatch-II"])
def cycle(request):
    ld, pipe, res = _run(request.param)
    return ld, pipe, res, sim_cycle_report(res, pipe.seq, ld)


def test_the_issue_figures(cycle):
    ld, pipe, res, c = cycle
    assert c["result"] == "ok", c["nok_reason"]
    assert [s["name"] for s in c["steps"]] == ["approach", "press", "hold", "decompress", "return"]
    assert c["force_overshoot_n"] <= 0.02 * 5e4          # <= 2 % of the setpoint
    assert c["hold_force_error_max_n"] <= 500.0           # +-1 % from 100 ms after reaching it
    assert c["hold_du_rms_v"] <= 0.020                    # per-cycle command change in the hold
    assert c["relief_open_s"] == 0.0                      # the relief never opens
    assert c["force_at_return_start_n"] < 2000.0          # decompressed before the return
    assert 4.9e4 < c["peak_force_n"] < 5.1e4
    # the return starts only after the force is below 2 kN, on the true force
    t = res.column("t_s")
    F = ld.config.press.area_cap_m2 * res.column("p1_true_pa") - ld.config.press.area_rod_m2 * res.column("p2_true_pa")
    t_ret = c["steps"][-1]["t_start_s"]
    assert np.all(F[t >= t_ret - 1e-9][:500] < 2000.0)
    # the ram is back and at rest
    assert abs(res.column("x1_true_m")[-1] - 0.02) < 5e-4


def test_no_command_step_at_any_transition(cycle):
    ld, pipe, res, c = cycle
    u = res.column("u_v")
    t = res.column("t_s")
    for s in c["steps"][1:]:
        k = int(np.searchsorted(t, s["t_start_s"] - 1e-9))
        assert abs(u[k] - u[k - 1]) <= 0.1, (s["name"], u[k - 1], u[k])
    assert np.max(np.abs(np.diff(u))) <= 0.1


def test_the_part_record_from_the_transducers(cycle):
    ld, pipe, res, c = cycle
    part = part_result(pipe.seq)
    v = part["values"]
    assert part["result"] == "ok" and part["recipe"] == "press-50kN" and part["recipe_version"] == 1
    assert 0.1195 < v["contact_position_m"] < 0.1215     # the part's surface is at 120 mm
    assert abs(v["hold_force_mean_n"] - 5e4) < 300.0
    assert v["hold_force_min_n"] <= v["hold_force_mean_n"] <= v["hold_force_max_n"]
    assert v["dwell_s"] == pytest.approx(1.0, abs=2e-3)
    assert 0.122 < v["peak_position_m"] < 0.1235
    n = len(part["curve"]["x_m"])
    assert n == pipe.seq.n_curve and n > 5000 and not part["curve_truncated"]
    assert [d["element"] for d in part["evaluation"]][:2] == ["window contact", "window final-force"]


def test_pid_ff_runs_the_same_cycle():
    ld, pipe, res = _run(SCENARIOS[0], "pid_ff")
    c = sim_cycle_report(res, pipe.seq, ld)
    assert c["result"] == "ok" and c["force_overshoot_n"] <= 1000.0 and c["hold_force_error_max_n"] <= 500.0


def test_no_part_ends_at_the_position_limit_nok_and_safe(tmp_path):
    """Without a part the press step runs into its position limit at the speed limit: NOK, decompress, return."""
    ld = load_scenario(SCENARIOS[0])
    scn = dataclasses.replace(ld.scenario, loads=())
    ld = dataclasses.replace(ld, scenario=scn)
    ld, pipe, res = _run(None, loaded=ld, duration=9.0)
    seq = pipe.seq
    assert seq.done and "position limit" in seq.nok_reason
    x = res.column("x1_true_m")
    assert x.max() <= 0.128 + 3e-4                        # the position limit held
    v = res.column("x2_true_mps")
    t = res.column("t_s")
    press = next(s for s in seq.step_times() if s["name"] == "press")
    m = (t >= press["t_start_s"]) & (t < press["t_end_s"])
    assert v[m].max() <= 0.0125                           # the speed limit (10 mm/s), with the position
    m &= t >= press["t_start_s"] + 0.1                    # law's catch-up transient after its ramp (25 %)
    assert v[m].max() <= 0.0105                           # then within 5 %
    assert abs(x[-1] - 0.02) < 5e-4                       # and it went home


def test_stop_during_the_hold_decompresses_then_holds():
    ld = load_scenario(SCENARIOS[0])
    pipe = runner.make_controller(ld, "edo")
    from presscontrol.sim.plant import Plant

    plant = Plant.from_scenario(ld)
    x, p1, p2 = plant.measure()
    pipe.reset(0.0, x, p1, p2)
    stopped = None
    xs, fs = [], []
    for k in range(6000):
        t = k * 1e-3
        if stopped is None and pipe.seq.step is not None and pipe.seq.step.name == "hold" and t - pipe.seq.t0_step > 0.3:
            pipe.stop_cycle()
            stopped = t
        x, p1, p2 = plant.measure()
        u = pipe.step(t, 1e-3, x, p1, p2)
        plant.step(u)
        xs.append(plant.x1_m)
        fs.append(plant.model.hydraulic_force_n(plant.p1_pa, plant.p2_pa))
    seq = pipe.seq
    assert stopped is not None and seq.done and seq.nok_reason == "stopped by the operator"
    names = [s["name"] for s in seq.step_times()]
    assert "return" not in names and names[-1] == "decompress"
    assert fs[-1] < 2000.0 and abs(xs[-1] - xs[-500]) < 1e-4   # decompressed, held at rest near the part
    assert xs[-1] > 0.119


def test_pressctl_sim_json_has_the_cycle_object(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["sim", "--scenario", SCENARIOS[0], "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    c = s["cycle"]
    for k in ("peak_force_n", "force_overshoot_n", "hold_force_error_max_n", "hold_start_s", "cycle_time_s",
              "relief_open_s", "result", "steps"):
        assert k in c
    assert c["result"] == "ok" and all(set(st) == {"name", "t_start_s", "t_end_s"} for st in c["steps"])
    header = out.read_text().split("\n", 1)[0].split(",")
    assert {"force_n", "force_cmd_n", "force_sel", "cycle_step", "cycle_phase"} <= set(header)
    assert math.isfinite(c["cycle_time_s"])


def test_a_locked_results_database_is_reported_and_the_cycle_still_ends_safe(tmp_path, capsys):
    import sqlite3

    from presscontrol.cycle.store import ResultStore

    db = tmp_path / "results.sqlite"
    assert main(["sim", "--scenario", SCENARIOS[0], "--out", str(tmp_path / "a.csv"), "--results", str(db), "--json",
                 "--part-id", "SN-0001"]) == 0
    assert json.loads(capsys.readouterr().out)["cycle"]["stored_cycle"] == 1
    with ResultStore(db) as st:
        assert st.parts()[0]["part_id"] == "SN-0001" and st.parts()[0]["source"] == "sim:press-cycle"
    other = sqlite3.connect(str(db), isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    try:
        assert main(["sim", "--scenario", SCENARIOS[0], "--out", str(tmp_path / "b.csv"), "--results", str(db), "--json"]) == 0
    finally:
        other.execute("ROLLBACK")
        other.close()
    cap = capsys.readouterr()
    c = json.loads(cap.out)["cycle"]
    assert "locked by another process" in cap.err and c["stored_cycle"] is None
    assert c["result"] == "ok" and c["steps"][-1]["t_end_s"] is not None  # the cycle ended, the ram went home
    with ResultStore(db) as st:
        assert st.next_cycle() == 2


def test_a_part_higher_than_expected_is_found_by_contact_during_the_approach():
    """The part's surface at 105 mm, 10 mm above the approach's target: contact (force rise with a speed
    drop) ends the approach at the surface under its 10 kN force limit (overshoot from the 50 mm/s impact),
    the press step goes on from there, and the contact window makes the part NOK."""
    from presscontrol.params import ContactLoad

    ld = load_scenario(SCENARIOS[0])
    part = ContactLoad(onset_m=0.105, stiffness_npm=2e7, damping_nspm=2e4)
    ld = dataclasses.replace(ld, scenario=dataclasses.replace(ld.scenario, loads=(part,)))
    ld, pipe, res = _run(None, loaded=ld)
    c = sim_cycle_report(res, pipe.seq, ld)
    assert 0.105 < pipe.seq.key_values()["contact_position_m"] < 0.107
    t = res.column("t_s")
    m = t < c["steps"][0]["t_end_s"]
    assert res.column("force_n")[m].max() < 1.35e4
    assert c["result"] == "nok" and c["nok_reason"].startswith("window contact")
    assert c["steps"][-1]["name"] == "return" and abs(res.column("x1_true_m")[-1] - 0.02) < 5e-4


def test_the_sequencer_does_not_allocate_per_cycle():
    """A 700-cycle stretch of the hold through the whole pipeline leaves no net allocation behind (the
    curve buffers are preallocated, the statistics are floats)."""
    import tracemalloc

    from presscontrol.sim.plant import Plant

    ld = load_scenario(SCENARIOS[0])
    pipe = runner.make_controller(ld, "edo")
    plant = Plant.from_scenario(ld)
    x, p1, p2 = plant.measure()
    pipe.reset(0.0, x, p1, p2)
    k = 0

    def cycles(n):
        nonlocal k
        for _ in range(n):
            x, p1, p2 = plant.measure()
            plant.step(pipe.step(k * 1e-3, 1e-3, x, p1, p2))
            k += 1

    while not (pipe.seq.step is not None and pipe.seq.step.name == "hold"):
        cycles(1)
    cycles(100)
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    cycles(700)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = [s for s in after.compare_to(before, "filename") if "presscontrol/cycle" in str(s.traceback) or "control/force" in str(s.traceback)]
    assert sum(s.size_diff for s in grown) < 2000, grown[:5]
    assert pipe.seq.step.name == "hold"


def _recipe_variant(tmp_path, edit):
    import yaml

    d = yaml.safe_load(open("config/recipes/press-50kN.yaml"))
    d["press_config"] = str(__import__("pathlib").Path("config/press.yaml").resolve())
    d["evaluation"] = {}
    edit(d)
    rp = tmp_path / "recipe.yaml"
    rp.write_text(yaml.safe_dump(d))
    s = yaml.safe_load(open(SCENARIOS[0]))
    s["press_config"] = d["press_config"]
    s["recipe"] = str(rp)
    sp = tmp_path / "scenario.yaml"
    sp.write_text(yaml.safe_dump(s))
    return sp


@pytest.mark.parametrize("to_m,limit,ok", [(0.1215, 5e4, True), (0.1235, 3e4, False)], ids=["reached", "force-limited"])
def test_press_to_a_position_with_a_force_limit(tmp_path, to_m, limit, ok):
    """mode: position. 1.5 mm into the part (about 28 kN) under a 50 kN limit: ok. 3.5 mm (about 68 kN) under
    a 30 kN limit: the limit holds the ram (F <= 30.6 kN), the part is NOK, the cycle decompresses and returns."""
    def edit(d):
        d["steps"][1] = {"type": "press", "name": "press", "mode": "position", "to_m": to_m, "force_n": limit,
                         "speed_mps": 0.005, "timeout_s": 5.0}
        d["steps"][2] = {"type": "hold", "name": "hold", "mode": "position", "dwell_s": 0.5}

    ld, pipe, res = _run(_recipe_variant(tmp_path, edit))
    c = sim_cycle_report(res, pipe.seq, ld)
    F = ld.config.press.area_cap_m2 * res.column("p1_true_pa") - ld.config.press.area_rod_m2 * res.column("p2_true_pa")
    assert F.max() <= limit * 1.02
    assert abs(res.column("x1_true_m")[-1] - 0.02) < 5e-4
    if ok:
        assert c["result"] == "ok", c["nok_reason"]
        assert abs(pipe.seq.key_values()["peak_position_m"] - to_m) < 3e-4
    else:
        assert c["result"] == "nok" and c["nok_reason"].startswith("force limit 30000 N held the ram")
        assert [s["name"] for s in c["steps"]][-2:] == ["decompress", "return"]
        e = res.column("x1_true_m") - res.column("x1d_m")
        assert np.abs(e).max() < 2e-3  # the reference never ran away from the ram (following-error monitor)


class _BreakingPart:
    """A 2e7 N/m part at 120 mm that breaks at 30 kN: from then on it resists with 3 kN only."""

    time_only = False

    def __init__(self):
        self.broken = False

    def force(self, t, x1, x2):
        pen = x1 - 0.12
        if pen <= 0.0:
            return 0.0
        f = 2e7 * pen
        if f >= 3e4:
            self.broken = True
        return 3000.0 if self.broken else f


def test_breakthrough_in_force_mode_is_caught_by_the_speed_and_position_limits():
    """The part gives way at 30 kN while the force ramps to 50 kN. The oil compressed to 30 kN (about 5 cm^3
    in the cap side) expands at once and throws the ram ~0.9 mm at up to ~150 mm/s within a few ms: no valve
    command can stop that. Then the leash's position law holds the speed limit (from 50 ms after the break;
    30 ms before the EDO learnt its valve's flow gain online, which the break's transient disturbs)
    and stops the ram at the position limit; the part is NOK, the cycle ends safe."""
    ld = load_scenario(SCENARIOS[0])
    part = _BreakingPart()
    ld = dataclasses.replace(ld, scenario=dataclasses.replace(ld.scenario, loads=(part,)))
    ld, pipe, res = _run(None, loaded=ld, duration=9.0)
    assert part.broken
    seq = pipe.seq
    assert "position limit 0.128 m reached" in seq.nok_reason
    t = res.column("t_s")
    x = res.column("x1_true_m")
    v = res.column("x2_true_mps")
    press = next(s for s in seq.step_times() if s["name"] == "press")
    m = (t >= press["t_start_s"]) & (t < press["t_end_s"])
    k = int(np.argmax(v * m))                             # the break: the oil's decompression
    t_break = t[k - 1]
    assert v[k] > 0.05 and x[(t >= t_break) & (t < t_break + 0.03)].max() - x[k - 1] < 1.2e-3
    after = m & (t >= t_break + 0.05)
    assert v[after].max() <= 0.011                        # then the speed limit (10 mm/s) holds, within 10 %
    assert x.max() <= 0.128 + 3e-4                        # and the position limit
    assert [s["name"] for s in seq.step_times()][-2:] == ["decompress", "return"]
    assert abs(x[-1] - 0.02) < 5e-4
