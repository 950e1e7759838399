"""Real-time set-up of the RT process: request each setting, verify it took, say plainly what did not.

Requested at start (from :class:`~presscontrol.rt.params.LoopParams`), each then read back:

================  ============================================  =========================================
setting           request                                       verification
================  ============================================  =========================================
sched_fifo        ``os.sched_setscheduler(0, SCHED_FIFO, p)``   ``os.sched_getscheduler`` / ``getparam``
cpu_affinity      ``os.sched_setaffinity(0, cpus)``             ``os.sched_getaffinity``
mlockall          ``mlockall(MCL_CURRENT | MCL_FUTURE)``        ``VmLck`` in ``/proc/self/status``
timer_slack       ``prctl(PR_SET_TIMERSLACK, ns)``              ``prctl(PR_GET_TIMERSLACK)``
gc_freeze         ``gc.collect(); gc.freeze(); gc.disable()``   ``gc.isenabled()``, ``gc.get_freeze_count()``
================  ============================================  =========================================

RT priority silently missing is a known field failure, so nothing here raises: :func:`apply_rt` returns an
:class:`RtReport` (a dict: for each setting ``requested``, ``effective``, ``ok``, ``note``) whose
:meth:`RtReport.lines` are plain statements such as "SCHED_FIFO not in effect: EPERM (needs CAP_SYS_NICE or
LimitRTPRIO=); running degraded". The kernel is reported too (PREEMPT_RT from ``/sys/kernel/realtime`` or
``uname -v``, RT throttling, isolated CPUs).

The libc calls go through :func:`_mlockall`, :func:`_munlockall` and :func:`_prctl` so that tests can
replace them (and ``os.sched_*``) with monkeypatch.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import gc
import os
from pathlib import Path

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
PR_GET_TIMERSLACK = 30

PROC_STATUS = "/proc/self/status"
SYS_REALTIME = "/sys/kernel/realtime"
RT_RUNTIME = "/proc/sys/kernel/sched_rt_runtime_us"
ISOLATED = "/sys/devices/system/cpu/isolated"

_libc = None


def _get_libc():
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _libc


def _mlockall(flags: int) -> int:
    """mlockall(2): returns 0 or the errno."""
    libc = _get_libc()
    if libc.mlockall(ctypes.c_int(flags)) != 0:
        return ctypes.get_errno()
    return 0


def _munlockall() -> int:
    libc = _get_libc()
    if libc.munlockall() != 0:
        return ctypes.get_errno()
    return 0


def _prctl(option: int, arg2: int = 0) -> tuple[int, int]:
    """prctl(2) with one argument: (return value, errno)."""
    libc = _get_libc()
    fn = libc.prctl
    fn.restype = ctypes.c_long
    r = fn(ctypes.c_int(option), ctypes.c_ulong(arg2), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0))
    return (int(r), ctypes.get_errno() if r < 0 else 0)


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text()
    except OSError:
        return None


def vmlck_kb(status_path: str = PROC_STATUS) -> int | None:
    """Locked memory of this process [kB] from /proc/self/status (None if unreadable)."""
    text = _read(status_path)
    if text is None:
        return None
    for line in text.splitlines():
        if line.startswith("VmLck:"):
            try:
                return int(line.split()[1])
            except (IndexError, ValueError):
                return None
    return None


def _errname(e: int) -> str:
    return errno.errorcode.get(e, f"errno {e}")


class RtReport(dict):
    """``{setting: {"requested", "effective", "ok", "note"}, "kernel": {...}}``; :meth:`lines` for people."""

    SETTINGS = ("sched_fifo", "cpu_affinity", "mlockall", "timer_slack", "gc_freeze")

    @property
    def degraded(self) -> bool:
        """True if any requested setting is not in effect."""
        return any(not v.get("ok", True) for k, v in self.items() if k in self.SETTINGS)

    def lines(self) -> list[str]:
        out = []
        for k in self.SETTINGS:
            v = self.get(k)
            if v is None:
                continue
            out.append(v["note"])
        kern = self.get("kernel")
        if kern:
            out.append(kern["note"])
        if self.degraded:
            out.append("real-time settings incomplete: running degraded (timing tails will be worse)")
        return out

    def as_json(self) -> dict:
        d = {k: dict(v) for k, v in self.items()}
        d["degraded"] = self.degraded
        return d


def _entry(requested, effective, ok, note):
    return {"requested": requested, "effective": effective, "ok": bool(ok), "note": note}


def kernel_info(sys_realtime: str = SYS_REALTIME, uname_version: str | None = None) -> dict:
    """PREEMPT_RT detection and the scheduler facts that affect a 1 kHz loop."""
    v = uname_version if uname_version is not None else os.uname().version
    flag = (_read(sys_realtime) or "").strip()
    preempt_rt = flag == "1" or "PREEMPT_RT" in v
    model = "PREEMPT_RT" if preempt_rt else next((m for m in ("PREEMPT_DYNAMIC", "PREEMPT", "VOLUNTARY") if m in v), "unknown")
    rt_runtime = (_read(RT_RUNTIME) or "").strip()
    isolated = (_read(ISOLATED) or "").strip()
    note = f"kernel: {'PREEMPT_RT' if preempt_rt else 'not PREEMPT_RT'} ({model}; uname -v: {v.strip()})"
    if rt_runtime and rt_runtime != "-1":
        note += f"; RT throttling sched_rt_runtime_us={rt_runtime}"
    note += f"; isolated CPUs: {isolated or 'none'}"
    return {
        "preempt_rt": preempt_rt,
        "preemption": model,
        "uname_v": v.strip(),
        "sched_rt_runtime_us": int(rt_runtime) if rt_runtime.lstrip("-").isdigit() else None,
        "isolated_cpus": isolated,
        "note": note,
    }


def apply_rt(params, *, enabled: bool = True) -> RtReport:
    """Request and verify every RT setting of ``params`` (a LoopParams). ``enabled=False`` (``--no-rt``)
    requests nothing and reports each setting as not requested."""
    rep = RtReport()
    prio = int(params.sched_fifo_priority) if enabled else 0
    cpus = tuple(params.cpu_affinity) if enabled else ()
    lock = bool(params.mlockall) and enabled
    slack = int(params.timer_slack_ns) if enabled else 0
    freeze = bool(params.gc_freeze) and enabled
    rep["sched_fifo"] = _sched_fifo(prio)
    rep["cpu_affinity"] = _affinity(cpus)
    rep["mlockall"] = _lock(lock)
    rep["timer_slack"] = _slack(slack)
    rep["gc_freeze"] = _gc(freeze)
    rep["kernel"] = kernel_info()
    return rep


def _sched_fifo(prio: int) -> dict:
    def current():
        try:
            pol = os.sched_getscheduler(0)
            pr = os.sched_getparam(0).sched_priority
        except OSError:
            return None, None
        return pol, pr

    if prio <= 0:
        pol, pr = current()
        eff = f"SCHED_FIFO {pr}" if pol == os.SCHED_FIFO else "SCHED_OTHER" if pol == os.SCHED_OTHER else f"policy {pol}"
        return _entry(None, eff, True, f"SCHED_FIFO not requested (policy {eff})")
    why = ""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        e = exc.errno or 0
        why = _errname(e)
        if e == errno.EPERM:
            why += " (needs CAP_SYS_NICE or LimitRTPRIO=; inside a systemd slice with CONFIG_RT_GROUP_SCHED=y it is refused anyway)"
        elif e == errno.EINVAL:
            why += f" (priority {prio} out of range {os.sched_get_priority_min(os.SCHED_FIFO)}-{os.sched_get_priority_max(os.SCHED_FIFO)})"
    pol, pr = current()
    ok = pol == os.SCHED_FIFO and pr == prio
    eff = f"SCHED_FIFO {pr}" if pol == os.SCHED_FIFO else "SCHED_OTHER" if pol == os.SCHED_OTHER else f"policy {pol}"
    if ok:
        note = f"SCHED_FIFO {prio} in effect"
    else:
        if not why:
            why = f"read back {eff} after a successful request"
        note = f"SCHED_FIFO not in effect: {why}; running degraded"
    return _entry(prio, eff, ok, note)


def _affinity(cpus: tuple[int, ...]) -> dict:
    try:
        have = sorted(os.sched_getaffinity(0))
    except OSError:
        have = []
    if not cpus:
        return _entry(None, have, True, f"CPU affinity not requested (CPUs {_cpulist(have)})")
    why = ""
    try:
        os.sched_setaffinity(0, set(cpus))
    except OSError as exc:
        why = _errname(exc.errno or 0)
        if exc.errno == errno.EINVAL:
            why += f" (CPUs {_cpulist(cpus)} not all online; this machine has {os.cpu_count()} CPUs)"
    try:
        eff = sorted(os.sched_getaffinity(0))
    except OSError:
        eff = []
    ok = set(eff) == set(cpus)
    ent_before = have
    if ok:
        note = f"CPU affinity {_cpulist(eff)} in effect"
    else:
        note = f"CPU affinity {_cpulist(cpus)} not in effect: {why or 'read back ' + _cpulist(eff)}; running on {_cpulist(eff)}"
    ent = _entry(list(cpus), eff, ok, note)
    ent["before"] = ent_before
    return ent


def _cpulist(cpus) -> str:
    return ",".join(str(c) for c in cpus) or "none"


def _lock(request: bool) -> dict:
    before = vmlck_kb()
    if not request:
        return _entry(False, before, True, f"mlockall not requested (VmLck {before} kB)")
    e = _mlockall(MCL_CURRENT | MCL_FUTURE)
    after = vmlck_kb()
    ok = e == 0 and after is not None and after > 0
    if ok:
        note = f"mlockall in effect (VmLck {after} kB)"
    else:
        why = _errname(e) if e else f"VmLck reads {after} kB"
        if e in (errno.EPERM, errno.ENOMEM):
            why += " (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity / ulimit -l unlimited)"
        note = f"mlockall not in effect: {why}; page faults may stall the loop"
    return _entry(True, after, ok, note)


def _slack(ns: int) -> dict:
    cur, e = _prctl(PR_GET_TIMERSLACK)
    if ns <= 0:
        return _entry(None, cur if e == 0 else None, True, f"timer slack not requested ({cur} ns)")
    r, e = _prctl(PR_SET_TIMERSLACK, ns)
    eff, e2 = _prctl(PR_GET_TIMERSLACK)
    # SCHED_FIFO/RR tasks have no slack at all: the kernel reads back 0, which is better than asked
    ok = r == 0 and e2 == 0 and 0 <= eff <= ns
    if ok:
        note = f"timer slack {ns} ns in effect" if eff == ns else f"timer slack {eff} ns in effect (a real-time policy has none)"
    else:
        why = _errname(e) if r != 0 else f"read back {eff} ns"
        note = f"timer slack {ns} ns not in effect: {why}"
    return _entry(ns, eff if e2 == 0 else None, ok, note)


def _gc(request: bool) -> dict:
    if not request:
        return _entry(False, {"enabled": gc.isenabled(), "frozen": gc.get_freeze_count()}, True,
                      "gc freeze not requested (collections may stall the loop for milliseconds)")
    gc.collect()
    gc.freeze()
    gc.disable()
    eff = {"enabled": gc.isenabled(), "frozen": gc.get_freeze_count()}
    ok = not eff["enabled"]
    note = (f"gc frozen ({eff['frozen']} objects) and disabled" if ok
            else "gc not disabled: still enabled after gc.disable()")
    return _entry(True, eff, ok, note)


def restore_rt(report: RtReport) -> None:
    """Undo what :func:`apply_rt` changed (tests, a daemon leaving RT mode): SCHED_OTHER, munlockall,
    gc enabled and unfrozen, the CPU affinity of before. The timer slack is left (harmless)."""
    aff = report.get("cpu_affinity", {})
    if aff.get("requested") and aff.get("before"):
        try:
            os.sched_setaffinity(0, set(aff["before"]))
        except OSError:
            pass
    if report.get("sched_fifo", {}).get("ok") and report["sched_fifo"]["requested"]:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
    if report.get("mlockall", {}).get("requested"):
        _munlockall()
    if report.get("gc_freeze", {}).get("requested"):
        gc.unfreeze()
        gc.enable()


__all__ = ["apply_rt", "restore_rt", "RtReport", "kernel_info", "vmlck_kb"]
