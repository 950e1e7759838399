"""presscontrol.ident.condition.ConditionTracker on synthetic ring rows, and the condition table of the results
database: rest windows give the leakage the rows were made with, busy or faulted chunks count for nothing, a
trend above the ratio warns (and clears below ratio - hysteresis), learned commissioning values, and the rows
stored and read back (an older database without the table reads as none)."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_press_config
from presscontrol.cycle.store import ResultStore
from presscontrol.hydraulics import HydraulicModel
from presscontrol.ident.condition import ConditionParams, ConditionTracker
from presscontrol.sim.plant import Plant

ROOT = Path(__file__).resolve().parents[2]
COLS = ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "v1d_mps", "a1d_mps2", "x2_est_mps", "d_hat_n", "b_hat_nspm",
        "enabled", "fault_bits")
RATE = 1000.0


class View:
    """The part of RingView the tracker uses: count, index, snapshot(last)."""

    def __init__(self):
        self.index = {c: i for i, c in enumerate(COLS)}
        self.rows = np.zeros((0, len(COLS)))

    @property
    def count(self):
        return self.rows.shape[0]

    def snapshot(self, last):
        n = self.rows.shape[0]
        return n - min(last, n), self.rows[n - min(last, n):]

    def add(self, rows):
        self.rows = np.vstack([self.rows, rows])


def _primed(tr, view, cfg):
    """A tracker starts at the ring's newest row (a new ring): one row before the test's rows."""
    view.add(_rest_rows(cfg, -1e-3, 1e-3, 3e-13))
    assert tr.tick(view, busy=False) == []


@pytest.fixture(scope="module")
def cfg():
    return load_press_config(ROOT / "config" / "press.yaml")


def _rest_rows(cfg, t0, seconds, leakage, enabled=1.0, faults=0.0):
    """Rows of the ram held still at 100 mm by the command that balances ``leakage`` (the plant's rest state)."""
    import dataclasses

    from presscontrol.config import load_scenario

    loaded = load_scenario(ROOT / "config" / "scenarios" / "moves.yaml")
    scn = loaded.scenario
    plant = dataclasses.replace(scn.plant, valve=dataclasses.replace(scn.plant.valve, null_leakage=leakage, overlap_v=0.0))
    p = Plant.from_scenario(dataclasses.replace(loaded, scenario=dataclasses.replace(scn, plant=plant)), dt_s=1e-3)
    p1, p2, u = p.rest_state(0.10)
    n = int(seconds * RATE)
    out = np.zeros((n, len(COLS)))
    out[:, 0] = t0 + np.arange(n) / RATE
    out[:, 1] = 0.10
    out[:, 2] = p1
    out[:, 3] = p2
    out[:, 4] = u
    out[:, 10] = enabled
    out[:, 11] = faults
    return out


def test_rest_rows_give_the_leakage_and_a_warning_above_the_ratio(cfg):
    params = ConditionParams(interval_s=2.0, rest_window_s=0.5, commissioning_leakage=3e-13, trend_points=1)
    tr = ConditionTracker(params, cfg.press, RATE)
    view = View()
    _primed(tr, view, cfg)
    rows = []
    for k, leak in enumerate((3e-13, 3e-13, 7e-13, 7e-13, 3e-13, 3e-13)):
        view.add(_rest_rows(cfg, 2.0 * k, 2.0, leak))
        rows += tr.tick(view, busy=False)
    assert len(rows) >= 4
    assert rows[0]["leakage"] == pytest.approx(3e-13, rel=0.05)
    raised = [(i, w["name"]) for i, r in enumerate(rows) for w in r["warnings_raised"]]
    assert raised and raised[0][1] == "LEAKAGE_HIGH"
    assert rows[raised[0][0]]["leakage"] == pytest.approx(7e-13, rel=0.05)
    cleared = [i for i, r in enumerate(rows) if r["warnings_cleared"] == ["LEAKAGE_HIGH"]]
    assert cleared and cleared[0] > raised[0][0] and rows[-1]["warnings"] == []
    assert rows[cleared[0]]["leakage"] == pytest.approx(3e-13, rel=0.05)


def test_busy_and_faulted_chunks_count_for_nothing(cfg):
    params = ConditionParams(interval_s=2.0, rest_window_s=0.5, commissioning_leakage=3e-13, trend_points=1)
    tr = ConditionTracker(params, cfg.press, RATE)
    view = View()
    _primed(tr, view, cfg)
    view.add(_rest_rows(cfg, 0.0, 2.1, 9e-13, faults=1.0))
    rows = tr.tick(view, busy=False)
    view.add(_rest_rows(cfg, 2.1, 2.1, 9e-13))
    rows += tr.tick(view, busy=True)
    assert rows and all(math.isnan(r["leakage"]) and r["warnings"] == [] for r in rows)
    assert rows[0]["busy_s"] > 1.5


def test_commissioning_learned_from_the_first_rows(cfg):
    params = ConditionParams(interval_s=1.0, rest_window_s=0.5, learn_points=2, trend_points=1)
    tr = ConditionTracker(params, cfg.press, RATE)
    assert tr.source["leakage"] == "learning"
    view = View()
    _primed(tr, view, cfg)
    rows = []
    for k in range(4):
        view.add(_rest_rows(cfg, float(k), 1.0, 4e-13))
        rows += tr.tick(view, busy=False)
    assert tr.source["leakage"] == "learned" and tr.commissioning["leakage"] == pytest.approx(4e-13, rel=0.05)
    assert any(r["learned"] for r in rows) and not any(r["warnings"] for r in rows)
    again = ConditionTracker(params, cfg.press, RATE, commissioning={"leakage": 4e-13})
    assert again.source["leakage"] == "learned" and again.commissioning["leakage"] == 4e-13


def test_missing_columns_are_reported_not_fatal(cfg):
    tr = ConditionTracker(ConditionParams(), cfg.press, RATE)
    view = View()
    view.index = {"t_s": 0}
    assert tr.tick(view, busy=False) == []
    assert "d_hat_n" in tr.status()["missing_columns"]


def test_condition_rows_stored_and_read_back(tmp_path):
    path = tmp_path / "results.sqlite"
    with ResultStore(path) as db:
        db.add_condition({"kind": "interval", "t_s": 3.0, "leakage": 3e-13, "friction_n": math.nan, "warnings": []})
        db.add_condition({"kind": "cycle", "cycle": 1, "t_s": 9.0, "leakage": 7e-13, "warnings": ["LEAKAGE_HIGH"]})
        db.set_meta("condition.commissioning.leakage", repr(3e-13))
    with ResultStore(path, readonly=True) as db:
        rows = db.condition()
        assert [r["kind"] for r in rows] == ["interval", "cycle"]
        assert rows[0]["leakage"] == 3e-13 and rows[0]["friction_n"] is None
        assert rows[1]["cycle"] == 1 and rows[1]["warnings"] == ["LEAKAGE_HIGH"]
        assert float(db.meta("condition.commissioning.leakage")) == 3e-13
        assert db.condition(last=1)[0]["kind"] == "cycle"


def test_a_database_without_the_condition_table_reads_as_none(tmp_path):
    path = tmp_path / "results.sqlite"
    with ResultStore(path):
        pass
    con = sqlite3.connect(path)
    con.execute("DROP TABLE condition")
    con.commit()
    con.close()
    with ResultStore(path, readonly=True) as db:
        assert db.condition() == []


def test_model_is_the_press(cfg):
    tr = ConditionTracker(ConditionParams(), cfg.press, RATE)
    assert tr.model.kqv == HydraulicModel(cfg.press).kqv


@pytest.mark.parametrize("key,value", [("commissioning_leakage", 1e-300), ("commissioning_friction_n", 1e-300),
                                       ("commissioning_leakage", 1e-17), ("commissioning_friction_n", 0.5)])
def test_a_commissioning_value_near_zero_is_refused_naming_the_key(tmp_path, capsys, key, value):
    # a divisor of every trend: 1e-300 passed the declared [0, ...] range and kept its warning raised for ever
    from presscontrol.cli import main

    root = Path(__file__).resolve().parents[2]
    p = tmp_path / "p.yaml"
    p.write_text(f"patch_of: {root / 'config' / 'press.yaml'}\ncondition:\n  {key}: {value!r}\n")
    assert main(["config", "check", str(p)]) == 2
    err = capsys.readouterr()
    assert f"condition.{key}" in err.out + err.err and "learned" in err.out + err.err


def test_commissioning_values_zero_or_physical_are_accepted():
    assert ConditionParams(commissioning_leakage=0.0, commissioning_friction_n=0.0).check() == []
    assert ConditionParams(commissioning_leakage=3e-13, commissioning_friction_n=400.0).check() == []


def test_a_learned_commissioning_value_near_zero_is_floored(cfg):
    # the database's meta (or the first estimates) saying 1e-300: without the floor every later trend was
    # ~1e287 x the commissioning value, the warning raised for ever
    from presscontrol.ident.condition import COMMISSIONING_FRICTION_MIN_N, COMMISSIONING_LEAKAGE_MIN

    tr = ConditionTracker(ConditionParams(), cfg.press, RATE, commissioning={"leakage": 1e-300, "friction_n": 1e-300})
    assert tr.commissioning == {"leakage": COMMISSIONING_LEAKAGE_MIN, "friction_n": COMMISSIONING_FRICTION_MIN_N}
    params = ConditionParams(interval_s=1.0, rest_window_s=0.5, learn_points=1, trend_points=1)
    tr = ConditionTracker(params, cfg.press, RATE)
    tr.add({"leakage": 1e-30, "friction_n": math.nan})
    assert tr.commissioning["leakage"] == COMMISSIONING_LEAKAGE_MIN


def test_an_identify_record_from_the_loops_first_row_is_not_truncated():
    """A stroke started less than IDENT_PRE_S after the loop's start (a fast daemon test) has no rows before the
    loop to lose: its record starts at the loop's first row (t 0, or one period in bus pacing) and is whole. A
    record that starts later than the stroke's start minus IDENT_PRE_S is truncated (the ring wrapped)."""
    from presscontrol.service.supervisor import ident_record_truncated

    assert not ident_record_truncated(0.0, 0.16 - 0.2, 1000.0)     # timer pacing's first row at 0
    assert not ident_record_truncated(0.001, 0.16 - 0.2, 1000.0)   # bus pacing's first row at one period
    assert not ident_record_truncated(4.8, 5.0 - 0.2, 1000.0)
    assert ident_record_truncated(4.9, 5.0 - 0.2, 1000.0)          # rows the ring no longer had
    assert ident_record_truncated(None, 5.0 - 0.2, 1000.0)
