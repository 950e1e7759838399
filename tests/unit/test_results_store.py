"""The per-part results database: schema, a cycle counter that survives restarts, curves round-trip, a
locked database and a full disk (the size quota) reported; pressctl results."""

import json
import sqlite3

import pytest

from presscontrol.cli import main
from presscontrol.cycle.store import ResultStore, StoreError


def _part(result="ok", n=300, peak=5e4):
    xs = [0.12 + 1e-5 * i for i in range(n)]
    return {
        "recipe": "press-50kN", "recipe_version": 3, "result": result, "nok_reason": "" if result == "ok" else "window final-force: never entered",
        "values": {"peak_force_n": peak, "peak_position_m": 0.1225, "contact_position_m": 0.1201, "contact_force_n": 2000.0,
                   "final_position_m": 0.02, "hold_force_mean_n": 49900.0, "hold_force_min_n": 49800.0, "hold_force_max_n": 50000.0,
                   "hold_force_error_max_n": 150.0, "dwell_s": 1.0, "cycle_time_s": 6.9},
        "evaluation": [{"element": "window final-force", "ok": result == "ok", "message": "", "kind": "pass",
                        "box": [0.1215, 0.1235, 4.9e4, 5.1e4]},
                       {"element": "value peak_force_n", "ok": True, "message": "", "value": peak, "min": 4.9e4, "max": 5.1e4}],
        "steps": [{"name": "press", "type": "press", "t_start_s": 2.0, "t_end_s": 3.3}],
        "curve": {"t_s": [1e-3 * i for i in range(n)], "x_m": xs, "force_n": [2e7 * (x - 0.12) for x in xs], "step": [1] * n},
        "curve_truncated": False,
    }


def test_parts_and_curves_round_trip_and_the_counter_survives_a_restart(tmp_path):
    db = tmp_path / "results.sqlite"
    with ResultStore(db) as st:
        assert st.next_cycle() == 1
        assert st.add(_part(), source="sim:x") == 1
        assert st.add(_part("nok", peak=4e4), part_id="S-17") == 2
    with ResultStore(db) as st:  # a restart
        assert st.next_cycle() == 3
        rows = st.parts()
        assert [r["cycle"] for r in rows] == [1, 2] and rows[1]["part_id"] == "S-17" and rows[1]["result"] == "nok"
        assert rows[0]["peak_force_n"] == 5e4 and rows[0]["recipe_version"] == 3 and rows[0]["steps"][0]["name"] == "press"
        c = st.curve(1)
        assert c["x_m"] == _part()["curve"]["x_m"] and c["step"] == [1] * 300 and not c["truncated"]
        st.db.execute("DELETE FROM curves WHERE cycle = 2")
        st.db.execute("DELETE FROM parts WHERE cycle = 2")
        assert st.add(_part()) == 3  # numbers are never reused
        assert [r["cycle"] for r in st.parts(last=1)] == [3]


def test_a_locked_database_is_reported(tmp_path):
    db = tmp_path / "results.sqlite"
    ResultStore(db).close()
    other = sqlite3.connect(str(db), isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    try:
        with pytest.raises(StoreError, match="locked by another process for more than 0.05 s"):
            with ResultStore(db, timeout_s=0.05) as st:
                st.add(_part())
        other.execute("ROLLBACK")
        with ResultStore(db, timeout_s=0.05) as st:  # opened, then locked while adding
            other.execute("BEGIN EXCLUSIVE")
            with pytest.raises(StoreError, match="part not stored: locked"):
                st.add(_part())
    finally:
        other.execute("ROLLBACK")
        other.close()
    with ResultStore(db) as st:
        assert st.add(_part()) == 1  # nothing half-written: the counter did not move


def test_a_full_disk_is_reported(tmp_path):
    db = tmp_path / "results.sqlite"
    with ResultStore(db, max_mb=0.05) as st:
        with pytest.raises(StoreError, match="full"):
            for _ in range(100):
                st.add(_part(n=2000))
        n = st.next_cycle()
        assert len(st.parts()) == n - 1  # every stored part is whole


def test_a_file_that_is_not_a_database_is_reported(tmp_path):
    bad = tmp_path / "results.sqlite"
    bad.write_text("not a database " * 100)
    with pytest.raises(StoreError, match="cannot open: file is not a database"):
        ResultStore(bad)


def test_pressctl_results(tmp_path, capsys):
    db = tmp_path / "results.sqlite"
    with ResultStore(db) as st:
        for i in range(3):
            st.add(_part(peak=5e4 + 100 * i))
        st.add(_part("nok"))
    assert main(["results", "--db", str(db), "--last", "2"]) == 0
    out = capsys.readouterr().out
    assert "2 parts: 1 ok, 1 nok" in out and "window final-force: never entered" in out
    assert main(["results", "--db", str(db), "--json", "--csv", str(tmp_path / "r.csv"), "--plot", str(tmp_path / "fx.png")]) == 0
    j = json.loads(capsys.readouterr().out)
    assert [p["cycle"] for p in j["parts"]] == [1, 2, 3, 4] and j["stats"]["nok"] == 1
    pk = j["stats"]["peak_force_n"]
    vals = [5e4, 5.01e4, 5.02e4, 5e4]
    m = sum(vals) / 4
    sd = (sum((v - m) ** 2 for v in vals) / 3) ** 0.5
    assert pk["std"] == pytest.approx(sd) and pk["cpk"] == pytest.approx(min(5.1e4 - m, m - 4.9e4) / (3 * sd))
    assert "cpk" not in j["stats"]["dwell_s"]  # no limits declared (and no spread)
    assert (tmp_path / "fx.png").stat().st_size > 1000
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert len(lines) == 5 and lines[0].startswith("cycle,wall_time,part_id")
    assert main(["results", "--record-dir", str(tmp_path)]) == 0  # results.sqlite in the record directory


@pytest.mark.parametrize("argv,flag", [
    (["--db", "/nonexistent/results.sqlite"], "--db"),
    (["--record-dir", "/nonexistent"], "--record-dir"),
    (["--plot", "/tmp/x.jpg"], "--plot"),
    (["--csv", "/nonexistent/dir/r.csv"], "--csv"),
])
def test_pressctl_results_bad_input_exits_2(tmp_path, capsys, argv, flag):
    db = tmp_path / "results.sqlite"
    ResultStore(db).close()
    if flag in ("--plot", "--csv"):
        argv = ["--db", str(db)] + argv
    assert main(["results"] + argv) == 2
    assert flag in capsys.readouterr().err


def test_pressctl_results_last_must_be_positive(capsys):
    with pytest.raises(SystemExit) as e:
        main(["results", "--last", "0"])
    assert e.value.code == 2
