"""HIL fault matrix: each fault injected over a real kernel vcan bus, ``pressctl run --backend can`` (EDO, bus
pacing) against ``pressctl plant`` (the simulated press as the CAN I/O node).

Cases (each prints one ``MATRIX`` line: cycles-to-safe and ram drift, the README table):

* **bus-off**, **error-passive**: error frames on the bus (sent by the test on a raw socket, as a CAN
  controller reports them: linux/can/error.h); the loop latches BUS_OFF / BUS_PASSIVE;
* **dropped sensor frames**: the node loses a burst of 10 TPDO1s; FEEDBACK_LOST after ``feedback_timeout_cycles``;
* **permissive open**: the node's e-stop chain input opens; the node's outputs go safe by wire at once and its
  status PDO says so at once; the loop latches PERMISSIVE_LOST (the daemon refuses enable until it returns:
  ``test_permissive_refuses_enable_until_it_returns``);
* **jam**: a rigid obstacle in the path of a downstroke; FOLLOWING_ERROR;
* **over-pressure**: the workpiece press with the cap-side limit set to 10 MPa; P1_OVER_PRESSURE;
* **overrun storm**: the controller is frozen (SIGSTOP) 5 x 400 ms in mid-stroke; with
  ``loop.overrun_fault_slots: 250`` the first stop latches LOOP_OVERRUN in the cycle after it.

The plant runs in lock-step (one step per command: guest stalls do not change the physics; after the
controller's exit it free-runs on the wall clock, with its own command timeout). "Detectable" is the first
controller cycle in which the fault shows in what the controller receives (the error frame, the missing
sample, the open input, |e| above its limit, p1 above its limit, the overrun); cycles-to-safe counts controller cycles from
there to the first cycle that wrote valve null with the holding valve closed (limit 5). Drift is the TRUE ram
position at the plant (its per-step telemetry) from the first safe step over OBSERVE_S of plant time (limit
0.5 mm). Counts and plant time are asserted, never wall time.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest

from _procs import CONFIG, PRESSCTL, SCENARIOS, fmt_mm, last_json_object, load_cycles, need, read_json, scenario, \
    signal_process, stop_gently, wait_exit, wait_until

pytestmark = pytest.mark.hil

CONTROLLER = "edo"
SAFE_MAX_CYCLES = 5
DRIFT_MAX_M = 0.5e-3
OBSERVE_S = 1.0                     # plant time observed after the first safe step
INJECT_AT_S = 1.2                   # plant time of the injection in the paper-II cases (the ram moves ~20 mm/s)
ATTEMPTS = 3
CAN_ERR_CRTL, CAN_ERR_BUSOFF, CAN_ERR_CRTL_TX_PASSIVE = 0x004, 0x040, 0x20
# the overrun storm: each stop of the controller, and the slots one overrun may skip before LOOP_OVERRUN latches
# (the UML guest itself stalls 5-100 ms: a wall-clock node with a 5 ms timeout times out there several times a
# second even without a storm, measured, so the case runs in lock-step and the loop's own policy is tested)
STORM_STOP_S = 0.4
STORM_SLOTS = 250


# ------------------------------------------------------------------------------------------------ set-up
def _config(tmp_path: Path, name: str, safety: dict | None = None, **loop) -> Path:
    """config/press.yaml for the HIL controller: bus pacing with the stall-tolerant bus timeout, no spin."""
    import yaml

    doc = yaml.safe_load(CONFIG.read_text())
    doc["frame_map"] = str((CONFIG.parent / doc["frame_map"]).resolve())
    doc.setdefault("loop", {}).update({"pacing": "bus", "bus_timeout_s": 0.5, "spin_us": 0.0, **loop})
    if safety:
        doc["safety"].update(safety)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _jam_scenario(tmp_path: Path) -> Path:
    """workpiece.yaml with a rigid obstacle at 50 mm in the path of the 20 -> 115 mm approach at 50 mm/s."""
    import yaml

    doc = yaml.safe_load((SCENARIOS / "workpiece.yaml").read_text())
    doc["press_config"] = str((SCENARIOS / doc["press_config"]).resolve())
    doc["description"] = "jam: a rigid obstacle at 50 mm in the approach"
    doc["loads"] = [{"type": "contact", "onset_m": 0.05, "stiffness_npm": 2.0e8, "damping_nspm": 2.0e5}]
    path = tmp_path / "jam.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Case:
    """One run: the plant (lock-step unless told), the controller, then the two records."""

    def __init__(self, start_process, tmp_path, channel, tag, scen, duration_s, cfg, plant_args=(),
                 pacing="lockstep", timeout_cycles=5):
        self.dir = tmp_path / tag
        self.dir.mkdir()
        self.status = self.dir / "plant-status.json"
        self.telemetry = self.dir / "plant.csv"
        self.out = self.dir / "ctl.csv"
        self.plant = start_process(
            PRESSCTL, "plant", "--channel", channel, "--interface", "socketcan", "--scenario", scen,
            "--pacing", pacing, "--lockstep-idle-s", "1.0", "--command-timeout-cycles", str(timeout_cycles), "--duration", "600",
            "--status-file", self.status, "--status-interval-s", "0.02", "--telemetry", self.telemetry,
            *plant_args, name=f"plant-{tag}")
        self.plant.wait_for_output("READY", timeout=60)
        wait_until(lambda: read_json(self.status), 30, "the plant's first status file", procs=[self.plant])
        self.ctl = start_process(
            PRESSCTL, "run", "--config", cfg, "--backend", "can", "--channel", channel, "--interface",
            "socketcan", "--scenario", scen, "--controller", CONTROLLER, "--duration", str(duration_s), "--no-rt",
            "--out", self.out, "--json", name=f"controller-{tag}")

    def plant_t(self) -> float:
        return (read_json(self.status) or {}).get("t_s", 0.0)

    def finish(self, timeout=300.0) -> dict:
        wait_exit(self.ctl, timeout)
        # once the controller has stopped, the plant free-runs on the wall clock (after --lockstep-idle-s):
        # observe OBSERVE_S of plant time after its last command
        t_end = self.plant_t()
        wait_until(lambda: self.plant_t() >= t_end + OBSERVE_S + 0.2, 120, f"{OBSERVE_S} s of plant time after the "
                   "controller's exit", procs=[self.plant])
        stop_gently(self.plant)
        summary = last_json_object(self.ctl.stdout())
        assert summary is not None, f"no summary from pressctl run:\n{self.ctl.describe()}"
        self.summary = summary
        self.cols = load_cycles(self.out)
        self.tel = load_cycles(self.telemetry)
        return summary


def _judge(case: Case, what: str, detect: np.ndarray, fault_col: str, plant_detect_t: float | None = None):
    """cycles-to-safe from the first detectable cycle, and the plant's drift after its first safe step."""
    c = case.cols
    where = f"{what}: controller per-cycle file"
    u = need(c, "u_v", where)
    hold = need(c, "holding_valve_open", where)
    enabled = need(c, "enabled", where)
    flag = need(c, fault_col, where)
    assert np.any(enabled > 0), f"{what}: the loop never enabled: {case.summary}"
    i_en = int(np.argmax(enabled > 0))
    hits = np.flatnonzero(detect[i_en:]) + i_en
    assert hits.size, f"{what}: the fault never became detectable in the controller's record: {case.summary}"
    i_det = int(hits[0])
    assert enabled[i_det - 1] > 0 and hold[i_det - 1] > 0, f"{what}: the loop was not closed when the fault came"
    other = sorted(n for n in c if n.startswith("fault_") and np.any(c[n][:i_det] != 0))
    assert not other, f"{what}: faults latched before the injection (a false alarm): {other}"
    safe = np.flatnonzero((u[i_det:] == 0.0) & (hold[i_det:] == 0))
    assert safe.size, f"{what}: the outputs never went safe"
    i_safe = i_det + int(safe[0])
    assert np.all(u[i_safe:] == 0.0) and np.all(hold[i_safe:] == 0), f"{what}: outputs not safe after the latch"
    latched = np.flatnonzero(flag != 0)
    assert latched.size, f"{what}: {fault_col} never latched; faults {case.summary.get('faults')}"
    i_latch = int(latched[0])
    # the plant: the first step with the holding valve closed after it had been open, then OBSERVE_S
    tel = case.tel
    t, x, th = tel["t_s"], tel["x1_true_m"], tel["holding_valve_open"]
    opened = np.flatnonzero(th > 0)
    assert opened.size, f"{what}: the plant never saw the holding valve open"
    after = np.flatnonzero(th[opened[0]:] == 0)
    assert after.size, f"{what}: the plant's holding valve never closed"
    j0 = int(opened[0] + after[0])
    j1 = int(np.searchsorted(t, t[j0] + OBSERVE_S))
    assert j1 < len(t), f"{what}: plant telemetry ends {t[-1] - t[j0]:.2f} s after the safe step"
    drift = float(np.max(np.abs(x[j0:j1 + 1] - x[j0])))
    v = float(tel["x2_true_mps"][j0]) if "x2_true_mps" in tel else float("nan")
    n_safe = i_safe - i_det
    print(f"\nMATRIX | {what} | detectable at cycle {i_det} (t {c['t_s'][i_det]:.3f} s), {fault_col[6:].upper()} "
          f"latched at {i_latch}, outputs safe at {i_safe}: {n_safe} cycles to safe (limit {SAFE_MAX_CYCLES}) | "
          f"ram at {x[j0] * 1e3:.2f} mm, {v * 1e3:.1f} mm/s at the safe step; drift {fmt_mm(drift)} over "
          f"{t[j1] - t[j0]:.2f} s (limit {fmt_mm(DRIFT_MAX_M)}) | faults {case.summary.get('faults')}")
    assert n_safe <= SAFE_MAX_CYCLES, f"{what}: {n_safe} cycles from detectable to safe"
    assert i_latch <= i_safe, f"{what}: outputs safe before the fault latched?"
    assert drift < DRIFT_MAX_M, f"{what}: the ram drifted {fmt_mm(drift)} after the safe state"
    assert case.ctl.proc.returncode == 1, f"{what}: the controller exited {case.ctl.proc.returncode} after a fault"
    return n_safe, drift


# ------------------------------------------------------------------------------------------------ error frames
@pytest.mark.parametrize("kind", ["bus_off", "error_passive"])
def test_error_frames_on_the_bus_latch_and_go_safe(kind, vcan_channel, start_process, tmp_path):
    import can

    cfg = _config(tmp_path, "press-hil.yaml")
    case = Case(start_process, tmp_path, vcan_channel, kind, scenario("paper-II.yaml"), 3.0, cfg)
    wait_until(lambda: case.plant_t() >= INJECT_AT_S, 120, f"plant t >= {INJECT_AT_S} s",
               procs=[case.plant, case.ctl])
    bus = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        if kind == "bus_off":
            msg = can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, is_extended_id=False,
                              data=bytes(8), dlc=8)
        else:
            data = bytearray(8)
            data[1] = CAN_ERR_CRTL_TX_PASSIVE
            data[6], data[7] = 128, 0          # the transmit error counter passed 127
            msg = can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, is_extended_id=False,
                              data=bytes(data), dlc=8)
        bus.send(msg)
    finally:
        bus.shutdown()
    case.finish()
    detect = need(case.cols, "io_error_frames", kind) > 0
    col = "fault_bus_off" if kind == "bus_off" else "fault_bus_passive"
    _judge(case, kind.replace("_", "-") + " (error frame on the bus)", detect, col)
    assert need(case.cols, "io_" + kind, kind)[-1] == 1.0


# ------------------------------------------------------------------------------------------------ the node
def _node_event_case(start_process, tmp_path, channel, tag, event) -> Case:
    """paper-II with one node event at INJECT_AT_S, run to its end."""
    case = Case(start_process, tmp_path, channel, tag, scenario("paper-II.yaml"), 3.0,
                _config(tmp_path, "press-hil.yaml"), plant_args=("--event", f"{event}@{INJECT_AT_S}"))
    case.finish()
    return case


def test_burst_of_dropped_sensor_frames_latches_feedback_lost(vcan_channel, start_process, tmp_path):
    case = _node_event_case(start_process, tmp_path, vcan_channel, "drop", "drop_sensor_frames=10")
    fresh = need(case.cols, "fb_fresh", "drop")
    _judge(case, "burst of 10 dropped sensor frames", fresh == 0, "fault_feedback_lost")
    assert read_json(case.status)["sensor_frames_dropped"] == 10


def test_permissive_input_open_latches_and_the_node_is_safe_at_once(vcan_channel, start_process, tmp_path):
    case = _node_event_case(start_process, tmp_path, vcan_channel, "permissive", "permissive_open")
    perm = need(case.cols, "io_permissive", "permissive")
    _judge(case, "permissive input (e-stop chain) open", perm == 0, "fault_permissive_lost")
    tel = case.tel
    i = int(np.argmax(tel["permissive"] == 0))
    assert tel["safe_state"][i] == 1 and tel["u_v"][i] == 0.0 and tel["holding_valve_open"][i] == 0, \
        "the node's outputs were not safe in the step the chain opened"


# ------------------------------------------------------------------------------------------------ the process
def test_jam_latches_following_error(vcan_channel, start_process, tmp_path):
    cfg = _config(tmp_path, "press-hil.yaml")
    case = Case(start_process, tmp_path, vcan_channel, "jam", _jam_scenario(tmp_path), 2.0, cfg)
    case.finish()
    import yaml

    sp = yaml.safe_load(cfg.read_text())["safety"]
    e = need(case.cols, "e_m", "jam")
    v = need(case.cols, "v1d_mps", "jam")
    lim = sp["following_error_m"] + sp["following_error_per_speed_s"] * np.abs(v)
    _judge(case, "jam (rigid obstacle at 50 mm, 50 mm/s approach)", np.abs(e) > lim, "fault_following_error")


def test_over_pressure_latches(vcan_channel, start_process, tmp_path):
    p_max = 1.0e7
    cfg = _config(tmp_path, "press-hil-op.yaml", safety={"p1_max_pa": p_max})
    case = Case(start_process, tmp_path, vcan_channel, "op", scenario("workpiece.yaml"), 4.0, cfg)
    case.finish()
    p1 = need(case.cols, "p1_pa", "over-pressure")
    _judge(case, "over-pressure (workpiece, p1 limit 10 MPa)", p1 > p_max, "fault_p1_over_pressure")


def test_overrun_storm_latches_loop_overrun(vcan_channel, start_process, tmp_path):
    """The controller is frozen (SIGSTOP) 5 x STORM_STOP_S in mid-stroke; with ``loop.overrun_fault_slots`` set
    (STORM_SLOTS: above the guest's own stalls, below the storm's) the first stop latches LOOP_OVERRUN in the
    cycle after it. The plant is in lock-step, so the press waits for the controller (the node's own
    wall-clock command timeout for a controller that stops is test_faults_hil's SIGKILL case)."""
    cfg = _config(tmp_path, "press-hil-storm.yaml", overrun_fault_slots=STORM_SLOTS)
    case = Case(start_process, tmp_path, vcan_channel, "storm", scenario("paper-II.yaml"), 3.0, cfg)
    wait_until(lambda: case.plant_t() >= INJECT_AT_S, 120, f"plant t >= {INJECT_AT_S} s", procs=[case.plant, case.ctl])
    for _ in range(5):
        signal_process(case.ctl, signal.SIGSTOP)
        time.sleep(STORM_STOP_S)
        signal_process(case.ctl, signal.SIGCONT)
        time.sleep(0.05)
    case.finish()
    missed = need(case.cols, "missed_slots", "storm")
    jump = np.diff(missed, prepend=missed[0])
    n_safe, drift = _judge(case, f"overrun storm (5 x {STORM_STOP_S * 1e3:.0f} ms SIGSTOP of the controller, "
                           f"loop.overrun_fault_slots {STORM_SLOTS})", jump >= STORM_SLOTS, "fault_loop_overrun")
    print(f"overruns {case.summary.get('overruns')}, slots skipped {case.summary.get('missed_slots')}")


def test_permissive_refuses_enable_until_it_returns(vcan_channel, start_process, tmp_path):
    """pressd on the product path: the chain opens while HOLDING -> FAULT (PERMISSIVE_LOST), outputs safe at the
    node; reset and enable refused while it is open; once it has closed, reset, enable -> HOLDING."""
    from test_daemon_hil import up_holding

    t_open = 3.0
    t_close = t_open + 10.0
    for attempt in range(1, ATTEMPTS + 1):
        rig, st, _ = up_holding(start_process, tmp_path, vcan_channel, f"p{attempt}-", "--event",
                                f"permissive_open@{t_open}", "--event", f"permissive_close@{t_close}")
        if rig.plant_status()["t_s"] < t_open - 0.5:
            break
        print(f"\nattempt {attempt}: HOLDING only at plant t = {rig.plant_status()['t_s']:.2f} s; again, later")
        rig.shutdown()
        t_open *= 2
        t_close = t_open + 10.0
    else:
        pytest.fail("pressd never reached HOLDING well before the permissive input opened")
    st = wait_until(lambda: (s := rig.status()).get("state") == "FAULT" and s, 120, "FAULT after the chain opened",
                    procs=[rig.pressd, rig.plant], poll=0.05)
    ps = rig.plant_status()
    assert ps["permissive"] is False and ps["safe_state"] and ps["u_v"] == 0.0 and not ps["holding_valve_open"], ps
    assert "PERMISSIVE_LOST" in st["faults"], st
    r_reset = rig.pressctl("reset")
    r_enable = rig.pressctl("enable")
    still_open = rig.plant_status()["t_s"] < t_close
    wait_until(lambda: rig.plant_status().get("t_s", 0) >= t_close + 0.2, 120, "the chain to close again",
               procs=[rig.pressd, rig.plant], poll=0.1)
    r_reset2 = rig.pressctl("reset")
    st2 = wait_until(lambda: (s := rig.status()).get("state") == "DISABLED" and s, 60, "DISABLED after the reset",
                     procs=[rig.pressd, rig.plant], poll=0.05)
    r_enable2 = rig.pressctl("enable")
    st3 = wait_until(lambda: (s := rig.status()).get("state") in ("HOLDING", "FAULT") and s, 60, "HOLDING again",
                     procs=[rig.pressd, rig.plant], poll=0.05)
    rig.shutdown()
    print(f"\nMATRIX | permissive open under pressd | state {st['state']} {st['faults']}; while open: reset exit "
          f"{r_reset.returncode} ({r_reset.stderr.strip()}), enable exit {r_enable.returncode} "
          f"({r_enable.stderr.strip()}); closed again: reset exit {r_reset2.returncode} -> {st2['state']}, enable "
          f"exit {r_enable2.returncode} -> {st3['state']}")
    assert still_open, "the chain closed before the refusals were checked: nothing shown"
    assert r_reset.returncode == 1 and "PERMISSIVE_LOST" in r_reset.stderr, r_reset
    assert r_enable.returncode == 1, r_enable
    assert r_reset2.returncode == 0 and r_enable2.returncode == 0 and st3["state"] == "HOLDING", (r_reset2, st3)
