"""Press cycles through pressd (``pressctl cycle``) against the in-process simulated press of
``config/scenarios/press-cycle.yaml`` (a 2e7 N/m part at 120 mm), the recipe config/recipes/press-50kN.yaml.

What must hold: a recipe the daemon's press cannot run is refused naming the key and nothing moves; one cycle
runs end to end, the status shows step, force and position, and the part (key values and curve) is in
``<record dir>/results.sqlite``; ``stop`` in the hold decompresses, then holds (no return); a fault in the
hold goes safe (valve null, holding valve closed) and the part is NOK; a locked database is reported (status
and event log) while the cycle ends safe; a restart keeps the results and the cycle counter.
Every wait polls with a deadline (the VM is loaded): no timing asserts. pressd's in-process press is
lock-step and paced like an I/O node (the loop in bus pacing on it, as on the HIL rig), so the VM's stalls
stall the press too and do not change the physics: the shipped recipe runs as offline.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import time

import pytest

from presscontrol.cli import main
from presscontrol.cycle.store import ResultStore

from test_daemon import REPO, Daemon, enable, wait_for

SCN = REPO / "config" / "scenarios" / "press-cycle.yaml"
SHIPPED = REPO / "config" / "recipes" / "press-50kN.yaml"
CYCLE_S = 60.0  # generous bound of one cycle (about 6.5 s of loop time) on a loaded VM


def _up(tmp_path, name="pressd"):
    d = Daemon(tmp_path, scenario=SCN, name=name)
    try:
        d.wait_up()
    except BaseException:
        _down(d)
        raise
    return d


def _down(d):
    d.kill()
    try:
        os.killpg(d.proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


@pytest.fixture
def press(tmp_path):
    d = _up(tmp_path)
    try:
        yield d
    finally:
        _down(d)


def _done(d, n_before=0):
    """Wait until the cycle has ended and its result was stored or reported failed; the last status."""
    def ended():
        st = d.status()
        r = st["results"]
        return st if st["state"] != "CYCLE" and r["stored"] + r["failed"] > n_before else None
    return wait_for(ended, CYCLE_S, "the end of the press cycle and its result", poll_s=0.1)


def _wait_step(d, name):
    return wait_for(lambda: (lambda s: s if (s.get("press_cycle") or {}).get("step") == name else None)(d.status()),
                    CYCLE_S, f"step {name}", poll_s=0.05)


def _recipe(tmp_path, name="recipe.yaml", **changes):
    text = SHIPPED.read_text().replace("press_config: ../press.yaml", f"press_config: {REPO / 'config' / 'press.yaml'}")
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)  # (every occurrence)
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def recipe_path():
    return SHIPPED


def test_one_cycle_end_to_end_with_its_result_in_the_database(press, capsys, recipe_path):
    enable(press)
    rc = main(["cycle", "--recipe", str(recipe_path), "--part-id", "SN-0001", "--wait", "--socket", press.sock_path])
    out = capsys.readouterr()
    st = press.status()
    last = st["results"]["last"]
    assert last["stored"] and last["cycle"] == 1 and last["result"] == "ok", out.out + out.err
    assert rc == 0, out.out + out.err
    assert f"result {last['result'].upper()}" in out.out and "stored as cycle 1" in out.out
    assert not any(w in (last["nok_reason"] or "") for w in ("fault", "timeout", "limit", "stopped", "held")), last
    # the progress display named the steps with force and position
    for step in ("step approach", "step press", "step hold", "step return"):
        assert step in out.err, out.err
    assert " kN" in out.err and " mm" in out.err
    assert st["state"] == "HOLDING" and st["faults"] == [] and st["results"]["next_cycle"] == 2
    with ResultStore(press.record / "results.sqlite") as db:
        parts = db.parts()
        assert len(parts) == 1
        p = parts[0]
        assert p["cycle"] == 1 and p["part_id"] == "SN-0001" and p["result"] == last["result"] and p["source"] == "pressd"
        assert [s["name"] for s in p["steps"]] == ["approach", "press", "hold", "decompress", "return"]
        assert abs(p["peak_force_n"] - 5e4) < 2000.0
        assert abs(p["hold_force_mean_n"] - 5e4) < 500.0
        curve = db.curve(1)
    # the curve from the shared ring: the whole cycle, loading up to the peak, the ram back at the return's target
    assert len(curve["x_m"]) > 3000 and not curve["truncated"]
    assert max(curve["force_n"]) > 4.8e4 and abs(curve["x_m"][-1] - 0.02) < 1e-3
    ev = [e for e in press.events() if e.get("event") == "part_stored"]
    assert ev and ev[-1]["cycle"] == 1 and ev[-1]["result"] == last["result"]
    assert main(["status", "--socket", press.sock_path]) == 0
    text = capsys.readouterr().out
    assert "cycle      press-50kN  part SN-0001  not running" in text and "1 stored, 0 failed, next cycle 2" in text


def test_a_recipe_the_press_cannot_make_is_refused_naming_the_key_and_nothing_moves(press, tmp_path, capsys, recipe_path):
    st0 = enable(press)
    bad = _recipe(tmp_path, "bad.yaml", **{"force_n: 50000.0 ": "force_n: 90000.0 "})
    rc = main(["cycle", "--recipe", str(bad), "--socket", press.sock_path])
    err = capsys.readouterr().err
    assert rc == 2 and "steps[1].force_n" in err and "90000" in err, err
    r = press.request({"cmd": "cycle", "recipe": "relative.yaml"})
    assert not r["ok"] and "absolute" in r["error"]
    r = press.request({"cmd": "cycle", "recipe": str(recipe_path), "part_id": "x" * 200})
    assert not r["ok"] and "part_id" in r["error"]
    time.sleep(0.3)
    st = press.status()
    assert st["state"] == "HOLDING" and abs(st["x1_m"] - st0["x1_m"]) < 2e-4 and st["results"]["stored"] == 0


def test_stop_during_the_hold_decompresses_then_holds(press, recipe_path):
    enable(press)
    r = press.request({"cmd": "cycle", "recipe": str(recipe_path)})
    assert r["ok"], r
    st = _wait_step(press, "hold")
    assert st["state"] == "CYCLE" and st["force_n"] > 4e4
    x_hold = st["x1_m"]
    assert press.request({"cmd": "start", "to_m": 0.05, "speed_mps": 0.01})["ok"] is False  # busy: no move now
    assert press.request({"cmd": "stop"})["ok"]
    st = _done(press)
    assert st["state"] == "HOLDING" and st["faults"] == [] and st["enabled"]
    last = st["results"]["last"]
    assert last["result"] == "nok" and "stopped by the operator" in last["nok_reason"]
    # decompressed (the force is down) and held where it was: no return stroke
    assert st["force_n"] < 2000.0, st["force_n"]
    assert abs(st["x1_m"] - x_hold) < 3e-3 and st["x1_m"] > 0.11
    with ResultStore(press.record / "results.sqlite") as db:
        p = db.parts()[-1]
    names = [s["name"] for s in p["steps"]]
    assert "return" not in names and p["result"] == "nok"


def test_a_fault_during_the_hold_goes_safe(press, recipe_path):
    enable(press)
    assert press.request({"cmd": "cycle", "recipe": str(recipe_path)})["ok"]
    _wait_step(press, "hold")
    assert press.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": True})["ok"]
    st = press.wait_state("FAULT", 10)
    # the loop's range check (MEASUREMENT_INVALID) latches first; the safety monitor names the transducer after
    # its 3-cycle filter, so a status record from those cycles shows the first alone (seen under load, where
    # the loop runs slower than the test's polling): the transducer must be named within the same bound
    st = wait_for(lambda: (lambda s: s if "P1_TRANSDUCER" in s["faults"] else None)(press.status()), 10,
                  "P1_TRANSDUCER among the latched faults")
    assert st["state"] == "FAULT", st
    st = wait_for(lambda: (lambda s: s if s["results"]["stored"] + s["results"]["failed"] else None)(press.status()),
                  CYCLE_S, "the faulted part's result")
    assert st["u_v"] == 0.0 and st["holding_valve_open"] is False
    last = st["results"]["last"]
    assert last["result"] == "nok" and last["nok_reason"], last
    # and it stays safe: a new cycle is refused while the fault is latched
    r = press.request({"cmd": "cycle", "recipe": str(recipe_path)})
    assert not r["ok"] and "fault" in r["error"]
    assert press.status()["u_v"] == 0.0


def test_a_locked_database_is_reported_and_the_cycle_ends_safe(press, recipe_path):
    enable(press)
    db = sqlite3.connect(str(press.record / "results.sqlite"), isolation_level=None, timeout=0.1)
    try:
        assert press.request({"cmd": "cycle", "recipe": str(recipe_path)})["ok"]
        db.execute("BEGIN EXCLUSIVE")  # another process holds the database for the whole cycle
        st = _done(press)
    finally:
        db.close()
    assert st["state"] == "HOLDING" and st["faults"] == [] and st["holding_valve_open"] is True
    res = st["results"]
    assert res["failed"] == 1 and res["stored"] == 0 and "locked" in res["error"], res
    assert res["last"]["stored"] is False and res["last"]["result"] in ("ok", "nok")
    assert "fault" not in (res["last"]["nok_reason"] or "")
    ev = [e for e in press.events() if e.get("event") == "results_store_failed"]
    assert ev and "locked" in ev[-1]["error"]
    # the ram went back to the return position: the cycle ended as the recipe says
    assert abs(st["x1_m"] - 0.02) < 1e-3


def test_a_restart_keeps_the_results_and_the_cycle_counter(tmp_path, capsys, recipe_path):
    d = _up(tmp_path)
    try:
        enable(d)
        assert d.request({"cmd": "cycle", "recipe": str(recipe_path), "part_id": "A"})["ok"]
        assert _done(d)["results"]["last"]["cycle"] == 1
        d.stop()
    finally:
        _down(d)
    d = _up(tmp_path, name="pressd2")
    try:
        st = d.status()
        assert st["results"]["next_cycle"] == 2 and st["results"]["error"] is None
        enable(d)
        assert d.request({"cmd": "cycle", "recipe": str(recipe_path), "part_id": "B"})["ok"]
        assert _done(d)["results"]["last"]["cycle"] == 2
    finally:
        _down(d)
    capsys.readouterr()
    assert main(["results", "--db", str(tmp_path / "rec" / "results.sqlite"), "--json"]) == 0
    parts = json.loads(capsys.readouterr().out)
    parts = parts["parts"] if isinstance(parts, dict) else parts
    assert [(p["cycle"], p["part_id"]) for p in parts] == [(1, "A"), (2, "B")]
