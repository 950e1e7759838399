"""pressd under a journal stream (JOURNAL_STREAM = its stderr): native entries with PRIORITY, so
``journalctl -p err`` shows the faults; jog renewals are counted, not logged one by one."""

from __future__ import annotations

import json
import os
import socket
import threading

from presscontrol.journal import parse

import test_daemon as TD  # noqa: E402 - tests/sim on sys.path


def test_faults_at_err_and_jog_renewals_not_logged_one_by_one(tmp_path):
    jpath = str(tmp_path / "j.sock")
    journal = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    journal.bind(jpath)
    journal.settimeout(0.1)
    err = tmp_path / "pressd.stderr"
    err.write_bytes(b"")
    st = os.stat(err)
    d = TD.Daemon(tmp_path, extra_env={"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}",
                                       "PRESSCONTROL_JOURNAL_SOCKET": jpath})
    entries = []
    done = threading.Event()

    def reader():  # journald drains its socket at once; so does this
        while not done.is_set():
            try:
                entries.append(parse(journal.recv(1 << 20)))
            except (TimeoutError, socket.timeout):
                pass

    def drain():
        return list(entries)

    t = threading.Thread(target=reader, daemon=True)
    t.start()

    try:
        d.wait_up()
        TD.enable(d)
        r = TD.pressctl("jog", "--velocity", "-2", "--seconds", "1.5", "--lease", "0.1", "--socket", d.sock_path)
        assert r.returncode == 0, r.stderr
        rep = d.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": True})
        assert rep["ok"], (rep, d.stderr_text(), [e.get("MESSAGE") for e in drain()])
        d.wait_state("FAULT")
        TD.wait_for(lambda: any(e.get("PRESSD_EVENT") == "fault_latched" for e in drain()), 10, "fault_latched entry")
    finally:
        d.kill()
        done.set()
        t.join(5)
    assert entries and all(e["SYSLOG_IDENTIFIER"] == "pressd" for e in entries)
    assert not err.read_text().strip(), "with the journal reachable nothing goes to stderr"
    errs = [e for e in entries if int(e["PRIORITY"]) <= 3]
    assert [e["PRESSD_EVENT"] for e in errs] == ["fault_latched"], [(e["PRESSD_EVENT"], e["PRIORITY"]) for e in errs]
    assert "P1" in errs[0]["PRESSD_FAULTS"] or "TRANSDUCER" in errs[0]["PRESSD_FAULTS"], errs[0]
    cmds = [json.loads(e["PRESSD_JSON"]) for e in entries if e["PRESSD_EVENT"] == "command"]
    jogs = [c for c in cmds if c["cmd"] == "jog"]
    ends = [c for c in cmds if c["cmd"] == "jog_end"]
    assert len(jogs) == 1 and len(ends) == 1, [c["cmd"] for c in cmds]
    assert ends[0]["jog_renewals"] >= 8  # 1.5 s at one renewal every lease/3 = 33 ms, on a noisy VM
    ev = [e for e in d.events() if e["event"] == "command" and e["cmd"] in ("jog", "jog_end")]
    assert [e["cmd"] for e in ev] == ["jog", "jog_end"] and ev[1]["jog_renewals"] == ends[0]["jog_renewals"]
