"""Smoke test of the HIL bus: two OS processes over a real kernel vcan channel through python-can socketcan.

The test process sends 2000 request frames at ~1 kHz (sleep-paced: UML is uniprocessor, a spin-wait would starve
the peer) plus frames with other IDs from a second socket; a separate echo process, whose kernel filter admits
only the request ID, echoes each request on the reply ID. Asserted: nothing lost, nothing reordered, and the
frames with other IDs reach neither filtered socket although an unfiltered monitor socket sees all of them.
Timing is not asserted (these VMs stall 5-100 ms); it is printed for information.

This file is also the echo peer: ``python -m test_vcan_smoke echo --channel vcan0 --stats FILE``.
Only python-can and pytest are imported, so it works while the presscontrol package is being built.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import socket
import statistics
import struct
import sys
import time

import can
import pytest

pytestmark = pytest.mark.hil

N_FRAMES = 2000
PERIOD_S = 0.001
REQ_ID = 0x100
ECHO_ID = 0x101
STOP = b"STOP"
REQ = struct.Struct("<IHH")  # sequence number, check word, spare
# IDs that the filters must keep out; the extended 0x100/0x101 would pass a filter that ignored the IDE bit
NOISE = [(0x102, False), (0x000, False), (0x7FF, False), (0x100, True), (0x101, True), (0x1FF, False)]
RCVBUF = 4 << 20


def _std_filter(can_id: int) -> list[dict]:
    return [{"can_id": can_id, "can_mask": 0x7FF, "extended": False}]


def _open(channel: str, can_filters: list[dict] | None = None) -> can.BusABC:
    bus = can.Bus(interface="socketcan", channel=channel, can_filters=can_filters)
    try:  # the kernel caps this at net.core.rmem_max (hil/run raises it to 4 MiB in the guest)
        bus.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
    except (AttributeError, OSError):
        pass
    return bus


def _send(bus: can.BusABC, msg: can.Message, stats: dict) -> None:
    """Send; on a full queue (ENOBUFS) back off and retry rather than lose the frame, counting retries."""
    for _ in range(2000):
        try:
            bus.send(msg)
            return
        except can.CanOperationError:
            stats["send_retries"] = stats.get("send_retries", 0) + 1
            time.sleep(0.001)
    raise RuntimeError(f"could not send {msg} after 2000 retries (queue full)")


def _kernel_filters(bus: can.BusABC) -> list[tuple[int, int]]:
    """The CAN_RAW_FILTER list installed in the kernel for this socket, as (can_id, can_mask) pairs."""
    raw = bus.socket.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 8 * 16)
    return [struct.unpack_from("=II", raw, i) for i in range(0, len(raw), 8)]


def _describe(msg: can.Message) -> str:
    return f"id=0x{msg.arbitration_id:X} ext={msg.is_extended_id} err={msg.is_error_frame} data={bytes(msg.data).hex()}"


# ------------------------------------------------------------------------------------------------ echo peer
def echo_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="test_vcan_smoke echo")
    ap.add_argument("role", choices=["echo"])
    ap.add_argument("--channel", required=True)
    ap.add_argument("--stats", required=True, help="JSON file written on exit")
    ap.add_argument("--idle-timeout", type=float, default=60.0)
    args = ap.parse_args(argv)

    bus = _open(args.channel, _std_filter(REQ_ID))
    stats: dict = {"received": 0, "echoed": 0, "out_of_order": 0, "unexpected": [], "first_disorder": None,
                   "kernel_filters": _kernel_filters(bus), "stopped": False}
    print("READY", flush=True)
    expected = 0
    last_rx = time.monotonic()
    try:
        while True:
            msg = bus.recv(timeout=0.5)
            if msg is None:
                if time.monotonic() - last_rx > args.idle_timeout:
                    break
                continue
            last_rx = time.monotonic()
            if msg.is_error_frame or msg.is_extended_id or msg.arbitration_id != REQ_ID:
                if len(stats["unexpected"]) < 50:
                    stats["unexpected"].append(_describe(msg))
                continue
            if bytes(msg.data) == STOP:
                stats["stopped"] = True
                break
            seq, check, _ = REQ.unpack(bytes(msg.data))
            stats["received"] += 1
            if seq != expected or check != (seq ^ 0xA5A5) & 0xFFFF:
                stats["out_of_order"] += 1
                if stats["first_disorder"] is None:
                    stats["first_disorder"] = f"expected {expected}, got {seq} (check 0x{check:04X})"
            expected = seq + 1
            _send(bus, can.Message(arbitration_id=ECHO_ID, data=msg.data, is_extended_id=False), stats)
            stats["echoed"] += 1
    finally:
        bus.shutdown()
        tmp = args.stats + ".tmp"
        with open(tmp, "w") as f:
            json.dump(stats, f)
        os.replace(tmp, args.stats)
        print("DONE", flush=True)
    return 0 if stats["stopped"] else 3


# ------------------------------------------------------------------------------------------------ tests
def test_two_processes_exchange_2000_frames_at_1khz_with_kernel_filters(vcan_channel, start_process, tmp_path):
    stats_path = tmp_path / "echo-stats.json"
    peer = start_process("test_vcan_smoke", "echo", "--channel", vcan_channel, "--stats", str(stats_path),
                         name="echo")
    ctl = _open(vcan_channel, _std_filter(ECHO_ID))             # sends requests, receives echoes only
    noise = _open(vcan_channel, _std_filter(0x7EE))             # sends the other IDs; 0x7EE is never sent
    monitor = _open(vcan_channel)                               # unfiltered: proves the noise was on the bus
    try:
        assert (ECHO_ID, 0x7FF | socket.CAN_EFF_FLAG) in _kernel_filters(ctl), \
            f"kernel filter not installed on the control socket: {_kernel_filters(ctl)}"
        assert _kernel_filters(monitor) == [(0, 0)] or _kernel_filters(monitor) == [], _kernel_filters(monitor)
        peer.wait_for_output("READY", timeout=60)

        tx_stats: dict = {}
        echoes: list[int] = []
        latency: list[float] = []
        sent_at: dict[int, float] = {}
        ctl_unexpected: list[str] = []
        mon_counts: dict[tuple[int, bool], int] = {}
        noise_sent: dict[tuple[int, bool], int] = {}
        late_resyncs = 0

        def drain() -> None:
            while (msg := ctl.recv(timeout=0)) is not None:
                if msg.is_error_frame or msg.is_extended_id or msg.arbitration_id != ECHO_ID:
                    ctl_unexpected.append(_describe(msg))
                    continue
                seq = REQ.unpack(bytes(msg.data))[0]
                echoes.append(seq)
                if seq in sent_at:
                    latency.append(msg.timestamp - sent_at.pop(seq))
            while (msg := monitor.recv(timeout=0)) is not None:
                key = (msg.arbitration_id, msg.is_extended_id)
                mon_counts[key] = mon_counts.get(key, 0) + 1

        t0 = time.monotonic()
        next_t = t0
        for seq in range(N_FRAMES):
            sent_at[seq] = time.time()
            _send(ctl, can.Message(arbitration_id=REQ_ID, is_extended_id=False,
                                   data=REQ.pack(seq, (seq ^ 0xA5A5) & 0xFFFF, 0)), tx_stats)
            if seq % 10 == 5:
                nid, ext = NOISE[(seq // 10) % len(NOISE)]
                _send(noise, can.Message(arbitration_id=nid, is_extended_id=ext, data=REQ.pack(seq, 0, 0)),
                      tx_stats)
                noise_sent[(nid, ext)] = noise_sent.get((nid, ext), 0) + 1
            drain()
            next_t += PERIOD_S
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.05:  # after a VM stall: skip the missed slots instead of bursting
                next_t = time.monotonic()
                late_resyncs += 1
        send_s = time.monotonic() - t0

        deadline = time.monotonic() + 30
        while len(echoes) < N_FRAMES and time.monotonic() < deadline:
            drain()
            time.sleep(0.005)
        _send(ctl, can.Message(arbitration_id=REQ_ID, is_extended_id=False, data=STOP), tx_stats)
        rc = peer.wait(timeout=30)
        time.sleep(0.05)
        drain()
    finally:
        for bus in (ctl, noise, monitor):
            bus.shutdown()

    assert rc == 0, peer.describe()
    stats = json.loads(stats_path.read_text())
    lat_ms = sorted(x * 1e3 for x in latency)
    print(f"\n{N_FRAMES} frames in {send_s:.2f} s ({N_FRAMES / send_s:.0f} Hz), {late_resyncs} stall resyncs, "
          f"round trip p50 {statistics.median(lat_ms):.3f} ms, max {lat_ms[-1]:.1f} ms, "
          f"send retries {tx_stats.get('send_retries', 0)} / peer {stats.get('send_retries', 0)}")

    # the peer: every request, in order, and nothing the kernel filter should have kept out
    assert stats["unexpected"] == [], f"frames with other IDs reached the filtered echo socket: {stats['unexpected']}"
    assert stats["received"] == N_FRAMES, f"echo peer received {stats['received']} of {N_FRAMES}: {stats}"
    assert stats["out_of_order"] == 0, f"requests out of order at the peer: {stats['first_disorder']}"
    assert [REQ_ID, 0x7FF | socket.CAN_EFF_FLAG] in stats["kernel_filters"], stats
    # the test process: every echo, in order, nothing else
    assert ctl_unexpected == [], f"frames with other IDs reached the filtered control socket: {ctl_unexpected[:20]}"
    missing = sorted(set(range(N_FRAMES)) - set(echoes))
    assert not missing, f"{len(missing)} echoes lost, first {missing[:20]}"
    assert echoes == list(range(N_FRAMES)), "echoes out of order or duplicated"
    # the noise really was on the bus (else the filter assertions prove nothing)
    for key, n in noise_sent.items():
        assert mon_counts.get(key, 0) == n, f"monitor saw {mon_counts.get(key, 0)} of {n} frames {key}: {mon_counts}"
    assert mon_counts.get((REQ_ID, False)) == N_FRAMES + 1, mon_counts  # + the STOP frame
    assert mon_counts.get((ECHO_ID, False)) == N_FRAMES, mon_counts


def test_opening_a_missing_channel_fails_clearly(vcan_channel, socketcan_probe):
    missing = "pcnosuch0"
    assert not os.path.exists(f"/sys/class/net/{missing}")
    with pytest.raises(OSError) as excinfo:
        can.Bus(interface="socketcan", channel=missing)
    assert excinfo.value.errno == errno.ENODEV, f"expected ENODEV (No such device), got {excinfo.value!r}"
    problem = socketcan_probe(missing)
    assert problem is not None
    assert repr(missing) in problem and "No such device" in problem and "hil/run" in problem, problem
    assert socketcan_probe(vcan_channel) is None


if __name__ == "__main__":
    sys.exit(echo_main())
