"""journald native entries with PRIORITY (faults err, a dead loop crit), the stderr fallback, and the event
log's rotation by size."""

from __future__ import annotations

import json
import socket

from presscontrol.journal import JournalLogger, entry, parse, priority, serialize
from presscontrol.service.eventlog import EventLog, read_events


def test_priorities():
    assert priority({"level": "error", "event": "fault_latched"}) == 3
    assert priority({"level": "info", "event": "fault_latched"}) == 3
    assert priority({"level": "error", "event": "rt_died"}) == 2
    assert priority({"level": "warning", "event": "bad_request"}) == 4
    assert priority({"level": "info", "event": "command"}) == 6


def test_native_entry_with_fields_and_a_multiline_value(tmp_path):
    path = str(tmp_path / "journal.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    srv.settimeout(5)
    log = JournalLogger(socket_path=path, native=True)
    rec = {"event": "fault_latched", "level": "error", "faults": ["P1_WIRE_BREAK"], "x1_m": 0.1, "note": "a\nb"}
    log.error(json.dumps(rec))
    f = parse(srv.recv(65536))
    assert f["PRIORITY"] == "3" and f["SYSLOG_IDENTIFIER"] == "pressd" and f["PRESSD_EVENT"] == "fault_latched"
    assert json.loads(f["PRESSD_FAULTS"]) == ["P1_WIRE_BREAK"] and f["PRESSD_X1_M"] == "0.1"
    assert f["PRESSD_NOTE"] == "a\nb" and f["MESSAGE"].startswith("fault_latched: ")
    assert json.loads(f["PRESSD_JSON"]) == rec


def test_without_the_journal_the_json_line_goes_to_stderr(tmp_path, capsys):
    log = JournalLogger(native=False)
    log.info(json.dumps({"event": "started", "level": "info"}))
    assert json.loads(capsys.readouterr().err) == {"event": "started", "level": "info"}


def test_journal_gone_falls_back_to_a_syslog_prefix(tmp_path, capsys):
    import sys

    log = JournalLogger(file=sys.stderr, socket_path=str(tmp_path / "nobody.sock"), native=True)
    log.error(json.dumps({"event": "rt_died", "level": "error"}))
    assert capsys.readouterr().err.startswith('<2>{"event": "rt_died"')


def test_serialize_roundtrip():
    f = {"MESSAGE": "x=1", "PRESSD_A": "two\nlines"}
    assert parse(serialize(f)) == f
    assert entry({"event": "e", "level": "info"}, "{}")["PRIORITY"] == "6"


def test_event_log_rotates_by_size(tmp_path):
    log = EventLog(tmp_path, max_bytes=2000, keep=3)
    for i in range(200):
        log.write("command", i=i, pad="x" * 40)
    log.close()
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["events.jsonl", "events.jsonl.1", "events.jsonl.2", "events.jsonl.3"]
    assert all((tmp_path / f).stat().st_size < 2000 + 200 for f in files)
    newest = read_events(tmp_path / "events.jsonl")
    older = read_events(tmp_path / "events.jsonl.1")
    assert newest[-1]["i"] == 199 and older[-1]["i"] == newest[0]["i"] - 1  # contiguous across the rotation
