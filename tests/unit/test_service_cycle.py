"""The press cycle's pieces of pressd without processes: the operator request's checks, the RT link's cycle
record, and the RT child's handling of it (RtService stepped by hand on the in-process press, as
tests/unit/test_service.py does)."""

from __future__ import annotations

import json
import math
import pickle
import time

import pytest

from presscontrol.config import load_press_config
from presscontrol.cycle.recipe import load_recipe
from presscontrol.service import protocol as P

from test_service import CONFIG, REPO, Rig  # noqa: E402 - tests/unit is on sys.path (rootdir-relative)

RECIPE = REPO / "config" / "recipes" / "press-50kN.yaml"


@pytest.fixture(scope="module")
def recipe():
    return load_recipe(RECIPE, load_press_config(CONFIG))


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.sup.close()


def _lim():
    return P.Limits(0.005, 0.205, 0.2, 0.05, 0.2, 1.0, 0.21)


@pytest.mark.parametrize("req, words", [
    ({"cmd": "cycle"}, ["missing field 'recipe'"]),
    ({"cmd": "cycle", "recipe": 3}, ["'recipe'", "string"]),
    ({"cmd": "cycle", "recipe": ""}, ["'recipe'", "empty"]),
    ({"cmd": "cycle", "recipe": "/r.yaml", "part_id": "x" * 129}, ["'part_id'", "128"]),
    ({"cmd": "cycle", "recipe": "/r.yaml", "part_id": "a\nb"}, ["'part_id'", "printable"]),
    ({"cmd": "cycle", "recipe": "/r.yaml", "speed": 1}, ["'speed'", "not a field of 'cycle'"]),
])
def test_cycle_requests_are_checked_naming_the_field(req, words):
    with pytest.raises(P.ProtocolError) as ei:
        P.validate(req, _lim())
    for w in words:
        assert w in str(ei.value), str(ei.value)


def test_cycle_needs_control_access_and_its_record_is_bounded(recipe):
    assert P.level_of("cycle") == P.CONTROL
    cmd, f = P.validate({"cmd": "cycle", "recipe": "/r.yaml", "part_id": "SN-1"}, _lim())
    assert cmd == "cycle" and f == {"recipe": "/r.yaml", "part_id": "SN-1"}
    rec = P.encode_cycle(7, recipe, 123.0)
    assert P.CMD.size < len(rec) <= P.MAX_CYCLE_RECORD and rec[0] == P.C_CYCLE
    assert P.CMD.unpack_from(rec)[1] == 7 and pickle.loads(rec[P.CMD.size:]) == recipe


def _send_cycle(rig, payload, deadline=None):
    rig.rid += 1
    hdr = P.CMD.pack(P.C_CYCLE, rig.rid, 0, math.nan, math.nan, math.nan,
                     time.monotonic() + 10.0 if deadline is None else deadline)
    return rig.send_record(hdr + payload)[0]


def _results(rig):
    out = []
    rig.sup.setblocking(False)
    try:
        while True:
            m = rig.sup.recv(65536)
            if m[0] == P.M_RESULT:
                out.append(json.loads(m[1:]))
    except BlockingIOError:
        pass
    finally:
        rig.sup.settimeout(1.0)
    return out


def test_rt_refuses_a_cycle_it_cannot_run_and_keeps_holding(rig, recipe):
    body = pickle.dumps(recipe)
    rig.cycles(100)
    assert _send_cycle(rig, body) == P.R_NOT_ENABLED
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    rig.cycles(100)
    x = rig.svc.pipe.x1d
    assert _send_cycle(rig, body, deadline=time.monotonic() - 1.0) == P.R_EXPIRED
    assert _send_cycle(rig, b"\x80\x05garbage") == P.R_RECIPE
    assert _send_cycle(rig, pickle.dumps({"steps": []})) == P.R_RECIPE  # not a Recipe
    rig.cycles(50)
    assert rig.state() == "HOLDING" and abs(rig.svc.pipe.x1d - x) < 1e-9 and not rig.loop.fault_bits


def test_rt_runs_a_cycle_refuses_motion_in_it_and_stop_ends_it_with_a_result(rig, recipe):
    rig.cycles(100)
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    rig.cycles(100)
    assert _send_cycle(rig, pickle.dumps(recipe)) == P.R_OK
    assert rig.state() == "CYCLE"
    assert _send_cycle(rig, pickle.dumps(recipe)) == P.R_IN_CYCLE
    assert rig.send(P.C_START, 0.10, 0.02)[0] == P.R_IN_CYCLE
    assert rig.send(P.C_JOG, 0.01, 0.2)[0] == P.R_IN_CYCLE
    rig.cycles(200)
    st = rig.drain()
    assert st["state"] == "CYCLE" and st["cycle_step"] == 0 and st["cycle_elapsed_s"] > 0.1
    assert st["force_n"] is not None
    assert rig.send(P.C_STOP)[0] == P.R_OK
    for _ in range(50):
        rig.cycles(100)
        if rig.state() != "CYCLE":
            break
    assert rig.state() == "HOLDING" and not rig.loop.fault_bits
    res = _results(rig)
    assert len(res) == 1 and res[0]["n"] == 1 and res[0]["recipe"] == recipe.name and res[0]["done"]
    assert "stopped by the operator" in res[0]["nok_reason"] and res[0]["t_end_s"] > res[0]["t_start_s"]
    assert [s["name"] for s in res[0]["steps"]] == ["approach"]
    # motion works again after the cycle
    assert rig.send(P.C_START, 0.10, 0.02)[0] == P.R_OK


def test_a_fault_in_a_cycle_ends_it_nok_with_safe_outputs(rig, recipe):
    rig.cycles(100)
    assert rig.send(P.C_ENABLE)[0] == P.R_OK
    rig.cycles(100)
    assert _send_cycle(rig, pickle.dumps(recipe)) == P.R_OK
    rig.cycles(100)
    i = rig.svc.sim_faults.index("p1_wire_break")
    assert rig.send(P.C_SIM_FAULT, float(i), 1.0)[0] == P.R_OK
    rig.cycles(50)
    assert rig.state() == "FAULT" and rig.backend.last_u_v == 0.0 and not rig.backend.last_holding_valve_open
    res = _results(rig)
    assert len(res) == 1 and res[0]["nok_reason"].startswith(("fault:", "held")), res
