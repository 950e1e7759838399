"""The hardened unit's restrictions leave real time and CAN working (systemd/pressd.service).

systemd is not PID 1 on the CI machines, so the unit itself cannot be started here; this applies the same
kernel-level restrictions the unit asks for to the real loop, in the guest where we may raise rlimits:
an empty capability bounding set (CapabilityBoundingSet=, AmbientCapabilities=), no_new_privs
(NoNewPrivileges=yes), MDWE (MemoryDenyWriteExecute=yes: systemd 252 uses a seccomp filter to the same
effect, the kernel's PR_SET_MDWE refuses the same W+X mappings) and the unit's LimitRTPRIO=90 and
LimitMEMLOCK=infinity. Under them ``pressctl latency`` must get SCHED_FIFO and mlockall, and an AF_CAN socket
must send and receive on the channel, and ``ip -json link show`` (AF_NETLINK, the link check) must work. With
LimitRTPRIO=0 SCHED_FIFO must be refused: the capabilities are really gone.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.hil

PRELUDE = textwrap.dedent("""
    import ctypes, json, sys
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(65, 1, 0, 0, 0) != 0:   # PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN
        sys.exit(f"PR_SET_MDWE failed: errno {ctypes.get_errno()}")
    st = {l.split(':')[0]: l.split(':')[1].strip() for l in open('/proc/self/status') if ':' in l}
    print(json.dumps({k: st.get(k) for k in ('CapEff', 'CapPrm', 'CapBnd', 'NoNewPrivs')}), file=sys.stderr)
    assert int(st['CapEff'], 16) == 0 and int(st['CapBnd'], 16) == 0 and st['NoNewPrivs'] == '1', st
""")


def _restricted(rtprio: int, script: str, *args: str) -> subprocess.CompletedProcess:
    for tool in ("prlimit", "setpriv"):
        assert shutil.which(tool), f"{tool} (util-linux) is needed for this test"
    cmd = ["prlimit", f"--rtprio={rtprio}:{rtprio}", "--memlock=unlimited:unlimited",
           "setpriv", "--bounding-set=-all", "--inh-caps=-all", "--ambient-caps=-all", "--no-new-privs", "--",
           sys.executable, "-c", PRELUDE + script, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


LATENCY = textwrap.dedent("""
    sys.argv = ['pressctl'] + sys.argv[1:]
    from presscontrol.cli import main
    sys.exit(main())
""")


def test_sched_fifo_and_mlockall_with_no_capabilities_and_mdwe():
    r = _restricted(90, LATENCY, "latency", "--seconds", "1", "--json",
                    "--max-compute-p99-us", "1e9", "--max-lateness-p50-us", "1e9")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    rt = json.loads(r.stdout)["rt"]
    print("restricted:", r.stderr.strip().splitlines()[0])
    print("sched_fifo:", rt["sched_fifo"]["note"], "| mlockall:", rt["mlockall"]["note"])
    assert rt["sched_fifo"]["ok"] and "FIFO" in str(rt["sched_fifo"]["effective"]), rt["sched_fifo"]
    assert rt["mlockall"]["ok"] and rt["mlockall"]["effective"] > 0, rt["mlockall"]


def test_without_limit_rtprio_sched_fifo_is_refused():
    """The negative control: the capabilities really are gone, so only LimitRTPRIO= grants SCHED_FIFO."""
    r = _restricted(0, LATENCY, "latency", "--seconds", "0.2", "--json",
                    "--max-compute-p99-us", "1e9", "--max-lateness-p50-us", "1e9")
    out = json.loads(r.stdout)
    print("sched_fifo with LimitRTPRIO=0:", out["rt"]["sched_fifo"]["note"])
    assert not out["rt"]["sched_fifo"]["ok"]


def test_af_can_and_netlink_with_no_capabilities(vcan_channel):
    script = textwrap.dedent("""
        import socket, struct, subprocess
        ch = sys.argv[1]
        a = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); a.bind((ch,))
        b = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); b.bind((ch,)); b.settimeout(5)
        a.send(struct.pack('=IB3x8s', 0x181, 8, bytes(range(8))))
        cid, dlc, data = struct.unpack('=IB3x8s', b.recv(16))
        assert (cid, dlc, data) == (0x181, 8, bytes(range(8))), (cid, dlc, data)
        link = json.loads(subprocess.run(['ip', '-details', '-json', 'link', 'show', ch], capture_output=True,
                                         text=True, check=True).stdout)
        print(json.dumps({'frame': hex(cid), 'link': link[0]['ifname'], 'kind': link[0]['linkinfo']['info_kind']}))
    """)
    r = _restricted(90, script, vcan_channel)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    got = json.loads(r.stdout)
    print("AF_CAN + AF_NETLINK without capabilities:", got)
    assert got["link"] == vcan_channel and got["kind"] == "vcan"
