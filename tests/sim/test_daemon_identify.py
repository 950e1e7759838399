"""The identification stroke through pressd (issue 13 item 1): ``pressctl identify --stroke`` runs
config/recipes/identify.yaml on the simulated press of config/scenarios/identify.yaml (edges 1.15/0.85, overlap
0.05 V, beta x0.8, friction x1.4, Stribeck 1.3, mass x1.2) through the daemon, within its window and with the
loop's monitors; pressd records it into a CSV of its record directory, and ``pressctl identify --csv`` fits it:
the same tolerances as the offline path (tests/sim/test_identify.py): 10 % on the flow gains, the bulk modulus,
friction and mass, 20 % on the overlap.

pressd's in-process press is lock-step and paced (the loop in bus pacing on it): the VM's stalls stall the press
too. One stroke (about 17 s of loop time) and one fit (8 optimiser steps, about a minute of CPU) are shared by
the tests of the module. Every wait polls with a deadline.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.config import load_press_config, load_scenario
from presscontrol.ident.fit import NAMES, BaseModel, identify, read_recording

from test_daemon import REPO, Daemon, enable, wait_for
from test_daemon_cycle import _down

SCN = REPO / "config" / "scenarios" / "identify.yaml"
STROKE = REPO / "config" / "recipes" / "identify.yaml"
# the scenario's press against config/press.yaml (fit.PARAMETERS order; leakage 4e-13 against the nominal 3e-13 x ...)
TRUTH = {"flow_gain_a": 1.15, "flow_gain_b": 0.85, "overlap": 0.05, "bulk_modulus": 0.8, "viscous_damping": 1.4,
         "coulomb_friction": 1.4, "mass": 1.2}
TOL = {"overlap": 0.20}


@pytest.fixture(scope="module")
def stroke_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ident")
    d = Daemon(tmp, scenario=SCN)
    try:
        d.wait_up()
        enable(d)
        out = tmp / "stroke.json"
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(["identify", "--stroke", str(STROKE), "--socket", d.sock_path, "--json", "--timeout", "300"])
        out.write_text(buf.getvalue())
        rep = json.loads(buf.getvalue().strip().splitlines()[-1])
        st = d.status()
        events = d.events()
        yield {"rc": rc, "rep": rep, "status": st, "events": events, "daemon": d, "tmp": tmp}
    finally:
        _down(d)


@pytest.fixture(scope="module")
def fit(stroke_run):
    path = stroke_run["rep"]["path"]
    rec = read_recording(path)
    base = BaseModel.from_config(load_press_config(REPO / "config" / "press.yaml"), load_scenario(SCN).scenario)
    return identify(rec, base, max_nfev=8), rec


def test_stroke_runs_through_pressd_and_is_recorded(stroke_run):
    rep, st = stroke_run["rep"], stroke_run["status"]
    assert stroke_run["rc"] == 0, rep
    assert rep["done"] and not rep["truncated"] and rep["ok"]
    assert rep["span_s"] >= 16.8  # the whole stroke (16.8 s) and the rows before it
    # after the stroke the controller holds the ram; nothing latched
    faults = [e for e in stroke_run["events"] if e.get("event") in ("fault_latched", "identify_captured")]
    assert st["state"] == "HOLDING" and st["faults"] == [], faults
    assert st["identify"]["count"] == 1 and st["identify"]["running"] is None
    names = [e.get("event") for e in stroke_run["events"]]
    assert "identify_captured" in names
    cmds = [e for e in stroke_run["events"] if e.get("event") == "command" and e.get("cmd") == "identify"]
    assert cmds and cmds[-1]["ok"]


def test_stroke_stays_in_its_window_and_below_its_speed(fit):
    _, rec = fit
    from presscontrol.ident.stroke import load_stroke

    s = load_stroke(STROKE)
    assert np.all(np.abs(rec.x1 - s.centre_m) <= s.window_m)
    v = np.gradient(rec.x1, rec.t)
    k = 25  # over 25 ms (the transducer's noise differentiated sample by sample is not a speed)
    vs = (rec.x1[k:] - rec.x1[:-k]) / (rec.t[k:] - rec.t[:-k])
    assert np.max(np.abs(vs)) <= s.max_speed_mps
    assert np.all(np.abs(rec.u) <= s.max_command_v + 1e-9)
    assert v.size == rec.x1.size


@pytest.mark.parametrize("param", sorted(TRUTH))
def test_fit_of_the_daemon_record_recovers_the_press(fit, param):
    res, _ = fit
    i = NAMES.index(param)
    err = res.theta[i] / TRUTH[param] - 1.0
    assert abs(err) < TOL.get(param, 0.10), (param, res.theta[i], TRUTH[param])


def test_fit_replay_error_falls(fit):
    res, _ = fit
    # the figures docs/commissioning.md quotes (pytest -s shows them)
    print("\nthrough pressd: " + ", ".join(f"{k} {res.theta[NAMES.index(k)] / v - 1.0:+.2%}" for k, v in sorted(TRUTH.items()))
          + f"; replay x1 RMS {res.before['rms_x1_m'] * 1e6:.0f} -> {res.after['rms_x1_m'] * 1e6:.2f} um")
    assert res.after["rms_x1_m"] < 0.05 * res.before["rms_x1_m"]


def test_identify_refused_outside_its_window_and_with_a_bad_recipe(stroke_run, tmp_path):
    d = stroke_run["daemon"]
    assert d.request({"cmd": "start", "to_m": 0.17, "speed_mps": 0.02})["ok"]
    wait_for(lambda: d.status()["state"] == "HOLDING" and abs(d.status()["x1_m"] - 0.17) < 1e-3, 30, "the move to 170 mm")
    rep = d.request({"cmd": "identify", "recipe": str(STROKE)})
    assert not rep["ok"] and "window" in rep["error"]
    assert d.status()["state"] == "HOLDING"
    bad = tmp_path / "bad.yaml"
    bad.write_text(STROKE.read_text().replace("window_m: 0.04 ", "window_m: 0.2 "))
    rep = d.request({"cmd": "identify", "recipe": str(bad)})
    assert not rep["ok"] and "identify.window_m" in rep["error"], rep
    rep = d.request({"cmd": "identify", "recipe": "relative.yaml"})
    assert not rep["ok"] and "absolute" in rep["error"]
