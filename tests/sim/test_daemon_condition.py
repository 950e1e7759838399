"""Condition monitoring inside pressd (issue 13 item 4) against the in-process simulated press of
config/scenarios/moves.yaml (the nominal press, null leakage 3e-13 per edge, realistic sensors).

The daemon runs with a configuration patch of short intervals (3 s of loop time, a leakage estimate per 0.5 s
at rest, commissioning learned from the first 2 rows, the trend the median of 2). The test moves the ram down
and back (40 mm at 40 mm/s) at every step of a series and lets it hold; ``sim_param null_leakage_factor``
(inprocess only) sets the simulated valve's leakage. What must hold:

* a leakage growing 1 -> 3x raises LEAKAGE_HIGH (a warning, never a fault: the axis keeps holding) before 3x,
  in ``status``, the journal (pressd's structured log), the event log and the metrics;
* a healthy press over the same series raises none;
* the results database holds the interval rows (the leakage estimates near the plant's 3e-13);
* a bad threshold in the configuration is refused naming the key (``pressctl config check`` and pressd).

pressd's press is lock-step and paced (the loop in bus pacing on it): every wait polls with a deadline.
"""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import urllib.request

import pytest

from presscontrol.cli import main
from presscontrol.cycle.store import DB_NAME, ResultStore

import test_daemon as TD
from test_daemon import REPO, enable, wait_for
from test_daemon_cycle import _down
from test_metrics import families, free_port, sample

SCN = REPO / "config" / "scenarios" / "moves.yaml"
LEARN = [1.0, 1.0]
WEARING = LEARN + [1.0, 1.5, 2.0, 2.5, 3.0]
HEALTHY = LEARN + [1.0] * 5
CONDITION = """condition:
  interval_s: 3.0                 # s
  rest_window_s: 0.5              # s
  learn_points: 2                 # rows
  trend_points: 2                 # rows
  leakage_warn_ratio: 2.0         # -
  friction_warn_ratio: 1.5        # -
"""


def _patch(tmp_path, text=CONDITION, name="press.yaml"):
    p = tmp_path / name
    p.write_text(f"patch_of: {REPO / 'config' / 'press.yaml'}\n" + text)
    return p


class ConditionDaemon(TD.Daemon):
    def __init__(self, tmp_path, config, listen):
        real = subprocess.Popen

        def popen(cmd, *a, **kw):  # the fixture's command line plus --metrics
            return real(list(cmd) + ["--metrics", listen], *a, **kw)

        subprocess.Popen = popen
        try:
            super().__init__(tmp_path, config=config, scenario=SCN)
        finally:
            subprocess.Popen = real


def _recover_overrun(d):
    """A LOOP_OVERRUN latched by a stall of the shared VM: reset and enable again (see _move)."""
    st = d.status()
    if st["state"] == "FAULT":
        assert st["faults"] == ["LOOP_OVERRUN"], st["faults"]
        assert d.request({"cmd": "reset"})["ok"]
        enable(d)


def _move(d, x):
    """A move to ``x``; a LOOP_OVERRUN latched meanwhile (the shared VM stalls the loop: load, not the press) is
    reset and the move repeated, as an operator would. The condition tracker counts the faulted windows for
    nothing (busy), so this changes no estimate; any other fault fails the test."""
    for _ in range(5):
        r = d.request({"cmd": "start", "to_m": x, "speed_mps": 0.04})
        if r["ok"]:
            wait_for(lambda: (lambda s: s["state"] == "FAULT" or s["state"] == "HOLDING" and abs(s["x1_m"] - x) < 5e-4)(
                d.status()), 30.0, f"holding at {x * 1e3:g} mm")
            st = d.status()
            if st["state"] == "HOLDING":
                return
        _recover_overrun(d)
    pytest.fail(f"the move to {x} m did not complete in 5 attempts")


def _series(d, factors):
    """Per factor: set the leakage, move down and back, then hold until two more condition rows are in (the
    first may straddle the change). Returns [(factor, status)] after each step."""
    out = []
    for f in factors:
        assert d.request({"cmd": "sim_param", "name": "null_leakage_factor", "value": f})["ok"]
        n0 = d.status()["condition"]["intervals"]
        for x in (0.14, 0.10):
            _move(d, x)
        st = wait_for(lambda n0=n0: (lambda s: s if s["condition"]["intervals"] >= n0 + 2 else None)(d.status()), 60.0,
                      "two condition rows", poll_s=0.1)
        out.append((f, st))
        _recover_overrun(d)
    return out


def _run(tmp_path, factors):
    port = free_port()
    d = ConditionDaemon(tmp_path, _patch(tmp_path), f"127.0.0.1:{port}")
    try:
        d.wait_up()
        enable(d)
        _move(d, 0.10)
        steps = _series(d, factors)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as r:
            fams = families(r.read().decode())
        st = d.status()
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            assert main(["status", "--socket", d.sock_path]) == 0
        wait_for(lambda: st["condition"]["store"]["stored"] >= st["condition"]["intervals"] or
                 d.status()["condition"]["store"]["stored"] >= st["condition"]["intervals"], 10, "the rows stored")
        with ResultStore(d.record / DB_NAME, readonly=True) as db:
            rows = db.condition()
        return {"steps": steps, "status": st, "metrics": fams, "rows": rows, "events": d.events(),
                "journal": d.stderr_text(),
                "status_text": buf.getvalue()}
    finally:
        _down(d)


@pytest.fixture(scope="module")
def wearing(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("wearing"), WEARING)


@pytest.fixture(scope="module")
def healthy(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("healthy"), HEALTHY)


def _journal(text, event):
    out = []
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if rec.get("event") == event:
            out.append(rec)
    return out


def test_growing_leakage_warns_before_3x_in_status_journal_events_and_metrics(wearing):
    first = [f for f, st in wearing["steps"] if "LEAKAGE_HIGH" in [w["name"] for w in st["condition"]["warnings"]]]
    assert first, [(f, st["condition"]["trend"]) for f, st in wearing["steps"]]
    assert first[0] < 3.0
    st = wearing["status"]
    assert [w["name"] for w in st["condition"]["warnings"]] == ["LEAKAGE_HIGH"]
    assert "WARNING    LEAKAGE_HIGH: null leakage" in wearing["status_text"]
    assert st["state"] == "HOLDING" and st["faults"] == []  # a warning, not a fault
    ev = [e for e in wearing["events"] if e.get("event") == "condition_warning"]
    assert ev and ev[0]["name"] == "LEAKAGE_HIGH" and ev[0]["ratio"] > 2.0
    jr = _journal(wearing["journal"], "condition_warning")
    assert jr and jr[0]["name"] == "LEAKAGE_HIGH" and jr[0]["level"] == "warning"
    fams = wearing["metrics"]
    assert sample(fams, "presscontrol_condition_warning", {"warning": "LEAKAGE_HIGH"}) == 1.0
    assert sample(fams, "presscontrol_condition_warning", {"warning": "FRICTION_HIGH"}) == 0.0
    trend = sample(fams, "presscontrol_condition_leakage_trend_cubic_meters_per_second_pascal")
    assert trend > 2.0 * sample(fams, "presscontrol_condition_leakage_commissioning_cubic_meters_per_second_pascal")


def test_healthy_press_raises_no_warning(healthy):
    st = healthy["status"]
    assert st["condition"]["warnings"] == [] and st["faults"] == []
    assert "WARNING" not in healthy["status_text"] and "condition  leakage" in healthy["status_text"]
    assert not [e for e in healthy["events"] if e.get("event") == "condition_warning"]
    assert not _journal(healthy["journal"], "condition_warning")
    assert sample(healthy["metrics"], "presscontrol_condition_warning", {"warning": "LEAKAGE_HIGH"}) == 0.0
    # the trend stays near the commissioning value learned at the start
    c = st["condition"]
    assert c["source"]["leakage"] == "learned"
    assert c["trend"]["leakage"] == pytest.approx(c["commissioning"]["leakage"], rel=0.3)


def test_database_holds_the_trend_rows(healthy, wearing):
    for run in (healthy, wearing):
        rows = run["rows"]
        assert len(rows) >= 2 * len(WEARING) - 1
        assert all(r["kind"] == "interval" and r["t_s"] is not None for r in rows)
        leak = [r["leakage"] for r in rows if r["leakage"] is not None]
        assert len(leak) >= len(rows) - 2
        assert rows[-1]["rest_s"] > 0.5
    # healthy: the estimate is the simulated valve's leakage (3e-13 per edge)
    leak = [r["leakage"] for r in healthy["rows"] if r["leakage"] is not None]
    assert sorted(leak)[len(leak) // 2] == pytest.approx(3e-13, rel=0.2)
    # wearing: the last rows see about 3x and carry the warning
    last = wearing["rows"][-1]
    assert last["leakage"] == pytest.approx(9e-13, rel=0.25) and last["warnings"] == ["LEAKAGE_HIGH"]
    # friction: estimated in the intervals that saw steady strokes both ways, b-hat recorded
    assert any(r["friction_n"] is not None for r in healthy["rows"])


@pytest.mark.parametrize("text,key", [
    ("condition:\n  leakage_warn_ratio: 0.5\n", "condition.leakage_warn_ratio"),
    ("condition:\n  hysteresis: 1.2\n", "condition.hysteresis"),
    ("condition:\n  interval_s: -1\n", "condition.interval_s"),
    ("condition:\n  trend_points: 0\n", "condition.trend_points"),
    ("condition:\n  rest_window_s: 30\n  interval_s: 10\n", "condition.rest_window_s"),
    ("condition:\n  leakage_warn_ratoi: 3\n", "condition.leakage_warn_ratoi"),
])
def test_bad_threshold_config_is_refused_naming_the_key(tmp_path, text, key):
    p = _patch(tmp_path, text)
    r = subprocess.run([sys.executable, "-m", "presscontrol.cli", "config", "check", str(p)], capture_output=True,
                       text=True, cwd=REPO, timeout=60)
    assert r.returncode == 2 and key in r.stderr + r.stdout, (r.stdout, r.stderr)


def test_pressd_refuses_a_bad_threshold_naming_the_key(tmp_path):
    p = _patch(tmp_path, "condition:\n  friction_warn_ratio: 0.9\n")
    d = TD.Daemon(tmp_path, config=p, scenario=SCN)
    try:
        rc = d.proc.wait(timeout=60)
        assert rc == 2
        assert "condition.friction_warn_ratio" in d.stderr_text()
    finally:
        _down(d)
