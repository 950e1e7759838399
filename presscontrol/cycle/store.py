"""The per-part results database: an embedded SQLite file (stdlib :mod:`sqlite3`) in the record directory.

Schema (version 1; docs/cycle.md is the reference)::

    meta(key TEXT PRIMARY KEY, value TEXT)                    schema_version = '1'
    counter(id INTEGER PRIMARY KEY CHECK (id = 1), next_cycle INTEGER NOT NULL)
    parts(cycle INTEGER PRIMARY KEY, wall_time TEXT, part_id TEXT, source TEXT, recipe TEXT,
          recipe_version INTEGER, result TEXT CHECK (result IN ('ok','nok')), nok_reason TEXT,
          peak_force_n, peak_position_m, contact_position_m, contact_force_n, final_position_m,
          hold_force_mean_n, hold_force_min_n, hold_force_max_n, hold_force_error_max_n, dwell_s,
          cycle_time_s REAL (NULL: not measured), evaluation TEXT (JSON), steps TEXT (JSON))
    curves(cycle INTEGER PRIMARY KEY REFERENCES parts(cycle), n INTEGER, t_s BLOB, x_m BLOB,
           force_n BLOB, step BLOB, truncated INTEGER)
    condition(id INTEGER PRIMARY KEY, wall_time TEXT, t_s REAL, kind TEXT ('interval' | 'cycle'), cycle INTEGER,
              leakage, u_hold_v, d_hat_rest_n, b_hat_nspm, friction_n, rest_s, move_s, leakage_trend,
              friction_trend REAL (NULL: no estimate), warnings TEXT (JSON list of the warnings in force))

The ``condition`` table (pressd's condition monitoring, :mod:`presscontrol.ident.condition`; docs/condition-
monitoring.md) is created when a database is opened for writing; a database without it reads as having no
condition rows (it is not one of the tables that make a file a results database). Learned commissioning values
are kept in ``meta`` (``condition.commissioning.leakage``, ``condition.commissioning.friction_n``).

Curves are little-endian float64 arrays (``step``: int8). The cycle counter is its own row, advanced in the
same transaction as the part is inserted, so it survives restarts and never reuses a number (deleting parts
does not lower it). Every failure to store (a locked database past ``timeout_s``, a full disk or the size
quota ``max_mb``, a read-only or corrupt file) raises :class:`StoreError` with what happened and where:
the caller reports it; the press cycle has already ended safe by then (storing runs after the cycle, never
in the 1 kHz path).
"""

from __future__ import annotations

import json
import math
import sqlite3
import sys
import time
from array import array
from pathlib import Path
from urllib.parse import quote

from presscontrol.errors import PressControlError

SCHEMA_VERSION = 1
DB_NAME = "results.sqlite"
VALUE_COLUMNS = ("peak_force_n", "peak_position_m", "contact_position_m", "contact_force_n", "final_position_m",
                 "hold_force_mean_n", "hold_force_min_n", "hold_force_max_n", "hold_force_error_max_n", "dwell_s",
                 "cycle_time_s")
#: the numbers of a condition row (SI: m^3/(s Pa), V, N, N s/m, N, s, s, m^3/(s Pa), N)
CONDITION_COLUMNS = ("leakage", "u_hold_v", "d_hat_rest_n", "b_hat_nspm", "friction_n", "rest_s", "move_s",
                     "leakage_trend", "friction_trend")
_SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT);
CREATE TABLE IF NOT EXISTS counter (id INTEGER PRIMARY KEY CHECK (id = 1), next_cycle INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS parts (
    cycle INTEGER PRIMARY KEY, wall_time TEXT NOT NULL, part_id TEXT, source TEXT, recipe TEXT NOT NULL,
    recipe_version INTEGER NOT NULL, result TEXT NOT NULL CHECK (result IN ('ok', 'nok')), nok_reason TEXT NOT NULL,
    {", ".join(c + " REAL" for c in VALUE_COLUMNS)}, evaluation TEXT NOT NULL, steps TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS curves (
    cycle INTEGER PRIMARY KEY REFERENCES parts(cycle), n INTEGER NOT NULL, t_s BLOB NOT NULL, x_m BLOB NOT NULL,
    force_n BLOB NOT NULL, step BLOB NOT NULL, truncated INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS condition (
    id INTEGER PRIMARY KEY, wall_time TEXT NOT NULL, t_s REAL, kind TEXT NOT NULL CHECK (kind IN ('interval', 'cycle')),
    cycle INTEGER, {", ".join(c + " REAL" for c in CONDITION_COLUMNS)}, warnings TEXT NOT NULL);
"""
_TABLES = ("meta", "counter", "parts", "curves")
#: the most parts one read returns (``pressctl results --last``)
MAX_READ = 100_000
_TEXT_COLUMNS = ("wall_time", "part_id", "source", "recipe", "nok_reason", "result")


class StoreError(PressControlError):
    """The results could not be stored or read (the message says why and names the file)."""


def _blob(values, code="d"):
    a = array(code, values)
    if sys.byteorder != "little":
        a.byteswap()
    return a.tobytes()


def _unblob(b, code="d"):
    a = array(code)
    a.frombytes(b)
    if sys.byteorder != "little":
        a.byteswap()
    return a.tolist()


class ResultStore:
    """``ResultStore(path)``: open (creating) the database. ``add(part, source, part_id)`` -> cycle number;
    ``parts(last)``, ``curve(cycle)``, ``next_cycle()``. ``timeout_s``: how long to wait for a lock held by
    another process; ``max_mb``: a size quota (None: none), reported like a full disk."""

    def __init__(self, path, timeout_s: float = 2.0, max_mb: float | None = None, readonly: bool = False):
        """``readonly``: open an existing database for reading only (``pressctl results``): nothing is created or
        changed, not even in a file that turns out to be another application's database."""
        self.path = Path(path)
        self.timeout_s = float(timeout_s)
        self.readonly = bool(readonly)
        self.db = None
        try:
            if readonly:
                uri = f"file:{quote(str(self.path.resolve()))}?mode=ro"
                self.db = sqlite3.connect(uri, uri=True, timeout=self.timeout_s, isolation_level=None)
            else:
                self.db = sqlite3.connect(str(self.path), timeout=self.timeout_s, isolation_level=None)
            tables = {r[0] for r in self.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if (tables or readonly) and not set(_TABLES) <= tables:
                what = "an empty database" if not tables else "another application's database (tables " + \
                    ", ".join(sorted(tables)[:8]) + ")"
                self.close()
                raise StoreError(f"results database {self.path}: not a presscontrol results database: {what}; "
                                 f"expected the tables {', '.join(_TABLES)}")
            if not readonly:
                if max_mb is not None:
                    page = self.db.execute("PRAGMA page_size").fetchone()[0]
                    self.db.execute(f"PRAGMA max_page_count = {max(1, int(max_mb * 1e6 / page))}")
                self.db.executescript(_SCHEMA)
                self._tx(lambda: (
                    self.db.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)),
                    self.db.execute("INSERT OR IGNORE INTO counter VALUES (1, 1)")))
            v = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.Error as exc:
            self.close()
            raise StoreError(f"results database {self.path}: cannot open: {self._why(exc)}") from None
        version = v[0] if v else None
        if str(version) != str(SCHEMA_VERSION):
            self.close()
            shown = repr(version)[:40]
            raise StoreError(f"results database {self.path}: schema version {shown}, expected {SCHEMA_VERSION} "
                             "(written by another version of presscontrol, or not by presscontrol)")

    def _tx(self, fn):
        db = self.db
        db.execute("BEGIN IMMEDIATE")
        try:
            out = fn()
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")
        return out

    def close(self):
        if self.db is not None:
            self.db.close()
            self.db = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def next_cycle(self) -> int:
        return int(self.db.execute("SELECT next_cycle FROM counter WHERE id = 1").fetchone()[0])

    def add(self, part: dict, source: str = "", part_id: str | None = None) -> int:
        """Store one part (a :func:`~presscontrol.cycle.result.part_result` dict); returns its cycle number."""
        v = part["values"]
        c = part["curve"]

        def write():
            db = self.db
            n = int(db.execute("SELECT next_cycle FROM counter WHERE id = 1").fetchone()[0])
            db.execute(
                f"INSERT INTO parts (cycle, wall_time, part_id, source, recipe, recipe_version, result, nok_reason, "
                f"{', '.join(VALUE_COLUMNS)}, evaluation, steps) VALUES ({', '.join('?' * (10 + len(VALUE_COLUMNS)))})",
                (n, time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), part_id, source, part["recipe"],
                 int(part["recipe_version"]), part["result"], part["nok_reason"],
                 *[v.get(k) for k in VALUE_COLUMNS], json.dumps(part["evaluation"]), json.dumps(part["steps"])))
            db.execute("INSERT INTO curves VALUES (?, ?, ?, ?, ?, ?, ?)",
                       (n, len(c["x_m"]), _blob(c["t_s"]), _blob(c["x_m"]), _blob(c["force_n"]),
                        _blob(c["step"], "b"), int(bool(part.get("curve_truncated")))))
            db.execute("UPDATE counter SET next_cycle = ? WHERE id = 1", (n + 1,))
            return n

        try:
            return self._tx(write)
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: part not stored: {self._why(exc)}") from None

    def add_condition(self, row: dict) -> int:
        """Store one condition row (:class:`presscontrol.ident.condition.ConditionTracker`'s); returns its id.
        A value that is not a finite number is stored as NULL."""
        def num(v):
            return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None

        cyc = row.get("cycle")
        vals = (time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), num(row.get("t_s")), str(row.get("kind", "interval")),
                int(cyc) if isinstance(cyc, int) else None, *[num(row.get(k)) for k in CONDITION_COLUMNS],
                json.dumps([str(w) for w in row.get("warnings") or []]))
        try:
            return self._tx(lambda: self.db.execute(
                f"INSERT INTO condition (wall_time, t_s, kind, cycle, {', '.join(CONDITION_COLUMNS)}, warnings) "
                f"VALUES ({', '.join('?' * (5 + len(CONDITION_COLUMNS)))})", vals).lastrowid)
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: condition row not stored: {self._why(exc)}") from None

    def condition(self, last: int | None = None) -> list[dict]:
        """The newest ``last`` condition rows (all: None; at most MAX_READ), oldest first; [] for a database
        without the table. Damaged values read as None."""
        n = MAX_READ if last is None else max(0, min(int(last), MAX_READ))
        try:
            if not self.db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'condition'").fetchone():
                return []
            cur = self.db.execute("SELECT * FROM condition ORDER BY id DESC LIMIT ?", (n,))
            names = [d[0] for d in cur.description]
            rows = [dict(zip(names, r)) for r in cur.fetchall()]
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: cannot read ({exc})") from None
        for r in rows:
            for k in CONDITION_COLUMNS + ("t_s",):
                v = r.get(k)
                r[k] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None
            try:
                w = json.loads(r.get("warnings") or "[]")
            except (TypeError, ValueError):
                w = []
            r["warnings"] = [x for x in w if isinstance(x, str)] if isinstance(w, list) else []
        return list(reversed(rows))

    def meta(self, key: str) -> str | None:
        try:
            r = self.db.execute("SELECT value FROM meta WHERE key = ?", (str(key),)).fetchone()
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: cannot read ({exc})") from None
        return None if r is None or not isinstance(r[0], str) else r[0]

    def set_meta(self, key: str, value: str) -> None:
        try:
            self._tx(lambda: self.db.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (str(key), str(value))))
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: {key} not stored: {self._why(exc)}") from None

    def _why(self, exc) -> str:
        msg = str(exc)
        if "locked" in msg or "busy" in msg:
            return f"locked by another process for more than {self.timeout_s:g} s"
        if "full" in msg:
            return "the disk (or the database's size quota) is full"
        return msg

    def parts(self, last: int | None = None) -> list[dict]:
        """The newest ``last`` parts (all: None; at most MAX_READ), oldest first, without curves. A value that
        is not a finite number reads as None, a text that is not text as its repr: a damaged or hand-edited row
        is shown, not a crash."""
        n = MAX_READ if last is None else max(0, min(int(last), MAX_READ))
        try:
            cur = self.db.execute("SELECT * FROM parts ORDER BY cycle DESC LIMIT ?", (n,))
            names = [d[0] for d in cur.description]
            rows = [dict(zip(names, r)) for r in cur.fetchall()]
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: cannot read ({exc})") from None
        missing = [c for c in ("cycle", "recipe_version", *_TEXT_COLUMNS, *VALUE_COLUMNS, "evaluation", "steps")
                   if c not in names]
        if missing:
            raise StoreError(f"results database {self.path}: the parts table has no column {', '.join(missing)}")
        for r in rows:
            for k in VALUE_COLUMNS:
                v = r[k]
                r[k] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None
            for k in _TEXT_COLUMNS:
                if r[k] is not None and not isinstance(r[k], str):
                    r[k] = repr(r[k])[:200]
            for k in ("cycle", "recipe_version"):
                if not isinstance(r[k], int):
                    r[k] = None
            for k in ("evaluation", "steps"):
                try:
                    val = json.loads(r[k]) if isinstance(r[k], (str, bytes)) else None
                except ValueError:
                    val = None
                r[k] = [d for d in val if isinstance(d, dict)] if isinstance(val, list) else []
        return list(reversed(rows))

    def curve(self, cycle: int) -> dict | None:
        """The curve of part ``cycle`` (None: no curve, or one whose arrays are damaged)."""
        try:
            r = self.db.execute("SELECT n, t_s, x_m, force_n, step, truncated FROM curves WHERE cycle = ?", (int(cycle),)).fetchone()
        except sqlite3.Error as exc:
            raise StoreError(f"results database {self.path}: cannot read ({exc})") from None
        if r is None:
            return None
        try:
            c = {"t_s": _unblob(r[1]), "x_m": _unblob(r[2]), "force_n": _unblob(r[3]), "step": _unblob(r[4], "b"),
                 "truncated": bool(r[5])}
        except (TypeError, ValueError):  # not bytes, or not a whole number of values
            return None
        return c


__all__ = ["ResultStore", "StoreError", "DB_NAME", "MAX_READ", "SCHEMA_VERSION", "VALUE_COLUMNS", "CONDITION_COLUMNS"]
