"""HIL: the daemon on the real product path, ``pressd --backend can`` against ``pressctl plant`` over vcan.

Three OS processes (plus the RT child pressd starts) on a real kernel SocketCAN channel:

* ``pressctl plant --pacing lockstep``: the simulated press as the CAN I/O node, one plant step per command
  frame, so guest stalls do not change the physics; when commands stop for ``--lockstep-idle-s`` (the
  controller died) it free-runs on the wall clock with its own command timeout, as the press would.
* ``pressd --config CFG --backend can --socket tmp/pressd.sock --record-dir tmp/rec --no-rt``; CFG is
  config/press.yaml with ``can: {interface: socketcan, channel: <vcan>}`` and the HIL loop settings:
  ``loop.pacing: bus`` (a cycle starts on the plant's sensor frame: with a lock-step plant that is the only
  pacing that works, since the plant's time only advances when a command arrives, and bus pacing is the
  loop's "device is the time base" mode), ``loop.bus_timeout_s: 0.5`` (a 5-100 ms guest stall freezes both
  processes; the shipped 2 ms would latch FEEDBACK_LOST), ``loop.spin_us: 0`` (no busy-wait on the one
  guest CPU) and ``loop.overrun_fault_slots: 1000`` (a guest stall is not a stall of the lock-step press).
  The daemon never sleeps on a timer in bus pacing, so lock-step and the daemon agree.
* ``pressctl status|enable|start|capture|reset --socket ...`` as the operator would type them; the test polls
  the same socket with its own JSON-lines client (a CLI start costs ~1 s of Python imports in the guest).

Asserted on the plant's side (its status file and per-step telemetry: the TRUE state and what the node
applied), on the daemon's status and event log, and on what ``pressctl`` printed. Counts and plant time are
asserted, never wall time (the guest stalls); the figures are printed. An attempt spoiled by a guest stall
before the action under test (the daemon latched a fault nobody caused) is started afresh, never excused.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from _procs import CONFIG, LOCKSTEP_BUS_TIMEOUT_S, LOCKSTEP_OVERRUN_FAULT_SLOTS, PRESSCTL, REPO_ROOT, fmt_mm, load_cycles, need, read_json, \
    scenario, signal_process, stop_gently, wait_until

pytestmark = pytest.mark.hil

SCENARIO = "paper-II.yaml"          # nominal press, ram starts at 125 mm
COMMAND_TIMEOUT_CYCLES = 5          # the plant node's own command timeout (free-run only)
LOCKSTEP_IDLE_S = 1.0               # plant free-runs after this much wall time without a command
CLI_TIMEOUT_S = 60.0                # one pressctl invocation (Python start-up in the guest: ~1 s)
UP_TIMEOUT_S = 90.0                 # pressd: socket, RT child, CAN open, NMT, first status, DISABLED
STATE_TIMEOUT_S = 60.0
MOVE_MM = 20.0
MOVE_SPEED_MMPS = 20.0
BUMP_MAX_V = 0.05                   # |u| jump at the enable, on the plant side
REACH_TOL_M = 50e-6                 # "reached": |true x1 - target| (0.25 % of the move)
SETTLE_MARGIN_S = 0.3               # plant time allowed after the S-curve's end to get within REACH_TOL_M
DRIFT_MAX_M = 1e-3
OBSERVE_S = 1.5                     # plant time observed after the last command (free-run, node timed out)
ATTEMPTS = 3
EMCY_P1 = 0x7302                    # CiA 301 EMCY: sensor fault, p1 (presscontrol.frames.EMCY_SENSOR + 2)
REACT_MAX_STEPS = 5                 # wire break -> outputs safe at the plant, in plant steps (1 ms each)


# ------------------------------------------------------------------------------------------------ set-up
def daemon_config(tmp_path: Path, channel: str) -> Path:
    import yaml

    doc = yaml.safe_load(CONFIG.read_text())
    doc["frame_map"] = str((CONFIG.parent / doc["frame_map"]).resolve())
    doc.setdefault("loop", {}).update(pacing="bus", bus_timeout_s=LOCKSTEP_BUS_TIMEOUT_S, spin_us=0.0,
                                      overrun_fault_slots=LOCKSTEP_OVERRUN_FAULT_SLOTS)
    doc.setdefault("can", {}).update(interface="socketcan", channel=channel)
    path = tmp_path / "press-daemon-hil.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class Rig:
    """One attempt: a lock-step plant, pressd on the same bus, and a socket client."""

    def __init__(self, start_process, tmp_path: Path, channel: str, tag: str, *plant_extra: str,
                 scenario_name: str = SCENARIO):
        self.dir = tmp_path / tag
        self.dir.mkdir()
        self.status_path = self.dir / "plant-status.json"
        self.telemetry = self.dir / "plant-telemetry.csv"
        self.sock_path = self.dir / "pressd.sock"
        self.rec = self.dir / "rec"
        self.cfg = daemon_config(self.dir, channel)
        self.plant = start_process(
            PRESSCTL, "plant", "--channel", channel, "--interface", "socketcan", "--scenario", scenario(scenario_name),
            "--pacing", "lockstep", "--lockstep-idle-s", str(LOCKSTEP_IDLE_S),
            "--command-timeout-cycles", str(COMMAND_TIMEOUT_CYCLES), "--duration", "900",
            "--status-file", self.status_path, "--status-interval-s", "0.02", "--telemetry", self.telemetry,
            *plant_extra, name=f"plant-{tag}")
        self.plant.wait_for_output("READY", timeout=60)
        wait_until(lambda: read_json(self.status_path), 30, "the plant's first status file", procs=[self.plant])
        env = {"PRESSD_SOCKET": str(self.sock_path)}
        self.pressd = start_process("presscontrol.service.daemon", "--config", self.cfg, "--backend", "can",
                                    "--socket", self.sock_path, "--record-dir", self.rec, "--no-rt",
                                    name=f"pressd-{tag}", env=env)
        self._conn = None

    # ---- the operator socket, polled by the test
    def request(self, req: dict) -> dict:
        for _ in range(2):
            try:
                if self._conn is None:
                    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                    s.settimeout(10.0)
                    s.connect(str(self.sock_path))
                    self._conn, self._buf = s, b""
                self._conn.sendall((json.dumps(req) + "\n").encode())
                while b"\n" not in self._buf:
                    d = self._conn.recv(65536)
                    if not d:
                        raise ConnectionError("pressd closed the connection")
                    self._buf += d
                line, self._buf = self._buf.split(b"\n", 1)
                return json.loads(line)
            except (OSError, ConnectionError):
                self.close()
        return {}

    def status(self) -> dict:
        return self.request({"cmd": "status"}) if self.sock_path.exists() else {}

    def close(self) -> None:
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def wait_state(self, state: str, timeout: float = STATE_TIMEOUT_S) -> dict:
        return wait_until(lambda: (s := self.status()).get("state") == state and s, timeout,
                          f"pressd state {state} (last {self.status().get('state')!r}, faults "
                          f"{self.status().get('faults')})", procs=[self.pressd, self.plant], poll=0.05)

    def plant_status(self) -> dict:
        return read_json(self.status_path) or {}

    # ---- the CLI
    def pressctl(self, *args: str, timeout: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess:
        env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
        try:
            return subprocess.run([sys.executable, "-m", PRESSCTL, *args, "--socket", str(self.sock_path)],
                                  stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout,
                                  cwd=REPO_ROOT, env=env)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"pressctl {' '.join(args)} did not finish in {timeout} s: {exc}", pytrace=False)

    def events(self) -> list[dict]:
        p = self.rec / "events.jsonl"
        out = []
        if p.exists():
            for line in p.read_text().splitlines():
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass
        return out

    def describe(self) -> str:
        return f"{self.pressd.describe()}\n{self.plant.describe()}\nplant status {self.plant_status()}"

    def shutdown(self) -> None:
        self.close()
        stop_gently(self.pressd, timeout=15)
        stop_gently(self.plant, timeout=15)


def bring_up(rig: Rig) -> dict:
    """pressd up and DISABLED, talking to the plant."""
    wait_until(lambda: rig.sock_path.exists(), UP_TIMEOUT_S, "pressd's socket", procs=[rig.pressd, rig.plant])
    st = wait_until(lambda: (s := rig.status()).get("ready") and s, UP_TIMEOUT_S, "pressd ready (RT child reporting)",
                    procs=[rig.pressd, rig.plant])
    return st


def enable(rig: Rig) -> tuple[bool, dict]:
    """``pressctl enable`` -> HOLDING; (False, status) if a fault latched first (a guest stall: spoiled)."""
    r = rig.pressctl("enable")
    if r.returncode != 0:
        st = rig.status()
        if st.get("faults"):
            return False, st
        pytest.fail(f"pressctl enable exited {r.returncode}: {r.stdout}{r.stderr}\n{rig.describe()}", pytrace=False)
    st = wait_until(lambda: (s := rig.status()).get("state") in ("HOLDING", "FAULT") and s, STATE_TIMEOUT_S,
                    "HOLDING after the enable", procs=[rig.pressd, rig.plant], poll=0.05)
    return st["state"] == "HOLDING", st


def telemetry(rig: Rig) -> dict[str, np.ndarray]:
    tel = load_cycles(rig.telemetry)
    for c in ("t_s", "x1_true_m", "u_v", "holding_valve_open", "safe_state", "commands"):
        need(tel, c, "plant telemetry")
    return tel


def gone(pid: int) -> bool:
    """The process has exited (no /proc entry, or a zombie waiting for whoever adopted it)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] in ("Z", "X")


def up_holding(start_process, tmp_path, channel, tag_prefix, *plant_extra, scenario_name=SCENARIO) -> tuple[Rig, dict, int]:
    """A rig that came up DISABLED and was enabled to HOLDING without a spurious fault (ATTEMPTS tries)."""
    for attempt in range(1, ATTEMPTS + 1):
        rig = Rig(start_process, tmp_path, channel, f"{tag_prefix}{attempt}", *plant_extra, scenario_name=scenario_name)
        bring_up(rig)
        ok, st = enable(rig)
        if ok:
            return rig, st, attempt
        print(f"\nattempt {attempt}: pressd latched {st.get('faults')} before/at the enable (a guest stall, nothing "
              f"was done to the bus); starting again")
        rig.shutdown()
    pytest.fail(f"in {ATTEMPTS} attempts pressd never reached HOLDING without a fault")


# ------------------------------------------------------------------------------------------------ tests
def test_pressd_over_can_comes_up_disabled_enables_bumpless_moves_and_captures(vcan_channel, start_process, tmp_path):
    from presscontrol.params import Move
    from presscontrol.service.settings import load_daemon_config
    from presscontrol.trajectory import MovesTrajectory

    for attempt in range(1, ATTEMPTS + 1):
        rig = Rig(start_process, tmp_path, vcan_channel, f"a{attempt}")
        bring_up(rig)
        # ---- 1. DISABLED, valve null, holding valve closed (the CLI's view and the plant's)
        r = rig.pressctl("status", "--json")
        assert r.returncode == 0, f"pressctl status: {r.stdout}{r.stderr}"
        st = json.loads(r.stdout)
        assert st["state"] == "DISABLED" and st["faults"] == [] and st["backend"] == "can", st
        assert st["u_v"] == 0.0 and not st["holding_valve_open"], st
        c0 = rig.plant_status().get("commands", 0)
        ps = wait_until(lambda rig=rig, c0=c0: (p := rig.plant_status()).get("commands", 0) > c0 + 20 and p, 30,
                        "commands from pressd at the plant", procs=[rig.pressd, rig.plant])
        assert ps["u_v"] == 0.0 and ps["holding_valve_open"] is False and ps["nmt_state"] == 5 and not ps["safe_state"], ps
        print(f"\nattempt {attempt}: pressd up: DISABLED, x1 {fmt_mm(st['x1_m'])}; plant: {ps['commands']} commands, "
              f"u_v {ps['u_v']} V, holding_valve_open {ps['holding_valve_open']}, operational, not in its own safe state")

        # ---- 2. enable -> HOLDING, bumpless
        ok, st = enable(rig)
        if ok:
            break
        print(f"attempt {attempt}: pressd latched {st.get('faults')} at the enable (a guest stall); starting again")
        rig.shutdown()
    else:
        pytest.fail(f"in {ATTEMPTS} attempts pressd never reached HOLDING without a fault")
    x_hold = wait_until(lambda rig=rig, c0=c0: (p := rig.plant_status()).get("holding_valve_open") and p, 30, "the holding valve open at the "
                        "plant", procs=[rig.pressd, rig.plant])["x1_true_m"]
    time.sleep(0.5)

    # ---- 3. a 20 mm move, up (toward smaller x)
    x_hold = rig.plant_status()["x1_true_m"]
    target_mm = round(x_hold * 1e3 - MOVE_MM, 3)
    target_m = target_mm * 1e-3
    cfg, sp = load_daemon_config(rig.cfg)
    traj = MovesTrajectory(x_hold, [Move(to_m=target_m, v_max_mps=MOVE_SPEED_MMPS * 1e-3,
                                         a_max_mps2=sp.move_accel_mps2, j_max_mps3=sp.move_jerk_mps3, dwell_s=0.0)])
    t_before = rig.plant_status()["t_s"]
    r = rig.pressctl("start", "--to", f"{target_mm}", "--speed", f"{MOVE_SPEED_MMPS}")
    assert r.returncode == 0, f"pressctl start: {r.stdout}{r.stderr}\n{rig.describe()}"
    wait_until(lambda: abs(rig.plant_status().get("x1_true_m", 1.0) - target_m) < REACH_TOL_M
               and rig.status().get("state") == "HOLDING", 120, f"the ram at {target_mm} mm and HOLDING",
               procs=[rig.pressd, rig.plant], poll=0.05)
    # hold for more plant (= loop) time than the capture spans, so that it shows the ram at rest at the target
    t_held = rig.plant_status()["t_s"]
    wait_until(lambda: rig.plant_status().get("t_s", 0) >= t_held + 1.2, 60, "1.2 s of plant time holding",
               procs=[rig.pressd, rig.plant], poll=0.05)
    st = rig.status()
    assert st["state"] == "HOLDING" and not st["faults"], st
    assert abs(st["target_m"] - target_m) < 1e-9, st

    # ---- 4. capture
    r = rig.pressctl("capture", "--seconds", "1")
    assert r.returncode == 0, f"pressctl capture: {r.stdout}{r.stderr}"
    path = Path(r.stdout.strip().splitlines()[0])
    assert path.exists() and path.parent == rig.rec, (path, r.stdout, r.stderr)
    cap = load_cycles(path)
    ct = need(cap, "t_s", "capture")
    cx = need(cap, "x1_m", "capture")
    need(cap, "u_v", "capture")
    span = ct[-1] - ct[0]
    print(f"capture {path.name}: {len(ct)} rows, t_s {ct[0]:.3f} .. {ct[-1]:.3f} s ({span:.3f} s), {len(cap)} columns, "
          f"x1 {fmt_mm(float(cx.min()))} .. {fmt_mm(float(cx.max()))}; {r.stderr.strip()}")
    assert 0.95 <= span <= 1.01 and 950 <= len(ct) <= 1010, (span, len(ct))
    assert np.all(np.abs(cx - target_m) < 5 * REACH_TOL_M), "the capture's position is not the held target"
    assert np.all(np.diff(ct) > 0), "capture rows not contiguous"
    rig.shutdown()
    assert rig.pressd.proc.returncode == 0, rig.pressd.describe()

    # ---- the plant's per-step record (complete once the plant has stopped): the enable and the move
    tel = telemetry(rig)
    t, x, u, hold = tel["t_s"], tel["x1_true_m"], tel["u_v"], tel["holding_valve_open"]
    i_en = int(np.argmax(hold > 0))
    assert hold[i_en] > 0 and i_en > 0, "the plant never saw the holding valve open"
    win = slice(i_en, min(i_en + 50, len(u)))
    jump = abs(u[i_en] - u[i_en - 1])
    du_max = float(np.max(np.abs(np.diff(u[i_en - 1:win.stop]))))
    dx_en = float(np.max(np.abs(x[win] - x[i_en - 1])))
    print(f"enable: at plant t = {t[i_en]:.3f} s u {u[i_en - 1]:.4f} -> {u[i_en]:.4f} V (jump {jump:.4f} V), "
          f"max |du| over the next 50 steps {du_max:.4f} V, max |u| {np.max(np.abs(u[win])):.4f} V, ram moved "
          f"{fmt_mm(dx_en)}")
    assert u[i_en - 1] == 0.0, "the valve was not at null before the enable"
    assert jump < BUMP_MAX_V and du_max < BUMP_MAX_V, f"the enable was not bumpless: jump {jump} V, max |du| {du_max} V"

    i_b = int(np.searchsorted(t, t_before))
    moving = np.flatnonzero(np.abs(x[i_b:] - x_hold) > 20e-6)
    assert moving.size, "the ram never moved"
    i0 = i_b + int(moving[0])
    # the onset (20 um) lags the S-curve's start by (6 * 20 um / j)^(1/3) = 23 ms: add it to the elapsed time
    onset_lag = (6 * 20e-6 / sp.move_jerk_mps3) ** (1 / 3)
    err = np.abs(x - target_m)
    # judged while pressd held it (the holding valve open by its command): after the shutdown's safe output the
    # ram sinks with the valve at null, and a plant left without commands for LOCKSTEP_IDLE_S (a slow shutdown
    # on a loaded machine) free-runs on the wall clock, which CI saw as "did not stay within tolerance"
    i_end = int(np.flatnonzero(hold > 0)[-1]) + 1
    outside = np.flatnonzero(err[i0:i_end] >= REACH_TOL_M)
    i_reach = i0 + int(outside[-1]) + 1
    assert i_reach < i_end, "the ram did not stay within tolerance of the target while held"
    assert t[i_end - 1] - t[i_reach] >= 1.2, "held at the target for less than the 1.2 s waited for"
    elapsed = t[i_reach] - t[i0] + onset_lag
    overshoot = float(np.max(target_m - x[i0:])) if np.any(x[i0:] < target_m) else 0.0
    v_peak = float(np.max(np.abs(tel["x2_true_mps"][i0:i_reach]))) if "x2_true_mps" in tel else float("nan")
    print(f"move {fmt_mm(x_hold)} -> {target_mm:.3f} mm at {MOVE_SPEED_MMPS} mm/s: S-curve {traj.duration_s:.3f} s; "
          f"true x1 within {REACH_TOL_M * 1e6:.0f} um for good {elapsed:.3f} s of plant time after the start "
          f"(bound {traj.duration_s + SETTLE_MARGIN_S:.3f} s), peak speed {v_peak * 1e3:.2f} mm/s, overshoot "
          f"{overshoot * 1e6:.1f} um, error at the end {(x[-1] - target_m) * 1e6:.1f} um; daemon x1 "
          f"{fmt_mm(st['x1_m'])}, target {fmt_mm(st['target_m'])}")
    assert elapsed <= traj.duration_s + SETTLE_MARGIN_S, \
        f"the ram took {elapsed:.3f} s to settle at the target (S-curve {traj.duration_s:.3f} s + {SETTLE_MARGIN_S} s)"
    assert v_peak <= 1.2 * MOVE_SPEED_MMPS * 1e-3, f"peak speed {v_peak * 1e3:.2f} mm/s for a {MOVE_SPEED_MMPS} mm/s move"


def test_sigkill_supervisor_while_holding_rt_child_goes_safe_and_exits(vcan_channel, start_process, tmp_path):
    rig, st, attempt = up_holding(start_process, tmp_path, vcan_channel, "k")
    time.sleep(0.3)
    st = rig.status()
    assert st["state"] == "HOLDING" and not st["faults"], st
    rt_pid = int(st["rt_pid"])
    ps = rig.plant_status()
    assert ps["holding_valve_open"] is True, ps
    signal_process(rig.pressd, signal.SIGKILL)
    t_kill = time.monotonic()
    wait_until(lambda: rig.pressd.proc.poll() is not None, 10, "the supervisor to die")
    wait_until(lambda: gone(rt_pid), 30, f"the RT child (pid {rt_pid}) to exit after the supervisor's SIGKILL")
    rt_exit_s = time.monotonic() - t_kill
    ring = Path(f"/dev/shm/pressd-{rig.pressd.proc.pid}-{rt_pid}")
    wait_until(lambda: not ring.exists(), 10, f"the RT child's capture ring {ring} to be unlinked")
    # the plant: commands stop; it free-runs after LOCKSTEP_IDLE_S; observe OBSERVE_S of plant time after that
    def commands_stopped():
        c = rig.plant_status().get("commands")
        time.sleep(0.3)
        p = rig.plant_status()
        return p if c is not None and p.get("commands") == c else None
    quiet = wait_until(commands_stopped, 30, "the commands to stop", procs=[rig.plant])
    n_cmd = quiet["commands"]
    wait_until(lambda: rig.plant_status().get("t_s", 0) >= quiet["t_s"] + OBSERVE_S + 0.1, 60,
               f"{OBSERVE_S} s of plant time after the last command", procs=[rig.plant])
    rc = stop_gently(rig.plant)
    assert rc == 0, rig.plant.describe()
    tel = telemetry(rig)
    t, x, u, hold, safe, cmds = (tel[c] for c in ("t_s", "x1_true_m", "u_v", "holding_valve_open", "safe_state", "commands"))
    i_last = int(np.argmax(cmds == cmds[-1]))    # the step run on the last command
    t_end = t[i_last] + OBSERVE_S
    # the last commands: valve null, holding valve closed, applied as COMMANDS (the node not yet in its own safe state)
    tail = np.flatnonzero((hold > 0) & (safe == 0))
    assert tail.size, "the holding valve was never open by command"
    i_hold_last = int(tail[-1])
    safe_cmds = int(cmds[i_last] - cmds[i_hold_last])
    assert safe_cmds >= 1, "no safe command arrived after the last closed-loop command: the RT child died silent"
    assert u[i_last] == 0.0 and hold[i_last] == 0 and safe[i_last] == 0, \
        (f"the last command the plant applied was not the RT child's safe output: u {u[i_last]} V, hold "
         f"{hold[i_last]}, node safe state {safe[i_last]}")
    assert np.all(u[i_hold_last + 1:] == 0.0) and np.all(hold[i_hold_last + 1:] == 0), \
        "valve not null / holding valve open after the safe command"
    i_end = int(np.searchsorted(t, t_end))
    assert i_end < len(t), f"telemetry ends {t[-1] - t[i_last]:.3f} s after the last command"
    excursion = float(np.max(np.abs(x[i_last:i_end + 1] - x[i_last])))
    drift = abs(x[i_end] - x[i_last])
    err = rig.pressd.stderr()
    lost = [json.loads(line) for line in err.splitlines() if '"supervisor_lost"' in line]
    print(f"\nattempt {attempt}: SIGKILL supervisor while HOLDING at {fmt_mm(st['x1_m'])}; RT child {rt_pid} gone "
          f"{rt_exit_s:.2f} s wall later; {safe_cmds} safe command(s) (u 0 V, holding closed) after the last "
          f"closed-loop one, {n_cmd} commands in all; the node timed out {rig.plant_status().get('timeouts')}x in "
          f"free-run; drift {fmt_mm(drift)} over {t[i_end] - t[i_last]:.2f} s of plant time (max excursion "
          f"{fmt_mm(excursion)}); RT child said {lost}")
    assert lost and lost[-1]["last_u_v"] == 0.0 and lost[-1]["last_holding_valve_open"] is False, err[-3000:]
    assert excursion < DRIFT_MAX_M, f"the ram drifted {fmt_mm(excursion)} after the safe state"


def test_plant_wire_break_latches_transducer_fault_goes_safe_and_reset_is_refused(vcan_channel, start_process,
                                                                                 tmp_path):
    fault_t = 3.0                   # plant time; the enable is done by ~0.5 s
    for attempt in range(1, ATTEMPTS + 1):
        rig, st, a = up_holding(start_process, tmp_path, vcan_channel, f"f{attempt}-",
                                "--fault", f"p1_wire_break@{fault_t}")
        t_hold = rig.plant_status()["t_s"]
        if t_hold < fault_t - 0.5:
            break
        print(f"\nattempt {attempt}: HOLDING only at plant t = {t_hold:.2f} s, the fault at {fault_t} s would come "
              f"too soon; starting again with a later fault")
        rig.shutdown()
        fault_t *= 2
    else:
        pytest.fail("pressd never reached HOLDING well before the fault")
    st = wait_until(lambda: (s := rig.status()).get("state") == "FAULT" and s, 120,
                    f"FAULT after the plant's wire break at plant t = {fault_t} s", procs=[rig.pressd, rig.plant],
                    poll=0.05)
    wait_until(lambda: any(e.get("event") in ("capture_written", "capture_failed") for e in rig.events()), 60,
               "the fault capture (capture_post_s after the latch)", procs=[rig.pressd, rig.plant], poll=0.1)
    r = rig.pressctl("status", "--json")
    assert r.returncode == 0, r.stderr
    st = json.loads(r.stdout)
    r_reset = rig.pressctl("reset")
    st2 = rig.status()
    ev = rig.events()
    latched = [e for e in ev if e.get("event") == "fault_latched"]
    captures = [e for e in ev if e.get("event") == "capture_written" and e.get("faults")]
    ps = rig.plant_status()
    rig.shutdown()
    tel = telemetry(rig)
    t, u, hold, _safe = tel["t_s"], tel["u_v"], tel["holding_valve_open"], tel["safe_state"]
    i_f = int(np.searchsorted(t, fault_t - 1e-9))      # the first step with the wire broken
    assert i_f < len(t) and hold[i_f - 1] > 0, f"the holding valve was not open when the wire broke (step {i_f})"
    open_after = np.flatnonzero(hold[i_f:] > 0)
    steps_open = int(open_after[-1]) + 1 if open_after.size else 0
    nonnull = np.flatnonzero(u[i_f:] != 0.0)
    steps_u = int(nonnull[-1]) + 1 if nonnull.size else 0
    emcy = int(st.get("io_emcy_code") or 0)
    print(f"\nattempt {attempt}: wire break at plant t = {fault_t} s (HOLDING from t = {t_hold:.2f} s): state "
          f"{st['state']}, faults {st['faults']}, present {st['active_faults']}, io_emcy_code 0x{emcy:04X}, p1 "
          f"reading {st['p1_pa']:.0f} Pa; event log fault_latched {[e.get('faults') for e in latched]}, fault "
          f"captures {[Path(e['path']).name for e in captures]}; plant: u {ps['u_v']} V, holding_valve_open {ps['holding_valve_open']}, "
          f"node safe state {ps['safe_state']}, faults {ps['faults']}; after the break the holding valve stayed open "
          f"{steps_open} and the valve off null {steps_u} plant steps; reset: exit {r_reset.returncode}, "
          f"{r_reset.stderr.strip() or r_reset.stdout.strip()}")
    # over CAN the node's own wire-break detection (EMCY 0x7302, status bit) is what reaches pressd: the p1
    # value on the wire is clamped to 0 Pa by the frame's uint16 range, a plausible pressure; the safety
    # monitor maps the node's sensor EMCY to the transducer it names (safety.p1_emcy_code)
    assert "DEVICE_FAULT" in st["faults"], f"the node's sensor EMCY did not latch a fault: {st['faults']}"
    assert "P1_TRANSDUCER" in st["faults"], f"the failed transducer is not named: {st['faults']}"
    assert emcy == EMCY_P1, f"status io_emcy_code 0x{emcy:04X}, expected 0x{EMCY_P1:04X} (p1 sensor)"
    assert latched and any("P1_TRANSDUCER" in (e.get("faults") or []) for e in latched), ev
    assert captures, f"no fault capture written: {ev}"
    assert st["u_v"] == 0.0 and not st["holding_valve_open"], st
    assert ps["u_v"] == 0.0 and ps["holding_valve_open"] is False and not ps["safe_state"], \
        f"the plant does not apply pressd's safe command (valve null, holding closed): {ps}"
    assert steps_open <= REACT_MAX_STEPS and steps_u <= REACT_MAX_STEPS, \
        f"outputs not safe {max(steps_open, steps_u)} plant steps after the wire break (limit {REACT_MAX_STEPS})"
    assert r_reset.returncode == 1 and "P1_TRANSDUCER" in r_reset.stderr, \
        f"reset while the wire is broken: exit {r_reset.returncode} {r_reset.stdout} {r_reset.stderr}"
    assert st2["state"] == "FAULT" and st2["faults"], st2


# ------------------------------------------------------------------------------------------------ press cycles
CYCLE_SCENARIO = "press-cycle.yaml"   # nominal press, a 2e7 N/m part at 120 mm, the ram at 20 mm
CYCLE_WALL_S = 600.0                  # one press cycle (~7 s of plant time) in a loaded guest
HOLD_FAULT_IN_CYCLE_S = 5.0           # plant time from the cycle's start to the wire break: mid-hold with a 3 s dwell
FAULT_AT_S = 40.0                     # plant time of the wire break (the first cycle is done long before)


def _hil_recipe(path: Path) -> Path:
    """The shipped recipe with a 3 s dwell (a wide target for a fault at a plant time) and its cycle-time limit
    2 s longer to match."""
    text = (REPO_ROOT / "config" / "recipes" / "press-50kN.yaml").read_text()
    text = text.replace("press_config: ../press.yaml", f"press_config: {REPO_ROOT / 'config' / 'press.yaml'}")
    for old, new in (("    dwell_s: 1.0 ", "    dwell_s: 3.0 "), ("      max: 8.0 ", "      max: 10.0 ")):
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


def test_press_cycle_through_pressd_over_can_stored_and_a_fault_in_the_hold_goes_safe(vcan_channel, start_process,
                                                                                     tmp_path):
    """``pressctl cycle --wait`` through pressd --backend can against the lock-step plant of press-cycle.yaml:
    every step, the part in <record dir>/results.sqlite; then a second cycle with the plant's p1 wire break
    (at a plant time chosen to fall into its hold): FAULT, outputs safe at the plant, the part NOK and stored."""
    from presscontrol.cycle.store import ResultStore

    recipe = _hil_recipe(tmp_path / "recipe-hil.yaml")
    for attempt in range(1, ATTEMPTS + 1):
        rig, st, _ = up_holding(start_process, tmp_path, vcan_channel, f"c{attempt}-",
                                "--fault", f"p1_wire_break@{FAULT_AT_S}", scenario_name=CYCLE_SCENARIO)
        r = rig.pressctl("cycle", "--recipe", str(recipe), "--part-id", "HIL-1", "--wait", timeout=CYCLE_WALL_S)
        st = rig.status()
        t_plant = rig.plant_status().get("t_s", 0.0)
        if st.get("faults") or t_plant > FAULT_AT_S - HOLD_FAULT_IN_CYCLE_S - 1.0:
            print(f"\nattempt {attempt}: first cycle spoiled (faults {st.get('faults')}, plant t {t_plant:.1f} s); again")
            rig.shutdown()
            continue
        first = dict(rc=r.returncode, out=r.stdout, err=r.stderr[-2000:])
        # the second cycle, started so that the wire break falls into its hold
        wait_until(lambda rig=rig: rig.plant_status().get("t_s", 0.0) >= FAULT_AT_S - HOLD_FAULT_IN_CYCLE_S, CYCLE_WALL_S,
                   "the plant time to start the second cycle", procs=[rig.pressd, rig.plant], poll=0.01)
        rep = rig.request({"cmd": "cycle", "recipe": str(recipe), "part_id": "HIL-2"})
        assert rep.get("ok"), rep
        st = wait_until(lambda rig=rig: (s := rig.status()).get("state") == "FAULT" and s, CYCLE_WALL_S,
                        "FAULT after the wire break", procs=[rig.pressd, rig.plant], poll=0.05)
        wait_until(lambda rig=rig: rig.status().get("results", {}).get("stored", 0) + rig.status().get("results", {}).get("failed", 0) >= 2,
                   120, "the faulted part's result", procs=[rig.pressd, rig.plant], poll=0.1)
        st = rig.status()
        ps = rig.plant_status()
        rig.shutdown()
        with ResultStore(rig.rec / "results.sqlite") as db:
            parts = db.parts()
            curve1 = db.curve(parts[0]["cycle"]) if parts else None
        names2 = [s["name"] for s in parts[1]["steps"]] if len(parts) > 1 else []
        if len(parts) > 1 and "hold" not in names2:
            print(f"\nattempt {attempt}: the wire break came before the hold (steps {names2}); again")
            continue
        break
    else:
        pytest.fail(f"in {ATTEMPTS} attempts no run had both cycles unspoiled")
    p1, p2 = parts[0], parts[1]
    print(f"\nattempt {attempt}: cycle 1 {p1['result']} ({p1['nok_reason'] or '-'}), peak {p1['peak_force_n']:.0f} N, "
          f"hold mean {p1['hold_force_mean_n']:.0f} N, cycle time {p1['cycle_time_s']:.2f} s, {len(curve1['x_m'])} curve "
          f"points; pressctl exit {first['rc']}: {first['out'].strip()}; cycle 2 {p2['result']} ({p2['nok_reason']}), "
          f"steps {names2}; pressd {st['state']} {st['faults']}; plant u {ps['u_v']} V holding_valve_open {ps['holding_valve_open']}")
    assert first["rc"] in (0, 1) and "stored as cycle 1" in first["out"], first
    assert [s["name"] for s in p1["steps"]] == ["approach", "press", "hold", "decompress", "return"], p1["steps"]
    assert p1["part_id"] == "HIL-1" and abs(p1["peak_force_n"] - 5e4) < 2500.0 and len(curve1["x_m"]) > 1000
    # lock-step: the plant's time is the loop's, guest stalls do not change the physics, so the part is good
    assert p1["result"] == "ok" and first["rc"] == 0, p1
    assert abs(p1["hold_force_mean_n"] - 5e4) < 500.0
    assert p2["part_id"] == "HIL-2" and p2["result"] == "nok" and p2["nok_reason"], p2
    assert "P1_TRANSDUCER" in st["faults"], st["faults"]
    assert st["u_v"] == 0.0 and not st["holding_valve_open"], st
    assert ps["u_v"] == 0.0 and ps["holding_valve_open"] is False, f"the plant does not apply the safe command: {ps}"
