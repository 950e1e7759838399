"""The event log on a full disk: no record lost while the backlog holds, written in order once the disk has
room again, fault records kept longest, and the failure reported (issue 9: fault_latched dropped silently)."""

import errno
import json
import os

from presscontrol.service import eventlog
from presscontrol.service.eventlog import EventLog


class _Disk:
    """os.write with a switchable ENOSPC, and an optional short write of the next call."""

    def __init__(self, monkeypatch):
        self.full = False
        self.short = None
        self.real = os.write
        monkeypatch.setattr(eventlog.os, "write", self.write)

    def write(self, fd, data):
        if self.full:
            raise OSError(errno.ENOSPC, "No space left on device")
        if self.short is not None:
            n, self.short = self.short, None
            return self.real(fd, data[:n])
        return self.real(fd, data)


def _events(path):
    return [json.loads(line)["event"] for line in path.read_text().splitlines()]


def test_records_written_while_the_disk_is_full_are_kept_and_written_in_order(tmp_path, monkeypatch):
    disk = _Disk(monkeypatch)
    log = EventLog(tmp_path)
    log.write("start")
    disk.full = True
    log.write("command")
    log.write("fault_latched", faults=["P1_TRANSDUCER"])
    assert log.failures >= 2 and "No space" in log.last_error and len(log.backlog) == 2
    assert log.retry() == 2                       # still full: nothing lost, nothing written
    disk.full = False
    assert log.retry() == 0
    log.write("faults_cleared")
    assert _events(tmp_path / "events.jsonl") == ["start", "command", "fault_latched", "faults_cleared"]


def test_a_short_write_is_completed_not_torn(tmp_path, monkeypatch):
    disk = _Disk(monkeypatch)
    log = EventLog(tmp_path)
    disk.short = 10
    log.write("fault_latched", faults=["OVER_FORCE"])
    assert len(log.backlog) == 1 and log.failures == 1
    log.retry()
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["faults"] == ["OVER_FORCE"]


def test_a_long_outage_drops_ordinary_records_before_fault_records(tmp_path, monkeypatch):
    disk = _Disk(monkeypatch)
    log = EventLog(tmp_path, backlog_max=5)
    disk.full = True
    log.write("command")
    log.write("fault_latched", n=1)
    for i in range(10):
        log.write("command", i=i)
    log.write("fault_latched", n=2)
    assert len(log.backlog) == 5 and log.dropped == 8
    disk.full = False
    log.retry()
    got = _events(tmp_path / "events.jsonl")
    assert got.count("fault_latched") == 2 and len(got) == 5
