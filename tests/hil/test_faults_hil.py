"""HIL fault tests: either side of the bus going quiet, with controller and simulated press as two processes.

1. The controller dies (SIGKILL, while the ram moves): the plant (``pressctl plant``) gets no more commands
   and, after its command timeout, applies its safe outputs by itself (valve null, holding valve closed); the
   ram then drifts less than 1 mm over ~1.5 s of plant time. Judged from the plant's per-step telemetry:
   steps from the last received command to the safe state, position afterwards.
2. The plant goes silent (SIGSTOP: the process frozen, as a hung I/O node would be): the controller
   (``pressctl run --backend can``, timer pacing: real 1 ms cycles) latches FEEDBACK_LOST within 5 cycles of
   its last fresh sensor sample, forces its outputs safe (valve null, holding valve closed) and exits
   non-zero, naming the fault.

Both tests must get through the phase BEFORE the fault on a guest that stalls 5-100 ms (plant and controller
share its one CPU):
* SIGKILL: the plant runs in lock-step through the controller's start-up and the first mm of the stroke, then
  (SIGUSR1) on the wall clock (its command timeout is the real one: N cycles of wall time) for 0.1 s before
  the kill; the controller is bus-paced with a stall-tolerant bus timeout (``_procs.lockstep_config``) and
  only has to drive the ram. A stall longer than the timeout before the kill makes the node time out
  (correctly); such an attempt proves nothing about the kill and is started afresh (at most KILL_ATTEMPTS,
  printed).
* Silent plant: the controller runs in timer pacing (real 1 ms cycles: the detection is counted in them); the
  plant runs in lock-step (it answers each command at once and has no clock of its own), so that only the
  SIGSTOP makes it miss a cycle. With a wall-clock plant its own command timeout fired during stalls and the
  controller latched DEVICE_FAULT/FEEDBACK_LOST before the SIGSTOP in 2 of 4 runs.
Counts of cycles are asserted, never milliseconds; the figures are printed.
"""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest

from _procs import CONFIG, PRESSCTL, fmt_mm, last_json_object, load_cycles, lockstep_config, loop_config, need, \
    read_json, \
    scenario, signal_process, stop_gently, wait_exit, wait_until

pytestmark = pytest.mark.hil

SCENARIO = "paper-II.yaml"         # trajectory II: 125 mm -> 5 mm in 6 s, up to 31 mm/s
CONTROLLER = "edo"
COMMAND_TIMEOUT_CYCLES = 5         # the plant's command timeout we ask for
DRIFT_MAX_M = 1e-3                 # ram drift after the safe state
OBSERVE_S = 1.5                    # plant time observed after the safe state
DETECT_MAX_CYCLES = 5              # silent plant: latched within this many controller cycles
MOVING_MPS = 2e-3                  # "the ram moves": |x2| above this when the last command arrived
KILL_AFTER_M = 3e-3                # SIGKILL the controller once the ram has moved this far under control
# pre-kill phases spoiled by a guest stall (see the tests) are started again. 10, not 3: since this wave's
# heavier cycle (the EDO's flow estimate, more monitors, a wider ring: compute p50 37-53 us on the host) the
# uniprocessor guest overruns more often, and 1 to 6 attempts were spoiled per run (measured 2026-12-15); a
# spoiled attempt is a correct latch that shows nothing about the fault, and the attempt that runs is judged
# by the same limits
KILL_ATTEMPTS = 10
WALLCLOCK_BEFORE_KILL_S = 0.1      # plant time on the wall clock, under control, before the SIGKILL


def _start_plant(start_process, channel, status_path, pacing, *extra, name="plant"):
    plant = start_process(PRESSCTL, "plant", "--channel", channel, "--interface", "socketcan",
                          "--scenario", scenario(SCENARIO), "--pacing", pacing,
                          "--command-timeout-cycles", str(COMMAND_TIMEOUT_CYCLES), "--duration", "120",
                          "--status-file", status_path, "--status-interval-s", "0.02", *extra, name=name)
    plant.wait_for_output("READY", timeout=60)
    wait_until(lambda: read_json(status_path), 30, "the plant's first status file", procs=[plant])
    return plant


def _start_controller(start_process, channel, out, duration_s, pacing, config=CONFIG, name="controller"):
    return start_process(PRESSCTL, "run", "--config", config, "--backend", "can", "--channel", channel,
                         "--interface", "socketcan", "--scenario", scenario(SCENARIO), "--controller", CONTROLLER,
                         "--pacing", pacing, "--duration", str(duration_s), "--no-rt", "--out", out, "--json",
                         name=name)


def _alive(hp, when: str) -> None:
    """Fail clearly if the controller has already given up (a latched fault) before the fault is injected."""
    if hp.proc.poll() is not None:
        summary = last_json_object(hp.stdout()) or {}
        pytest.fail(f"the controller exited {hp.proc.returncode} {when}: faults {summary.get('faults')} first at "
                    f"t = {summary.get('first_fault_t_s')} s, enable cycle {summary.get('enable_cycle')} (a false "
                    f"alarm: nothing had been done to the bus yet)\n{hp.describe()}", pytrace=False)


def _under_control(status_path, x_start, moved_m):
    """The plant's status once the controller drives it (commands arriving, outputs not safe, no timeout so far)
    and the ram has moved ``moved_m`` from ``x_start``; "spoiled" if the node has timed out before that."""
    def check():
        s = read_json(status_path)
        if not s:
            return None
        if s.get("timeouts", 0) > 0:
            return "spoiled"
        if s.get("commands", 0) > 0 and not s.get("safe_state") and abs(s["x1_true_m"] - x_start) > moved_m:
            return s
        return None
    return check


def _wallclock_for(status_path, t_until):
    """The plant's status once its time reaches ``t_until`` with the controller still in command (no timeout, not
    safe); "spoiled" if the node timed out first."""
    def check():
        s = read_json(status_path)
        if not s:
            return None
        if s.get("timeouts", 0) > 0 or s.get("safe_state"):
            return "spoiled"
        return s if s["t_s"] >= t_until else None
    return check


def test_sigkill_controller_plant_goes_safe_within_its_timeout_and_ram_holds(vcan_channel, start_process, tmp_path):
    """At the kill the plant is paced by the wall clock: its command timeout is the real one, N cycles of wall
    time (the start-up and the first 3 mm run in lock-step, so that only the last 0.1 s before the kill is
    exposed to guest stalls).

    Before the kill, a guest stall longer than the timeout (5 ms) makes the node time out, correctly, and the
    controller then latches DEVICE_FAULT: such an attempt proves nothing about the kill and is started afresh
    (at most KILL_ATTEMPTS times; the attempts are printed). The controller is bus-paced with the stall-tolerant
    bus timeout, so that it only has to drive the ram."""
    cfg = lockstep_config(tmp_path)
    for attempt in range(1, KILL_ATTEMPTS + 1):
        status_path = tmp_path / f"plant-status-{attempt}.json"
        telemetry = tmp_path / f"plant-telemetry-{attempt}.csv"
        # the controller's start-up and the first 3 mm run in lock-step (SIGUSR1 below ends it): its first
        # cycles in a loaded guest are far slower than 5 ms, and with the plant on the wall clock from the start
        # all 10 attempts timed out before the kill (CI under load: 1-1086 commands each)
        plant = _start_plant(start_process, vcan_channel, status_path, "lockstep", "--telemetry", telemetry,
                             name=f"plant-{attempt}")
        x_start = read_json(status_path)["x1_true_m"]
        ctl = _start_controller(start_process, vcan_channel, tmp_path / f"ctl-{attempt}.csv", 6.0, "bus", cfg,
                                name=f"controller-{attempt}")
        # kill it in mid-stroke, once the ram moves at several mm/s (trajectory II: 3 mm is ~0.8 s in)
        before = wait_until(_under_control(status_path, x_start, KILL_AFTER_M), 60,
                            f"the ram to move {fmt_mm(KILL_AFTER_M)} under control", procs=[plant, ctl])
        if before != "spoiled":
            # from here on the plant runs on the wall clock, with the node's real command timeout; the controller
            # drives it for WALLCLOCK_BEFORE_KILL_S of plant time before the kill
            signal_process(plant, signal.SIGUSR1)
            before = wait_until(_wallclock_for(status_path, before["t_s"] + WALLCLOCK_BEFORE_KILL_S), 60,
                                f"{WALLCLOCK_BEFORE_KILL_S} s of wall-clock plant time under control",
                                procs=[plant, ctl])
        if before != "spoiled":
            break
        print(f"\nattempt {attempt}: the plant timed out before the kill (a guest stall): "
              f"{read_json(status_path)}; starting again")
        ctl.kill()
        plant.kill()
    else:
        pytest.fail(f"in {KILL_ATTEMPTS} attempts the plant always timed out before the controller was killed")
    signal_process(ctl, signal.SIGKILL)
    wait_exit(ctl, 10)
    assert ctl.proc.returncode == -signal.SIGKILL, ctl.describe()

    # observe the plant until OBSERVE_S of plant time after its safe state
    safe = wait_until(lambda: (s := read_json(status_path)) and s.get("safe_state") and s, 30,
                      "the plant's safe state after the kill", procs=[plant])
    wait_until(lambda: (s := read_json(status_path)) and s["t_s"] >= safe["t_s"] + OBSERVE_S + 0.1, 60,
               f"{OBSERVE_S} s of plant time after the safe state", procs=[plant])
    rc = stop_gently(plant)
    assert rc == 0, plant.describe()
    final = read_json(status_path)

    tel = load_cycles(telemetry)
    t = need(tel, "t_s", "plant telemetry")
    x1 = need(tel, "x1_true_m", "plant telemetry")
    cmds = need(tel, "commands", "plant telemetry")
    safe_col = need(tel, "safe_state", "plant telemetry")
    u = need(tel, "u_v", "plant telemetry")
    hold = need(tel, "holding_valve_open", "plant telemetry")
    n_cmd = cmds[-1]
    assert n_cmd > 100, f"the plant got only {n_cmd:.0f} commands before the kill"
    i_last = int(np.argmax(cmds == n_cmd))            # the first step run after the last command arrived
    assert not safe_col[i_last], "the plant was already in its safe state when the last command arrived"
    after = np.flatnonzero(safe_col[i_last:] != 0)
    assert after.size, f"the plant never went safe after its last command: final status {final}"
    i_safe = i_last + int(after[0])
    held = i_safe - i_last - 1                         # further steps that still applied the last command
    ms = (t[i_safe] - t[i_last]) * 1e3
    v_kill = float(tel["x2_true_mps"][i_last]) if "x2_true_mps" in tel else float("nan")
    moved_in_timeout = abs(x1[i_safe] - x1[i_last])
    i_end = int(np.searchsorted(t, t[i_safe] + OBSERVE_S))
    assert i_end < len(t), f"telemetry ends {t[-1] - t[i_safe]:.3f} s after the safe state, wanted {OBSERVE_S} s"
    window = slice(i_safe, i_end + 1)
    drift = abs(x1[i_end] - x1[i_safe])
    excursion = float(np.max(np.abs(x1[window] - x1[i_safe])))
    print(f"\nattempt {attempt}: SIGKILL controller at x1 = {fmt_mm(before['x1_true_m'])} (moved {fmt_mm(abs(before['x1_true_m'] - x_start))}), "
          f"ram speed {v_kill * 1e3:.1f} mm/s at the last command; the plant held that command {held} "
          f"more steps (timeout {COMMAND_TIMEOUT_CYCLES} cycles) and was safe from the next, {ms:.1f} ms of plant "
          f"time after the last command's step; the ram moved "
          f"{fmt_mm(moved_in_timeout)} meanwhile; then drift {fmt_mm(drift)} over {t[i_end] - t[i_safe]:.2f} s "
          f"(max excursion {fmt_mm(excursion)}); plant timeouts {final.get('timeouts')}, lost {final['frames']}")

    assert abs(v_kill) > MOVING_MPS, f"the ram was not moving when the controller died (x2 = {v_kill} m/s)"
    assert 0 <= held <= COMMAND_TIMEOUT_CYCLES, \
        f"the plant applied a stale command for {held} steps; its timeout is {COMMAND_TIMEOUT_CYCLES} cycles"
    assert np.all(u[window] == 0.0) and np.all(hold[window] == 0), \
        f"outputs not safe after the timeout: max |u| {np.abs(u[window]).max()} V, hold open {hold[window].max()}"
    assert np.all(safe_col[i_safe:] != 0), "the plant left its safe state without a fresh command"
    assert final["safe_state"] and final["u_v"] == 0.0 and not final["holding_valve_open"], final
    assert excursion < DRIFT_MAX_M, \
        f"ram drifted {fmt_mm(excursion)} after the safe state (limit {fmt_mm(DRIFT_MAX_M)})"


def test_silent_plant_is_detected_by_the_controller_within_5_cycles(vcan_channel, start_process, tmp_path):
    """The controller is timer-paced (real 1 ms cycles), the plant lock-step. The uniprocessor guest runs both
    and overruns 10-20 % of the 1 ms cycles (its syscalls are slow): at the shipped threshold of 3 cycles a
    stall keeps the plant from answering 3 times in a row before the SIGSTOP in about 1 run of 4, so the test
    runs at the issue's limit, 5 cycles (loop.feedback_timeout_cycles). Such a latch is correct but shows
    nothing about a silent plant: that attempt is started afresh (at most KILL_ATTEMPTS times, printed). The
    busy-wait before each deadline (loop.spin_us) is off: in the guest it would keep the plant from running."""
    cfg = loop_config(tmp_path, "press-silent.yaml", spin_us=0.0, feedback_timeout_cycles=DETECT_MAX_CYCLES)
    for attempt in range(1, KILL_ATTEMPTS + 1):
        status_path = tmp_path / f"plant-status-{attempt}.json"
        out = tmp_path / f"ctl-{attempt}.csv"
        # a lock-step plant answers each command at once and has no clock of its own: nothing but the SIGSTOP
        # can make it miss a cycle (it would free-run only after 30 s without commands)
        plant = _start_plant(start_process, vcan_channel, status_path, "lockstep", "--lockstep-idle-s", "30",
                             name=f"plant-{attempt}")
        x_start = read_json(status_path)["x1_true_m"]
        ctl = _start_controller(start_process, vcan_channel, out, 6.0, "timer", cfg, name=f"controller-{attempt}")
        moved = wait_until(lambda ctl=ctl, status_path=status_path, x_start=x_start: ("spoiled" if ctl.proc.poll() is not None else None)
                           or _under_control(status_path, x_start, 1e-3)(), 60,
                           "the ram to move 1 mm under control", procs=[plant])
        if moved != "spoiled":
            break
        summary = last_json_object(ctl.stdout()) or {}
        print(f"\nattempt {attempt}: the controller latched {summary.get('faults')} at "
              f"t = {summary.get('first_fault_t_s')} s before the plant was stopped (a guest stall); starting again")
        plant.kill()
    else:
        _alive(ctl, f"before the plant was stopped, in each of {KILL_ATTEMPTS} attempts")
    signal_process(plant, signal.SIGSTOP)
    t_stop = time.monotonic()
    try:
        rc = wait_exit(ctl, 60)
    finally:
        signal_process(plant, signal.SIGCONT)
    print(f"\ncontroller exit {rc}, {time.monotonic() - t_stop:.2f} s after SIGSTOP of the plant")
    summary = last_json_object(ctl.stdout())
    assert summary is not None, f"pressctl run --json printed no summary:\n{ctl.describe()}"

    cols = load_cycles(out)
    where = "controller per-cycle file"
    t = need(cols, "t_s", where)
    fresh = need(cols, "fb_fresh", where)
    missed = need(cols, "io_rx_missed_cycles", where)
    flag = need(cols, "fault_feedback_lost", where)
    u = need(cols, "u_v", where)
    hold = need(cols, "holding_valve_open", where)
    enabled = need(cols, "enabled", where) > 0
    assert enabled.any(), f"the loop never enabled: {summary}"

    i_last = int(np.flatnonzero(fresh != 0)[-1])       # the last cycle with a fresh sensor sample
    assert i_last < len(t) - 1, "fresh samples until the controller's end: the plant never went silent"
    latched = np.flatnonzero(flag != 0)
    assert latched.size, f"FEEDBACK_LOST never latched; summary faults {summary.get('faults')}"
    i_det = int(latched[0])
    other = sorted(c for c in cols if c.startswith("fault_") and c not in ("fault_feedback_lost", "fault_bits")
                   and np.any(cols[c][: i_det + 1] != 0))
    print(f"silent plant: last fresh sample at t = {t[i_last]:.4f} s (cycle {i_last}), FEEDBACK_LOST latched at "
          f"t = {t[i_det]:.4f} s (cycle {i_det}): {i_det - i_last} cycles, io_rx_missed_cycles = "
          f"{missed[i_det]:.0f}; other faults by then {other}; summary faults {summary.get('faults')}, "
          f"first at {summary.get('first_fault_t_s')} s; {len(t) - 1 - i_det} cycles recorded after the latch")

    assert i_det > i_last, (f"FEEDBACK_LOST latched at t = {t[i_det]:.4f} s, before the last fresh sample at "
                            f"t = {t[i_last]:.4f} s: a false alarm while the plant was still talking")
    assert enabled[i_last], "the plant went silent before the loop had enabled"
    assert i_det - i_last <= DETECT_MAX_CYCLES, \
        f"FEEDBACK_LOST latched {i_det - i_last} cycles after the last fresh sample (limit {DETECT_MAX_CYCLES})"
    assert missed[i_det] >= 1, "the named health signal io_rx_missed_cycles did not show the silence"
    assert np.all(u[i_det:] == 0.0), f"valve command not null after the latch: max |u| {np.abs(u[i_det:]).max()} V"
    assert np.all(hold[i_det:] == 0), "holding valve not closed after the latch"
    assert rc != 0, f"the controller exited 0 after losing its feedback: {summary}"
    assert "FEEDBACK_LOST" in (summary.get("faults") or []), f"summary does not name FEEDBACK_LOST: {summary}"
