"""HIL: three CANopen nodes (CiA 408 valve, CiA 404 transducers, CiA 401 I/O) in another OS process
(``pressctl can simulate``) set up by SDO over a real kernel vcan channel, then the multi-node cycle backend
(presscontrol/devices/backend.py) against them: scan, set-up, enable, permissive drop, node loss.

Here the simulated transducers report constant values; the closed loop over the same nodes with the simulated
press coupled to them (trajectory II, node loss, pressd) is tests/hil/test_canopen_loop_hil.py. Counts and
states are asserted, never times.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
import yaml

from _procs import PRESSCTL, signal_process, stop_gently, wait_until

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]


def hil_config(tmp_path: Path, channel: str) -> Path:
    data = yaml.safe_load((REPO / "config" / "canopen" / "press-3nodes.yaml").read_text())
    data.update(interface="socketcan", channel=channel, sdo_timeout_s=1.0, boot_timeout_s=10.0)
    for n in data["nodes"]:
        n["eds"] = str((REPO / "config" / "canopen" / n["eds"]).resolve())
        n["heartbeat_consumer_s"] = 1.0                      # UML guests stall; loss is still detected
        if n.get("master_heartbeat_timeout_s"):
            n["master_heartbeat_timeout_s"] = 2.0
        for w in n.get("sdo_writes", []):
            if w["index"] == 0x2011:
                w["value"] = 1000
    path = tmp_path / "canopen-hil.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_three_nodes_set_up_by_sdo_then_the_cycle_over_vcan(vcan_channel, start_process, tmp_path):
    from presscontrol.devices import profiles as P
    from presscontrol.devices import setup
    from presscontrol.devices.backend import CanopenIO
    from presscontrol.devices.params import load_canopen_config
    from presscontrol.io.base import Feedback

    cfg_path = hil_config(tmp_path, vcan_channel)
    devices = start_process(PRESSCTL, "can", "simulate", "--config", cfg_path, name="devices")
    wait_until(lambda: "READY" in devices.stdout(), 60, "the simulated nodes to boot", procs=[devices])

    scan = start_process(PRESSCTL, "can", "scan", "--config", cfg_path, "--timeout", "1.0", "--json", name="scan")
    wait_until(lambda: scan.proc.poll() is not None, 60, "pressctl can scan", procs=[])
    assert scan.proc.returncode == 0, scan.describe()
    found = {e["node_id"]: e for e in json.loads(scan.stdout())["nodes"]}
    assert {0x20, 0x30, 0x40} <= set(found) and found[0x20]["product_code"] == 0x0408

    cfg = load_canopen_config(cfg_path)
    net = setup.open_network(cfg)
    try:
        try:
            reports = setup.set_up(net, cfg)
        except setup.DeviceSetupError as exc:
            pytest.fail(f"set-up by SDO failed: {exc}\n{devices.describe()}", pytrace=False)
        assert [r.node_id for r in reports] == [0x20, 0x30, 0x40]
        hb = setup.start(net, cfg)
        hb.stop()
    finally:
        net.disconnect()                                     # canopen (and its Notifier) out before the cycle

    io = CanopenIO(cfg)
    io.open()
    fb = Feedback()
    sent_syncs = 0

    def run(n, u_v=0.0, hold=False):
        nonlocal sent_syncs
        for _ in range(n):
            io.write(u_v, hold)
            sent_syncs += 1
            time.sleep(0.001)
            io.read(0.0, fb)

    def run_until(cond, what, u_v=0.0, hold=False, limit=20000):
        for _ in range(limit):
            run(1, u_v, hold)
            if cond():
                return
        pytest.fail(f"cycle: {what} not reached (fault {io.fault!r})\n{devices.describe()}", pytrace=False)

    try:
        run_until(lambda: fb.valid and io.permissive, "feedback and permissive")
        assert fb.x1_m == pytest.approx(0.1) and fb.p1_pa == pytest.approx(5.0e6)
        sw = lambda: int(io.value("valve_statusword"))  # noqa: E731
        assert P.valve_state_from_statusword(sw()) == P.VALVE_DISABLED
        assert io.enable() == ""
        run_until(lambda: P.valve_state_from_statusword(sw()) == P.VALVE_ACTIVE, "valve Device mode active", 4.0, True)
        run_until(lambda: abs(io.value("valve_spool_v") - 4.0) < 1e-3, "spool at 4 V", 4.0, True)

        signal_process(devices, signal.SIGUSR1)               # enable permissive opens
        run_until(lambda: not io.permissive, "permissive drop seen", 4.0, True)
        run_until(lambda: P.valve_state_from_statusword(sw()) == P.VALVE_DISABLED, "valve Disabled", 4.0, True)
        assert "permissive" in io.enable()
        signal_process(devices, signal.SIGUSR2)
        run_until(lambda: io.permissive, "permissive back")
        assert io.enable() == ""
        run_until(lambda: P.valve_state_from_statusword(sw()) == P.VALVE_ACTIVE, "valve active again", 2.0, True)
        rx_before = io.health.rx_frames
        run(500, 2.0, True)
        assert io.health.rx_frames - rx_before >= 3 * 500 * 0.9 and not io.fault  # 3 TPDOs per SYNC

        syncs_while_running = sent_syncs
        signal_process(devices, signal.SIGSTOP)               # every node goes silent
        run_until(lambda: bool(io.fault), "node loss latched")
        assert " lost: " in io.fault and "consumer time 1 s" in io.fault
        assert "refused" in io.enable()
        signal_process(devices, signal.SIGCONT)
        # while stopped, its socket queue overflowed (the kernel drops what does not fit): once it runs again
        # the latched fault keeps every write safe, and that is what the devices must end up applying
        run(500, 2.0, True)
        assert io.fault
    finally:
        io.close()
    assert stop_gently(devices) == 0, devices.describe()
    summary = json.loads(devices.stdout().strip().splitlines()[-1])
    assert summary["valve"]["spool_raw"] == 0 and summary["io"]["outputs"] == 0   # left safe
    # the transducers answered the SYNCs of the phases before the SIGSTOP (what they received after it depends on
    # how much of the SIGCONT phase's traffic a loaded machine let into their overflowed queue: CI saw 907 in
    # all, where 'more than 1000' had been asserted)
    assert summary["transducers"]["tpdos_sent"] >= 0.9 * syncs_while_running, (summary["transducers"],
                                                                               syncs_while_running)
