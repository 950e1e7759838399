"""HIL: the closed loop over three CANopen nodes on a real kernel vcan channel, controller and simulated press
as two OS processes.

``pressctl can simulate --scenario`` runs the CiA 408 valve, CiA 404 transducer and CiA 401 I/O nodes with the
scenario's simulated press behind them (one plant sample per SYNC: lock-step, so machine stalls do not change
the physics); ``pressctl run --backend canopen`` (the press configuration's ``devices.canopen``) sets them up by
SDO from their EDS files, starts them and runs the RT loop in bus pacing on the transducers' TPDO. Asserted:

* trajectory II: max|e| and RMS e (measured x1 - x1d from the scenario's ``metric_start_s``) within 1.5x of
  ``pressctl run --backend inprocess --clock fake`` of the same scenario and controller (the in-process run);
* no frame lost: every closed-loop cycle had a fresh sample and each exactly one new displacement sample
  (t_s advances by one period per cycle), no bus timeout, no fault; the press took one sample per SYNC sent;
* per-node health recorded (``co_<node>_*``) and reported; a node lost at run time (``--lose-node``) latches
  a fault naming it, and the valve ends Disabled with the spool at null and the holding valve closed.

Timing is never asserted (the VM and the UML guest stall 5-100 ms); the figures are printed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from _procs import CONFIG, PRESSCTL, last_json_object, load_cycles, scenario, stop_gently
from test_canopen_hil import hil_config

pytestmark = pytest.mark.hil

SCENARIO = "paper-II.yaml"
RATIO_MAX = 1.5
RUN_TIMEOUT_S = 400.0


def press_config(tmp_path: Path, canopen: Path) -> Path:
    """config/press.yaml in bus pacing (bus_timeout_s 0.5 s: lock-step across stalls) on these nodes.

    ``loop.overrun_fault_slots: 0`` (overruns counted, LOOP_OVERRUN never latched): that fault protects a real
    press that keeps moving under the held command while the loop stalls; this press waits for the next SYNC,
    and the UML guest stalls for more than 100 slots now and then (measured: LOOP_OVERRUN at t = 1.2 s in one
    of three runs of trajectory II). Every other fault stays armed."""
    doc = yaml.safe_load(CONFIG.read_text())
    doc["frame_map"] = str((CONFIG.parent / doc["frame_map"]).resolve())
    doc["loop"].update(pacing="bus", bus_timeout_s=0.5, overrun_fault_slots=0)
    doc["devices"] = {"canopen": str(canopen)}
    path = tmp_path / "press-canopen.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def start_devices(start_process, cfg: Path, *extra):
    dev = start_process(PRESSCTL, "can", "simulate", "--config", cfg, "--scenario", scenario(SCENARIO), *extra, name="devices")
    dev.wait_for_output("READY", timeout=60)
    return dev


def run_json(proc, what):
    rc = proc.wait(timeout=RUN_TIMEOUT_S)
    summary = last_json_object(proc.stdout())
    assert summary is not None, f"{what} printed no JSON summary:\n{proc.describe()}"
    return rc, summary


def early_cycles(path: Path, n: int = 12) -> str:
    """The first cycles of a per-cycle file, the columns that tell why a loop never armed."""
    try:
        c = load_cycles(path)
    except Exception as exc:  # noqa: BLE001 - a diagnostic only
        return f"(no per-cycle file: {exc})"
    keys = [k for k in ("t_s", "x1_m", "p1_pa", "p2_pa", "fb_fresh", "active_bits", "fault_bits", "bus_timeouts",
                        "io_rx_frames", "io_tx_frames", "io_decode_errors", "io_permissive", "io_device_state",
                        "co_valve_nmt", "co_transducers_nmt", "co_io_nmt") if k in c]
    return "\n".join(" ".join(f"{k}={c[k][i]:.6g}" for k in keys) for i in range(min(n, len(c["t_s"]))))


def devices_summary(dev) -> dict:
    assert stop_gently(dev) == 0, dev.describe()
    return json.loads(dev.stdout().strip().splitlines()[-1])


def test_trajectory_II_over_three_canopen_nodes_tracks_like_in_process_and_loses_no_frame(vcan_channel, start_process, tmp_path):
    ref = start_process(PRESSCTL, "run", "--config", CONFIG, "--backend", "inprocess", "--clock", "fake", "--no-rt",
                        "--scenario", scenario(SCENARIO), "--out", tmp_path / "inprocess.csv", "--json", name="inprocess")
    rc, offline = run_json(ref, "the in-process run")
    assert rc == 0 and offline["max_abs_error_m"], ref.describe()

    co = hil_config(tmp_path, vcan_channel)
    dev = start_devices(start_process, co)
    out = tmp_path / "canopen.csv"
    ctl = start_process(PRESSCTL, "run", "--config", press_config(tmp_path, co), "--backend", "canopen",
                        "--scenario", scenario(SCENARIO), "--no-rt", "--out", out, "--json", name="run-canopen")
    rc, hil = run_json(ctl, "pressctl run --backend canopen")
    sim = devices_summary(dev)
    assert hil["max_abs_error_m"] is not None, f"{hil}\n{ctl.describe()}\n{dev.describe()}\n{early_cycles(out)}"
    ratio_max = hil["max_abs_error_m"] / offline["max_abs_error_m"]
    ratio_rms = hil["rms_error_m"] / offline["rms_error_m"]
    print(f"trajectory II over 3 CANopen nodes on vcan: max|e| {hil['max_abs_error_m'] * 1e6:.2f} um "
          f"(in-process {offline['max_abs_error_m'] * 1e6:.2f} um, {ratio_max:.2f}x), RMS {hil['rms_error_m'] * 1e6:.2f} um "
          f"(in-process {offline['rms_error_m'] * 1e6:.2f} um, {ratio_rms:.2f}x); {hil['cycles']} cycles, "
          f"lateness p50 {hil['lateness_us']['p50']:.0f} us, overruns {hil['overruns']}, bus timeouts {hil['bus_timeouts']}; "
          f"plant steps {sim['plant']['steps']}")
    assert rc == 0, f"{ctl.describe()}\n{early_cycles(out)}"
    assert hil["faults"] == [] and hil["device_fault"] == "", hil
    assert ratio_max <= RATIO_MAX and ratio_rms <= RATIO_MAX

    c = load_cycles(out)
    en = c["enabled"] > 0
    assert np.all(c["fb_fresh"][en] == 1.0), "a closed-loop cycle without a fresh sample"
    assert np.ptp(c["bus_timeouts"][en]) == 0.0, "a bus timeout in closed loop (start-up waits one SYNC period at a time)"
    dt = np.diff(c["t_s"][en])
    assert np.allclose(dt, 1e-3, atol=1e-9), f"cycles with other than one new sample: {np.unique(np.round(dt, 6))}"
    # one plant sample per SYNC sent: the loop's cycles plus the safe outputs written at its end
    assert 0 <= sim["plant"]["steps"] - hil["cycles"] <= 3, (sim["plant"], hil["cycles"])
    assert sim["transducers"]["syncs"] == sim["valve"]["syncs"] == sim["io"]["syncs"]
    assert all(n["nmt_state"] == "OPERATIONAL" and not n["lost"] for n in hil["nodes"]), hil["nodes"]
    assert c["co_valve_nmt"][en].min() == 5.0 and c["co_io_lost"].max() == 0.0
    assert sim["valve"]["spool_raw"] == 0 and sim["io"]["outputs"] == 0      # left safe at the end


def test_a_node_lost_at_run_time_over_vcan_latches_a_fault_naming_it(vcan_channel, start_process, tmp_path):
    co = hil_config(tmp_path, vcan_channel)
    dev = start_devices(start_process, co, "--lose-node", "io", "--lose-at-s", "2.0")
    ctl = start_process(PRESSCTL, "run", "--config", press_config(tmp_path, co), "--backend", "canopen",
                        "--scenario", scenario(SCENARIO), "--no-rt", "--out", tmp_path / "lost.csv", "--json", name="run-lost")
    rc, hil = run_json(ctl, "pressctl run --backend canopen")
    sim = devices_summary(dev)
    print(f"node io pulled at plant time 2.0 s: faults {hil['faults']} at t = {hil['first_fault_t_s']:.3f} s; "
          f"{hil['device_fault']}; {hil['cycles']} cycles, bus timeouts {hil['bus_timeouts']}")
    assert rc == 1 and "DEVICE_FAULT" in hil["faults"], f"{hil}\n{ctl.describe()}\n{dev.describe()}\n{early_cycles(tmp_path / 'lost.csv')}"
    assert hil["device_fault"].startswith("node io (0x40) lost: no heartbeat for"), hil["device_fault"]
    assert {n["name"] for n in hil["nodes"] if n["lost"]} == {"io"}
    assert sim["io"]["silent"] and sim["io"]["outputs"] & 0x01 == 0          # its own reaction: holding valve closed
    assert sim["valve"]["state"] == "DISABLED" and sim["valve"]["spool_raw"] == 0


# ------------------------------------------------------------------------------------------------ pressd
UP_TIMEOUT_S = 120.0


def _request(sock_path: Path, req: dict) -> dict:
    import socket

    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(20.0)
        s.connect(str(sock_path))
        s.sendall((json.dumps(req) + "\n").encode())
        buf = b""
        while b"\n" not in buf:
            d = s.recv(65536)
            if not d:
                break
            buf += d
    return json.loads(buf.split(b"\n", 1)[0]) if buf else {}


def _pressctl(sock_path: Path, *args):
    import os
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    return subprocess.run([sys.executable, "-m", PRESSCTL, *args, "--socket", str(sock_path)], stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=60, cwd=repo, env=dict(os.environ, PYTHONPATH=str(repo)))


def test_pressd_backend_canopen_reports_each_node_and_latches_a_lost_one(vcan_channel, start_process, tmp_path):
    """pressd --backend canopen over vcan: set-up by SDO in the RT child, per-node health in ``status`` (JSON
    and ``pressctl status``), enable to HOLDING, then the I/O node pulled (SIGHUP to the simulator): FAULT
    with DEVICE_FAULT, the node shown LOST, the valve Disabled at null and the holding valve closed."""
    import signal as sig

    from _procs import signal_process, wait_until

    co = hil_config(tmp_path, vcan_channel)
    dev = start_devices(start_process, co, "--lose-node", "io")
    sock = tmp_path / "pressd.sock"
    pressd = start_process("presscontrol.service.daemon", "--config", press_config(tmp_path, co), "--backend", "canopen",
                           "--socket", sock, "--record-dir", tmp_path / "rec", "--no-rt", name="pressd",
                           env={"PRESSD_SOCKET": str(sock)})
    procs = [pressd, dev]
    wait_until(lambda: sock.exists(), UP_TIMEOUT_S, "pressd's socket", procs=procs)
    st = wait_until(lambda: (s := _request(sock, {"cmd": "status"})).get("ready") and s.get("nodes") and s, UP_TIMEOUT_S,
                    "pressd ready with per-node status", procs=procs)
    assert [n["name"] for n in st["nodes"]] == ["valve", "transducers", "io"], st["nodes"]
    st = wait_until(lambda: (s := _request(sock, {"cmd": "status"})).get("nodes")
                    and all(n["nmt_state"] == "OPERATIONAL" for n in s["nodes"]) and s, 30, "every node OPERATIONAL", procs=procs)
    text = _pressctl(sock, "status")
    assert text.returncode == 0, text.stderr
    lines = [ln for ln in text.stdout.splitlines() if ln.startswith("node ")]
    assert len(lines) == 3 and all("OPERATIONAL" in ln and "LOST" not in ln for ln in lines), text.stdout

    r = _pressctl(sock, "enable")
    assert r.returncode == 0, r.stdout + r.stderr
    wait_until(lambda: _request(sock, {"cmd": "status"}).get("state") == "HOLDING", 60, "HOLDING", procs=procs)

    signal_process(dev, sig.SIGHUP)                           # the I/O node falls off the bus
    st = wait_until(lambda: (s := _request(sock, {"cmd": "status"})).get("state") == "FAULT" and s, 60,
                    "FAULT after the node loss", procs=procs)
    st = wait_until(lambda: (s := _request(sock, {"cmd": "status"})) and any(n["lost"] for n in s.get("nodes", [])) and s, 10,
                    "the lost node in the status", procs=procs)
    print(f"pressd after the I/O node was pulled: {st['state']} {st['faults']}; nodes {st['nodes']}")
    assert "DEVICE_FAULT" in st["faults"]
    assert {n["name"] for n in st["nodes"] if n["lost"]} == {"io"}
    text = _pressctl(sock, "status").stdout
    assert any(ln.startswith("node ") and " io " in ln and "LOST" in ln for ln in text.splitlines()), text
    r = _pressctl(sock, "reset")
    assert r.returncode != 0                                  # the cause (the node) is still gone: refused
    assert stop_gently(pressd, timeout=30) == 0, pressd.describe()
    sim = devices_summary(dev)
    assert sim["io"]["silent"] and sim["io"]["outputs"] & 0x01 == 0
    assert sim["valve"]["state"] == "DISABLED" and sim["valve"]["spool_raw"] == 0
