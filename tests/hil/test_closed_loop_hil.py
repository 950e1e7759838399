"""HIL: the paper's trajectory II in closed loop, controller and simulated press as two processes over vcan.

``pressctl plant`` (the simulated press as CAN devices, lock-step pacing: one plant step per command, so
machine stalls do not change the physics) and ``pressctl run --backend can`` (the RT loop with EDO, bus
pacing: a cycle starts on the sensor frame; ``loop.bus_timeout_s`` raised to 0.5 s and
``loop.overrun_fault_slots`` to 1000, see ``_procs.lockstep_config``) talk over a real kernel SocketCAN channel.
Asserted:

* tracking, from the scenario's ``metric_start_s`` on: max |e| within 2x of ``pressctl sim`` (the offline
  in-process reference, same scenario and controller), both as the controller measured it (x1 reading - x1d,
  against the offline run's readings) and for the TRUE position (the plant's per-step telemetry, aligned to
  the cycles and checked, against the offline summary's ``max_abs_error_true_m``);
* no frame lost: a passive monitor socket in the test sees every command answered by a sensor frame (lock-step,
  no alive-counter gap); the plant received every command, fresh, none lost, one step each, no timeout; the
  controller had a fresh sample in every closed-loop cycle, no bus timeout, no fault, no failed send.

Timing is never asserted (the VM and the UML guest stall 5-100 ms); the figures are printed.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from _procs import PRESSCTL, BusMonitor, CONFIG, last_json_object, load_cycles, lockstep_config, need, read_json, \
    scenario, sleep_draining, stop_gently, wait_exit, wait_until

pytestmark = pytest.mark.hil

SCENARIO = "paper-II.yaml"
CONTROLLER = "edo"
DURATION_S = 6.0              # trajectory II is 6 s
RATIO_MAX = 2.0               # HIL max|e| <= 2x the offline max|e|
RUN_TIMEOUT_S = 300.0         # lock-step in one UML CPU: plant + controller + codecs per cycle; generous bound
SHUTDOWN_COMMANDS = 3         # the loop's last commands (safe outputs at stop/close) do not wait for an answer
SENSOR_MATCH_M = 5e-6         # |measured - true x1| bound that proves the telemetry alignment (1 um sensor step)


def _offline_reference(start_process, tmp_path):
    """max|e| of ``pressctl sim`` for the same scenario and controller (its summary: TRUE x1 - x1d from
    ``metric_start_s`` on), the metric start, and the per-cycle columns."""
    out = tmp_path / "offline.csv"
    sim = start_process(PRESSCTL, "sim", "--scenario", scenario(SCENARIO), "--controller", CONTROLLER,
                        "--out", out, "--json", name="offline-sim")
    rc = sim.wait(timeout=RUN_TIMEOUT_S)
    assert rc == 0, sim.describe()
    summary = last_json_object(sim.stdout())
    assert summary is not None, f"pressctl sim --json printed no JSON object:\n{sim.describe()}"
    assert summary.get("max_abs_error_true_m") is not None, f"no max_abs_error_true_m in the sim summary: {summary}"
    return float(summary["max_abs_error_true_m"]), float(summary.get("metric_start_s", 0.0)), load_cycles(out)


def _frame_ids() -> tuple[int, int]:
    """CAN IDs of the command frame (controller -> plant) and the sensor frame (plant -> controller)."""
    from presscontrol.config import load_press_config
    from presscontrol.frames import load_frame_map

    cfg = load_press_config(CONFIG)
    fm = load_frame_map((CONFIG.parent / cfg.frame_map).resolve())
    assert len(fm.sensor_frames) == 1, f"this test expects one sensor frame; the map has {fm.sensor_frames}"
    return fm.command_frame.id, fm.sensor_frames[0].id


def test_trajectory_II_lockstep_over_vcan_tracks_like_offline_and_loses_no_frame(vcan_channel, start_process,
                                                                                  tmp_path):
    offline_max_e, metric_start_s, offline = _offline_reference(start_process, tmp_path)
    assert np.isfinite(offline_max_e) and offline_max_e > 0, offline_max_e

    status_path = tmp_path / "plant-status.json"
    hil_csv = tmp_path / "hil.csv"
    telemetry = tmp_path / "plant-telemetry.csv"
    # --lockstep-idle-s: lock-step for the whole test. With the default (1 s without a command: the controller
    # died, free-run on the wall clock) a loaded machine's controller took longer than that from its last
    # command to its exit (writing the per-cycle file), and the free-running plant's TPDOs and command timeout
    # were counted against the run (CI: "6052 commands but 7791 sensor frames answered them")
    plant = start_process(PRESSCTL, "plant", "--channel", vcan_channel, "--interface", "socketcan",
                          "--scenario", scenario(SCENARIO), "--pacing", "lockstep",
                          "--lockstep-idle-s", str(RUN_TIMEOUT_S),
                          "--duration", str(RUN_TIMEOUT_S), "--status-file", status_path, "--telemetry", telemetry,
                          name="plant")
    plant.wait_for_output("READY", timeout=60)
    wait_until(lambda: read_json(status_path), 30, "the plant's first status file", procs=[plant])

    monitor = BusMonitor(vcan_channel)   # an independent witness of every frame on the bus
    t0 = time.monotonic()
    ctl = start_process(PRESSCTL, "run", "--config", lockstep_config(tmp_path), "--backend", "can", "--channel", vcan_channel,
                        "--interface", "socketcan", "--scenario", scenario(SCENARIO), "--controller", CONTROLLER,
                        "--pacing", "bus", "--duration", str(DURATION_S), "--no-rt", "--out", hil_csv, "--json",
                        name="controller")
    try:
        rc = wait_exit(ctl, RUN_TIMEOUT_S, monitor)
        wall_s = time.monotonic() - t0
        sleep_draining(monitor, 0.3)   # the plant's answer to the last command, and its counters settle
    finally:
        monitor.close()
    assert rc == 0, f"controller exited {rc}\n{ctl.describe()}\n{plant.describe()}"
    summary = last_json_object(ctl.stdout())
    assert summary is not None, f"pressctl run --json printed no JSON object:\n{ctl.describe()}"

    plant_rc = stop_gently(plant)
    status = read_json(status_path)
    assert status is not None, f"no final plant status in {status_path}\n{plant.describe()}"
    print()

    # ---- the controller's per-cycle file (t_s = 0 at the enable; x1_m is what the controller measured)
    cols = load_cycles(hil_csv)
    t = need(cols, "t_s", "HIL per-cycle file")
    enabled = need(cols, "enabled", "HIL per-cycle file") > 0
    assert enabled.any(), f"the loop never enabled: {summary}"
    e = need(cols, "x1_m", "HIL per-cycle file") - need(cols, "x1d_m", "HIL per-cycle file")
    m = enabled & (t >= metric_start_s - 1e-9)
    hil_max_e = float(np.max(np.abs(e[m])))
    if summary.get("max_abs_error_m") is not None:  # the summary and the file agree
        assert summary["max_abs_error_m"] == pytest.approx(hil_max_e, rel=1e-6, abs=1e-9), summary
    # like for like: the offline run's MEASURED error (x1_m - x1d_m) over the same window
    to = need(offline, "t_s", "offline per-cycle file")
    mo = to >= metric_start_s - 1e-9
    off_meas_max_e = float(np.max(np.abs(need(offline, "x1_m", "offline per-cycle file")[mo]
                                         - need(offline, "x1d_m", "offline per-cycle file")[mo])))
    ratio = hil_max_e / off_meas_max_e
    print(f"trajectory II, {CONTROLLER}, t >= {metric_start_s} s: max|e| (measured x1 - x1d) HIL "
          f"{hil_max_e * 1e6:.2f} um vs offline {off_meas_max_e * 1e6:.2f} um: ratio {ratio:.2f} (limit {RATIO_MAX});"
          f" offline true-state max|e| {offline_max_e * 1e6:.2f} um; {int(enabled.sum())} closed-loop HIL cycles"
          f" vs {len(to)} offline; {wall_s:.1f} s wall for {DURATION_S} s lock-step")

    # the TRUE error, as the offline summary counts it: the plant's per-step telemetry aligned to the cycles
    # (lock-step: cycle i used the sample taken after plant step i; the alignment is found, then checked)
    tel = load_cycles(telemetry)
    x1_true = need(tel, "x1_true_m", "plant telemetry")
    x1_meas = cols["x1_m"]
    idx = np.flatnonzero(m)
    best = None
    for off in range(-3, 4):
        j = idx + off
        if j[0] < 0 or j[-1] >= len(x1_true):
            continue
        d = float(np.max(np.abs(x1_meas[idx] - x1_true[j])))
        if best is None or d < best[0]:
            best = (d, off)
    assert best is not None and best[0] < SENSOR_MATCH_M, \
        f"cannot align the plant telemetry to the controller's cycles (best max |x1 meas - true| {best})"
    e_true = x1_true[idx + best[1]] - cols["x1d_m"][idx]
    hil_true_max_e = float(np.max(np.abs(e_true)))
    print(f"true-state max|e| (plant telemetry, aligned at offset {best[1]}, |meas - true| <= "
          f"{best[0] * 1e6:.2f} um): HIL {hil_true_max_e * 1e6:.2f} um vs offline {offline_max_e * 1e6:.2f} um: ratio "
          f"{hil_true_max_e / offline_max_e:.2f}")

    # the run covered the trajectory (an early stop would make max|e| look good)
    assert float(t[enabled][-1]) >= DURATION_S - 0.01, f"closed loop ended at t={t[enabled][-1]:.3f} s"
    assert np.all(np.isfinite(e[enabled])), "non-finite tracking error in the HIL run"

    # ---- no missed sensor sample, no bus timeout, no fault, no failed send on the controller side
    missed = need(cols, "io_rx_missed_cycles", "HIL per-cycle file")
    fresh = need(cols, "fb_fresh", "HIL per-cycle file")
    cycles_missing = int(np.count_nonzero(missed[enabled] > 0))
    stale = int(np.count_nonzero(fresh[enabled] == 0))
    print(f"controller: {cycles_missing} closed-loop cycles with io_rx_missed_cycles > 0 (longest run "
          f"{int(np.max(missed[enabled]))}), {stale} without a fresh sample, bus timeouts "
          f"{summary.get('bus_timeouts')}, faults {summary.get('faults')}; before the enable "
          f"{int(np.count_nonzero(missed[~enabled] > 0))} of {int((~enabled).sum())} settle cycles missed")
    for name in ("io_tx_fail", "io_decode_errors", "io_error_frames", "io_rx_overflow", "io_alive_errors",
                 "io_rx_fail", "io_tx_overflow", "fault_bits"):
        if name in cols:
            assert float(np.max(np.abs(cols[name]))) == 0, f"{name} reached {np.max(cols[name])} in the HIL run"
    assert summary.get("faults") == [], f"the controller latched faults: {summary.get('faults')}"
    assert summary.get("bus_timeouts") == 0, f"{summary.get('bus_timeouts')} bus-pacing timeouts (sensor frame late)"
    assert cycles_missing == 0 and stale == 0, \
        f"{cycles_missing} closed-loop cycles missed the sensor sample, {stale} had no fresh one"

    # ---- on the bus (the witness): every command frame was answered by a sensor frame before the next one
    cmd_id, sens_id = _frame_ids()
    seq = [fid for _t, fid, _d in monitor.frames if fid in (cmd_id, sens_id)]
    assert cmd_id in seq, f"no command frame on the bus: {monitor.ids()}"
    first = seq.index(cmd_id)
    n_before = seq[:first].count(sens_id)          # the node's TPDO at NMT start (bus pacing's first sample)
    n_cmd = seq.count(cmd_id)
    n_answers = seq[first:].count(sens_id)
    lead = worst_lead = 0                          # commands sent and not yet answered, at each frame
    k_cmd = worst_at = 0
    for fid in seq[first:]:
        lead += 1 if fid == cmd_id else -1
        k_cmd += fid == cmd_id
        if lead > worst_lead and k_cmd <= n_cmd - SHUTDOWN_COMMANDS:
            worst_lead, worst_at = lead, k_cmd
    alive = [d[3] for _t, fid, d in monitor.frames if fid == cmd_id and len(d) >= 4]
    alive_gaps = sum(1 for a, b in zip(alive, alive[1:]) if (b - a) % 256 != 1)
    print(f"bus: {n_cmd} command frames, {n_answers} sensor frames after the first command (+{n_before} before), "
          f"most commands outstanding at once {worst_lead} (at command {worst_at}; the last {SHUTDOWN_COMMANDS} not counted), unanswered at the end {lead}, {alive_gaps} alive-counter "
          f"gaps, witness dropped {monitor.dropped}; frames by ID { {hex(k): v for k, v in monitor.ids().items()} }")
    assert monitor.dropped == 0, f"the test's own bus monitor dropped {monitor.dropped} frames: bus counts unusable"
    assert n_cmd >= DURATION_S * 1000, f"only {n_cmd} command frames on the bus for a {DURATION_S} s run"
    assert n_answers == n_cmd, f"{n_cmd} commands but {n_answers} sensor frames answered them"
    assert worst_lead <= 2, f"up to {worst_lead} commands outstanding: not lock-step"
    assert alive_gaps == 0, f"{alive_gaps} gaps in the command alive counter (commands not sent)"

    # ---- the plant's own counts: every command received and stepped on, none lost, never timed out
    print(f"plant: {status['commands']} commands ({status['fresh_commands']} fresh), lost {status['frames']['lost']}, "
          f"steps {status['steps']}, TPDOs {status['tpdos_sent']}, timeouts {status['timeouts']}, "
          f"decode errors {status['decode_errors']}, exit {plant_rc}")
    assert plant_rc == 0, plant.describe()
    assert status["frames"]["lost"] == 0, f"the plant counted lost command frames: {status}"
    assert status["commands"] == n_cmd == status["fresh_commands"], \
        f"plant received {status['commands']} commands ({status['fresh_commands']} fresh), the bus carried {n_cmd}"
    assert status["steps"] == status["commands"], f"lock-step: {status['steps']} steps for {status['commands']} commands"
    assert status["timeouts"] == 0 and status["decode_errors"] == 0 and status["tx_fail"] == 0, status
    assert int(summary.get("cycles", -1)) >= 1 and sum(1 for _ in t) == summary["cycles"], (len(t), summary["cycles"])

    # the HIL tracking accuracy: within 2x of the offline reference
    assert hil_max_e <= RATIO_MAX * off_meas_max_e, (
        f"HIL max|e| {hil_max_e * 1e6:.2f} um > {RATIO_MAX} x offline {off_meas_max_e * 1e6:.2f} um (measured x1)")
    assert hil_true_max_e <= RATIO_MAX * offline_max_e, (
        f"HIL max|e| {hil_true_max_e * 1e6:.2f} um > {RATIO_MAX} x offline {offline_max_e * 1e6:.2f} um (true x1)")
