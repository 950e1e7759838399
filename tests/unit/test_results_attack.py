"""``pressctl results`` against hostile or damaged databases and output paths (the attack on this wave's
results store): it never changes the database it reads, never writes through a symbolic link or over its
own input, prints strict JSON and escaped text, survives absurd stored values and a closed pipe."""

import json
import os
import sqlite3
import subprocess
import sys

import pytest

from presscontrol.cli import main
from presscontrol.cycle.store import ResultStore, StoreError
from tests.unit.test_results_store import _part


def _db(tmp_path, parts=(), name="results.sqlite"):
    db = tmp_path / name
    with ResultStore(db) as st:
        for p in parts:
            st.add(p)
    return db


def _tables(db):
    c = sqlite3.connect(str(db))
    try:
        return sorted(r[0] for r in c.execute("SELECT name FROM sqlite_master WHERE type = 'table'"))
    finally:
        c.close()


def test_reading_another_applications_database_changes_nothing_and_says_what_it_is(tmp_path, capsys):
    db = tmp_path / "other.sqlite"
    c = sqlite3.connect(str(db))
    c.execute("CREATE TABLE invoices (n INTEGER)")
    c.commit()
    c.close()
    before = db.read_bytes()
    assert main(["results", "--db", str(db)]) == 1
    err = capsys.readouterr().err
    assert "not a presscontrol results database" in err and "invoices" in err
    assert _tables(db) == ["invoices"] and db.read_bytes() == before
    with pytest.raises(StoreError, match="another application"):  # nor does storing a part into it
        ResultStore(db)
    assert _tables(db) == ["invoices"]


@pytest.mark.parametrize("version", ["abc", "2", None])
def test_a_database_of_another_schema_version_exits_1_without_a_traceback(tmp_path, capsys, version):
    db = _db(tmp_path)
    c = sqlite3.connect(str(db))
    c.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (version,))
    c.commit()
    c.close()
    assert main(["results", "--db", str(db)]) == 1
    assert "schema version" in capsys.readouterr().err


def test_a_read_only_database_file_is_read(tmp_path, capsys):
    db = _db(tmp_path, [_part()])
    os.chmod(db, 0o444)
    assert main(["results", "--db", str(db)]) == 0
    assert "1 parts: 1 ok" in capsys.readouterr().out


def test_a_database_locked_by_a_writer_is_reported_not_waited_on_forever(tmp_path, capsys):
    db = _db(tmp_path, [_part()])
    other = sqlite3.connect(str(db), isolation_level=None)
    other.execute("BEGIN EXCLUSIVE")
    try:
        assert main(["results", "--db", str(db)]) == 1
        assert "locked" in capsys.readouterr().err
    finally:
        other.execute("ROLLBACK")
        other.close()


@pytest.mark.parametrize("n", ["0", "-1", "1e9", "100001", "1" * 40])
def test_last_out_of_range_exits_2(tmp_path, n):
    with pytest.raises(SystemExit) as e:
        main(["results", "--db", str(_db(tmp_path)), "--last", n])
    assert e.value.code == 2


def test_absurd_stored_values_are_shown_and_json_stays_strict(tmp_path, capsys):
    p = _part()
    p["values"].update(peak_force_n=1e308, hold_force_mean_n=-1e308, dwell_s=float("inf"), cycle_time_s=float("nan"))
    p["evaluation"][1].update(min="abc", max=float("inf"))
    db = _db(tmp_path, [p, p, dict(_part(), recipe="x\x1b[2J\nY", nok_reason="a\rb", result="nok")])
    c = sqlite3.connect(str(db))
    c.execute("UPDATE parts SET hold_force_min_n = 'not a number', steps = '{broken' WHERE cycle = 1")
    c.execute("UPDATE curves SET x_m = x'0102' WHERE cycle = 2")  # not a whole number of float64
    c.commit()
    c.close()
    assert main(["results", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\r" not in out and "x\\x1b[2J\\nY" in out
    assert len(out.splitlines()) == 1 + 3 + 1 + sum(1 for line in out.splitlines() if "mean" in line)
    assert main(["results", "--db", str(db), "--json", "--plot", str(tmp_path / "fx.png")]) == 0
    j = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert j["parts"][0]["dwell_s"] is None and j["parts"][0]["hold_force_min_n"] is None and j["parts"][0]["steps"] == []


def test_csv_never_writes_through_a_symlink_or_over_its_input(tmp_path, capsys):
    db = _db(tmp_path, [_part()])
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    link = tmp_path / "out.csv"
    link.symlink_to(victim)
    assert main(["results", "--db", str(db), "--csv", str(link)]) == 2
    assert "symbolic link" in capsys.readouterr().err and victim.read_text() == "precious\n"
    before = db.read_bytes()
    assert main(["results", "--db", str(db), "--csv", str(db)]) == 2
    assert main(["results", "--db", str(db), "--plot", str(tmp_path) + "/./results.sqlite"]) == 2
    assert db.read_bytes() == before
    assert main(["results", "--db", str(db), "--csv", "/dev/null"]) == 2
    assert main(["results", "--db", str(db), "--csv", str(tmp_path)]) == 2
    capsys.readouterr()
    old = tmp_path / "r.csv"
    old.write_text("old content\n" * 1000)
    assert main(["results", "--db", str(db), "--csv", str(old)]) == 0
    assert old.read_text().startswith("cycle,") and len(old.read_text().splitlines()) == 2
    assert sorted(f.name for f in tmp_path.iterdir() if f.name.startswith(".")) == []  # no temporary left


def test_a_closed_pipe_is_not_a_traceback(tmp_path):
    db = _db(tmp_path, [_part(n=10)] * 400)
    for extra in ([], ["--json"]):
        proc = subprocess.run(f"{sys.executable} -m presscontrol.cli results --db {db} --last 400 {' '.join(extra)} | head -1",
                              shell=True, capture_output=True, text=True, timeout=120)
        assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_plot_reads_only_the_newest_curves(tmp_path, monkeypatch):
    from presscontrol.commands import results

    monkeypatch.setattr(results, "PLOT_MAX_CURVES", 3)
    db = _db(tmp_path, [_part(n=10)] * 8)
    read = []
    real = ResultStore.curve
    monkeypatch.setattr(ResultStore, "curve", lambda self, c: read.append(c) or real(self, c))
    assert main(["results", "--db", str(db), "--plot", str(tmp_path / "fx.png")]) == 0
    assert read == [6, 7, 8] and (tmp_path / "fx.png").stat().st_size > 1000
