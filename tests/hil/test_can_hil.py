"""HIL: CanIO (this process) against ``pressctl plant`` (another process) over a real kernel vcan channel.

Checks what the in-process ``virtual`` bus cannot: the socketcan link check at open (vcan: no bitrate, noted),
the kernel filters installed on the socket, NMT start reaching the other process, bus-paced lock-step cycles
with nothing lost, the node going safe by itself when the commands stop, and a silent (SIGSTOPped) node showing
in ``rx_missed_cycles``/``ST_STALE``. Counts are asserted, never times.
"""

from __future__ import annotations

import signal
import socket
import struct
import time

import pytest

from _procs import PRESSCTL, read_json, scenario, signal_process, stop_gently, wait_until

pytestmark = pytest.mark.hil

N_CYCLES = 1000


def _kernel_filters(sock) -> set[int]:
    raw = sock.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 16 * 8)
    return {struct.unpack_from("=II", raw, i)[0] for i in range(0, len(raw), 8)}


def test_canio_against_the_plant_process_over_vcan(vcan_channel, start_process, tmp_path):
    from presscontrol.frames import load_frame_map
    from presscontrol.io.base import ST_DEVICE_FAULT, ST_NO_NEW_DATA, ST_STALE, Feedback, IOSetupError
    from presscontrol.io.can import CanIO, CanParams

    fm = load_frame_map()
    status_path = tmp_path / "plant-status.json"
    plant = start_process(PRESSCTL, "plant", "--channel", vcan_channel, "--interface", "socketcan",
                          "--scenario", scenario("paper-II.yaml"), "--pacing", "lockstep",
                          "--lockstep-idle-s", "0.5", "--command-timeout-cycles", "5", "--duration", "600",
                          "--status-file", status_path, name="plant")
    plant.wait_for_output("READY", timeout=60)
    assert read_json(status_path)["nmt_state"] == 127  # pre-operational until NMT start

    with pytest.raises(IOSetupError) as missing:
        CanIO(fm, CanParams(interface="socketcan", channel="pcnosuch0")).open()
    assert "'pcnosuch0'" in str(missing.value)

    io = CanIO(fm, CanParams(interface="socketcan", channel=vcan_channel), pacing="bus")
    io.open()
    try:
        print(f"\n{io.describe_link()}")
        assert io.link.get("kind") == "vcan"
        assert any("no bitrate" in n for n in io.notes)
        assert _kernel_filters(io.bus.socket) == set(fm.rx_ids)

        fb = Feedback()
        fresh = faults = 0
        t0 = time.monotonic()
        for _k in range(N_CYCLES):
            io.wait_feedback(2.0)
            st = io.read(time.monotonic(), fb)
            fresh += bool(fb.fresh)
            faults += bool(st & ST_DEVICE_FAULT)
            io.write(0.0, True)
        wall = time.monotonic() - t0
        h = io.health
        print(f"{N_CYCLES} bus-paced lock-step cycles in {wall:.2f} s; health {h.as_dict()}")
        assert fresh == N_CYCLES, f"{N_CYCLES - fresh} cycles without a fresh sample"
        assert faults == 0 and h.device_state == 5
        assert h.decode_errors == 0 and h.alive_errors == 0 and h.tx_fail == 0 and h.error_frames == 0
        assert fb.valid and 0.0 < fb.x1_m < 0.25

        # the controller goes quiet: the node free-runs after 0.5 s, times out and applies its safe outputs
        x_quiet = read_json(status_path)["x1_true_m"]
        st_safe = wait_until(lambda: (s := read_json(status_path)) and s.get("timeouts") and s, 30,
                             "the plant's command timeout", procs=[plant])
        assert st_safe["safe_state"] and st_safe["u_v"] == 0.0 and not st_safe["holding_valve_open"]
        assert st_safe["frames"]["lost"] == 0, st_safe
        end = wait_until(lambda: (s := read_json(status_path)) and s["t_s"] >= st_safe["t_s"] + 0.5 and s, 30,
                         "0.5 s of plant time in the safe state", procs=[plant])
        assert abs(end["x1_true_m"] - x_quiet) < 1e-3

        # a silent node: every read without a fresh frame counts; stale once older than the 5 ms timeout
        io.read(time.monotonic(), fb)  # drain what the free-running node sent
        signal_process(plant, signal.SIGSTOP)
        try:
            time.sleep(0.05)
            io.read(time.monotonic(), fb)
            codes = []
            for _ in range(6):
                time.sleep(0.002)
                codes.append(io.read(time.monotonic(), fb))
        finally:
            signal_process(plant, signal.SIGCONT)
        assert all(c & ST_NO_NEW_DATA for c in codes) and all(c & ST_STALE for c in codes)
        assert io.health.rx_missed_cycles >= 6
    finally:
        io.close()
        stop_gently(plant)
