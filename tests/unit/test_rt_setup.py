"""RT set-up: each setting requested, read back and reported plainly, with the OS calls monkeypatched (the
tests never really change the scheduler, lock memory or freeze the GC of the test process)."""

from __future__ import annotations

import errno
import gc

import pytest

from presscontrol.rt import setup
from presscontrol.rt.params import LoopParams


class FakeOS:
    """Scheduler state behind monkeypatched os.sched_* functions."""

    def __init__(self, allow_fifo=True, cpus=(0, 1)):
        self.allow_fifo = allow_fifo
        self.policy = setup.os.SCHED_OTHER
        self.prio = 0
        self.cpus = set(cpus)
        self.online = set(cpus)

    def setscheduler(self, pid, policy, param):
        if not self.allow_fifo:
            raise PermissionError(errno.EPERM, "Operation not permitted")
        self.policy, self.prio = policy, param.sched_priority

    def getscheduler(self, pid):
        return self.policy

    def getparam(self, pid):
        return setup.os.sched_param(self.prio)

    def setaffinity(self, pid, cpus):
        if not set(cpus) <= self.online:
            raise OSError(errno.EINVAL, "Invalid argument")
        self.cpus = set(cpus)

    def getaffinity(self, pid):
        return set(self.cpus)


@pytest.fixture
def fake(monkeypatch, tmp_path):
    f = FakeOS()
    monkeypatch.setattr(setup.os, "sched_setscheduler", f.setscheduler)
    monkeypatch.setattr(setup.os, "sched_getscheduler", f.getscheduler)
    monkeypatch.setattr(setup.os, "sched_getparam", f.getparam)
    monkeypatch.setattr(setup.os, "sched_setaffinity", f.setaffinity)
    monkeypatch.setattr(setup.os, "sched_getaffinity", f.getaffinity)
    state = {"slack": 50000, "locked_kb": 0, "mlock_errno": 0}

    def prctl(option, arg2=0):
        if option == setup.PR_SET_TIMERSLACK:
            state["slack"] = arg2
            return 0, 0
        return state["slack"], 0

    def mlockall(flags):
        assert flags == setup.MCL_CURRENT | setup.MCL_FUTURE
        if state["mlock_errno"]:
            return state["mlock_errno"]
        state["locked_kb"] = 12345
        return 0

    status = tmp_path / "status"

    def vmlck(path=None):
        return state["locked_kb"]

    monkeypatch.setattr(setup, "_prctl", prctl)
    monkeypatch.setattr(setup, "_mlockall", mlockall)
    monkeypatch.setattr(setup, "_munlockall", lambda: 0)
    monkeypatch.setattr(setup, "vmlck_kb", vmlck)
    # gc: record calls instead of freezing the test process
    calls = []
    monkeypatch.setattr(setup.gc, "collect", lambda *a: calls.append("collect") or 0)
    monkeypatch.setattr(setup.gc, "freeze", lambda: calls.append("freeze"))
    enabled = {"on": True}
    monkeypatch.setattr(setup.gc, "disable", lambda: calls.append("disable") or enabled.update(on=False))
    monkeypatch.setattr(setup.gc, "isenabled", lambda: enabled["on"])
    monkeypatch.setattr(setup.gc, "get_freeze_count", lambda: 999)
    f.state, f.gc_calls, f.status = state, calls, status
    return f


def test_everything_takes_effect(fake):
    rep = setup.apply_rt(LoopParams(sched_fifo_priority=70, cpu_affinity=(1,), timer_slack_ns=1))
    for k in setup.RtReport.SETTINGS:
        assert set(rep[k]) >= {"requested", "effective", "ok", "note"}, k
        assert rep[k]["ok"], rep[k]
    assert rep["sched_fifo"]["effective"] == "SCHED_FIFO 70"
    assert rep["cpu_affinity"]["effective"] == [1]
    assert rep["mlockall"]["effective"] == 12345
    assert rep["timer_slack"]["effective"] == 1
    assert fake.gc_calls == ["collect", "freeze", "disable"]
    assert not rep.degraded
    assert "SCHED_FIFO 70 in effect" in rep.lines()
    assert "preempt_rt" in rep["kernel"]
    js = rep.as_json()
    assert js["degraded"] is False


def test_missing_privileges_are_stated_plainly(fake):
    fake.allow_fifo = False
    fake.state["mlock_errno"] = errno.EPERM
    rep = setup.apply_rt(LoopParams(sched_fifo_priority=80, cpu_affinity=(5,)))
    assert rep.degraded
    note = rep["sched_fifo"]["note"]
    assert note.startswith("SCHED_FIFO not in effect: EPERM (needs CAP_SYS_NICE or LimitRTPRIO=")
    assert note.endswith("running degraded")
    assert rep["sched_fifo"]["effective"] == "SCHED_OTHER" and rep["sched_fifo"]["ok"] is False
    assert "EINVAL" in rep["cpu_affinity"]["note"] and rep["cpu_affinity"]["effective"] == [0, 1]
    assert "mlockall not in effect: EPERM" in rep["mlockall"]["note"] and "CAP_IPC_LOCK" in rep["mlockall"]["note"]
    assert any("running degraded" in line for line in rep.lines())


def test_a_request_that_returns_ok_but_does_not_read_back_is_caught(fake, monkeypatch):
    # e.g. a wrapper that swallows the error: the read-back decides
    monkeypatch.setattr(setup.os, "sched_setscheduler", lambda *a: None)
    fake.state["slack"] = 50000
    monkeypatch.setattr(setup, "_prctl", lambda option, arg2=0: (0, 0) if option == setup.PR_SET_TIMERSLACK else (50000, 0))
    rep = setup.apply_rt(LoopParams())
    assert not rep["sched_fifo"]["ok"] and "read back SCHED_OTHER" in rep["sched_fifo"]["note"]
    assert not rep["timer_slack"]["ok"] and "read back 50000" in rep["timer_slack"]["note"]


def test_mlock_success_but_nothing_locked_is_not_ok(fake, monkeypatch):
    monkeypatch.setattr(setup, "_mlockall", lambda flags: 0)  # VmLck stays 0
    rep = setup.apply_rt(LoopParams())
    assert not rep["mlockall"]["ok"] and "VmLck reads 0 kB" in rep["mlockall"]["note"]


def test_no_rt_requests_nothing(fake):
    rep = setup.apply_rt(LoopParams(), enabled=False)
    assert not rep.degraded
    assert fake.policy == setup.os.SCHED_OTHER and fake.gc_calls == []
    assert all(rep[k]["requested"] in (None, False) for k in setup.RtReport.SETTINGS)
    assert rep["sched_fifo"]["note"].startswith("SCHED_FIFO not requested")


def test_kernel_detection(tmp_path):
    flag = tmp_path / "realtime"
    flag.write_text("1\n")
    assert setup.kernel_info(str(flag), "#1 SMP PREEMPT_DYNAMIC")["preempt_rt"] is True
    assert setup.kernel_info(str(tmp_path / "none"), "#1 SMP PREEMPT_RT Thu")["preempt_rt"] is True
    k = setup.kernel_info(str(tmp_path / "none"), "#1 SMP PREEMPT_DYNAMIC")
    assert k["preempt_rt"] is False and k["preemption"] == "PREEMPT_DYNAMIC"
    assert "not PREEMPT_RT" in k["note"]


def test_vmlck_parsing(tmp_path):
    p = tmp_path / "status"
    p.write_text("Name:\tpython\nVmLck:\t   2048 kB\nVmRSS:\t 1 kB\n")
    assert setup.vmlck_kb(str(p)) == 2048
    p.write_text("Name:\tpython\n")
    assert setup.vmlck_kb(str(p)) is None


def test_gc_is_left_alone_by_the_fixture():
    assert gc.isenabled()
