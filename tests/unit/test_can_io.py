"""CanIO on python-can's in-process ``virtual`` interface: decoding, newest sample per ID, ages, freshness,
error frames (linux/can/error.h), decode errors, failed sends, SYNC in timer pacing, NMT start, link checks."""

from __future__ import annotations

import itertools
import json
import math
import time

import can
import pytest

from presscontrol import frames as F
from presscontrol.io import can as C
from presscontrol.io.base import (
    ST_BUS_ERROR,
    ST_CLOSED,
    ST_DECODE_ERROR,
    ST_DEVICE_FAULT,
    ST_NO_NEW_DATA,
    ST_STALE,
    ST_TX_FAILED,
    Feedback,
    IOSetupError,
)

_ids = itertools.count()
FM = F.load_frame_map()
SENS = FM.by_name["tpdo1_sensors"]
STATUS = FM.by_name["tpdo2_status"]
HB = FM.service("heartbeat")
EMCY = FM.service("emcy")


@pytest.fixture
def rig():
    """(io, device bus) on a fresh virtual channel; the io is open."""
    channel = f"test_can_io_{next(_ids)}"
    dev = can.Bus(interface="virtual", channel=channel)
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel=channel), pacing="timer")
    io.open()
    yield io, dev
    io.close()
    dev.shutdown()


def sensor_msg(x1=0.1, p1=5e6, p2=2e6, timestamp=None):
    m = can.Message(arbitration_id=SENS.id, is_extended_id=False,
                    data=SENS.codec.encode({"x1_m": x1, "p1_pa": p1, "p2_pa": p2}))
    return m


def drain(bus):
    out = []
    while (m := bus.recv(timeout=0)) is not None:
        out.append(m)
    return out


def err_frame(cls, data=(0,) * 8):
    return can.Message(arbitration_id=cls, is_error_frame=True, is_extended_id=False, data=bytes(data), dlc=8)


# ------------------------------------------------------------------------------------------------ open


def test_open_sends_nmt_start_to_the_node(rig):
    io, dev = rig
    msgs = drain(dev)
    assert [(m.arbitration_id, bytes(m.data)) for m in msgs] == [(0x000, bytes([F.NMT_START, 0x10]))]


def test_node_id_must_match_the_frame_map():
    from presscontrol.errors import ConfigError

    with pytest.raises(ConfigError) as e:
        C.CanIO(FM, C.CanParams(interface="virtual", channel="x", node_id=0x11))
    assert "node_id: got 17" in str(e.value) and "0x10" in str(e.value)


def test_read_before_open_is_closed_not_an_exception():
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel=f"test_can_io_{next(_ids)}"))
    fb = Feedback()
    assert io.read(0.0, fb) == ST_CLOSED | ST_NO_NEW_DATA
    assert io.write(0.0, False) & ST_CLOSED
    assert not io.wait_feedback(0.0)


def test_socketcan_open_of_a_missing_channel_is_a_clear_setup_error():
    io = C.CanIO(FM, C.CanParams(interface="socketcan", channel="pcnosuch0"))
    with pytest.raises(IOSetupError) as e:
        io.open()
    text = str(e.value)
    assert "'pcnosuch0'" in text and "ip link" in text


def test_socketcan_open_without_link_check_still_names_the_channel(monkeypatch):
    def refuse(**kw):
        raise OSError(19, "No such device")

    monkeypatch.setattr(can, "Bus", refuse)
    io = C.CanIO(FM, C.CanParams(interface="socketcan", channel="pcnosuch0", check_link=False))
    with pytest.raises(IOSetupError) as e:
        io.open()
    assert "CAN channel 'pcnosuch0' (socketcan): cannot open it" in str(e.value)
    assert "No such device" in str(e.value)


# ------------------------------------------------------------------------------------------------ link check


def _ip(kind="can", up=True, state="ERROR-ACTIVE", bitrate=1000000, txqlen=1000, restart_ms=100):
    link = {"ifname": "can0", "flags": ["NOARP", "UP", "LOWER_UP"] if up else ["NOARP"], "link_type": "can",
            "operstate": "UP" if up else "DOWN", "txqlen": txqlen, "linkinfo": {"info_kind": kind}}
    if kind == "can":
        link["linkinfo"]["info_data"] = {"state": state, "restart_ms": restart_ms,
                                         "bittiming": {"bitrate": bitrate, "sample_point": "0.875"}}
    if kind == "vcan":
        link["operstate"] = "UNKNOWN"
    return json.dumps([link])


def test_link_check_accepts_a_can_link_at_the_right_bitrate():
    info = C.check_socketcan_link("can0", 1_000_000, ip_json=_ip())
    assert info["bitrate"] == 1000000 and info["state"] == "UP" and info["notes"] == []


def test_link_check_refuses_the_wrong_bitrate_with_the_fix():
    with pytest.raises(IOSetupError) as e:
        C.check_socketcan_link("can0", 1_000_000, ip_json=_ip(bitrate=500000))
    assert "runs at 500000 bit/s, the frame map needs 1000000" in str(e.value)
    assert "bitrate 1000000" in str(e.value)


def test_link_check_refuses_down_and_bus_off():
    with pytest.raises(IOSetupError, match="is down"):
        C.check_socketcan_link("can0", 1_000_000, ip_json=_ip(up=False))
    with pytest.raises(IOSetupError, match="bus-off"):
        C.check_socketcan_link("can0", 1_000_000, ip_json=_ip(state="BUS-OFF"))


def test_link_check_on_vcan_notes_that_there_is_no_bitrate():
    info = C.check_socketcan_link("vcan0", 1_000_000, ip_json=_ip(kind="vcan", txqlen=10))
    assert info["kind"] == "vcan"
    assert any("no bitrate to check" in n for n in info["notes"])
    assert any("txqueuelen 10" in n for n in info["notes"])


def test_link_check_notes_no_automatic_restart():
    info = C.check_socketcan_link("can0", 1_000_000, ip_json=_ip(restart_ms=0))
    assert any("restart-ms 0" in n for n in info["notes"])


# ------------------------------------------------------------------------------------------------ read


def test_read_decodes_the_sensor_frame_in_si_units(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(sensor_msg(0.1234567, 10e6, 5e6))
    st = io.read(100.0, fb)
    assert not st & ST_NO_NEW_DATA
    assert fb.fresh and fb.valid and fb.seq == 1
    assert (fb.x1_m, fb.p1_pa, fb.p2_pa) == pytest.approx((0.1234567, 10e6, 5e6))
    assert io.health.rx_frames == 1 and io.health.rx_missed_cycles == 0
    assert io.health.device_state == F.STATE_OPERATIONAL  # a PDO implies operational


def test_newest_sample_per_id_wins_and_each_frame_counts(rig):
    io, dev = rig
    fb = Feedback()
    for x in (0.01, 0.02, 0.03):
        dev.send(sensor_msg(x))
    io.read(1.0, fb)
    assert fb.x1_m == pytest.approx(0.03)
    assert fb.seq == 3  # seq counts the samples the device sent, not the reads (bus-paced time base)
    assert io.health.rx_frames == 3
    dev.send(sensor_msg(0.04))
    io.read(1.001, fb)
    assert fb.seq == 4


def test_age_comes_from_the_receive_timestamp_on_the_callers_clock(rig):
    io, dev = rig
    fb = Feedback()
    msg = sensor_msg()
    dev.send(msg)
    # make the queued copy 3 ms old (virtual stamps frames with time.time() at send)
    queued = io.bus.queue.queue[0]
    queued.timestamp = time.time() - 0.003
    io.read(50.0, fb)
    assert 0.003 <= fb.age_s < 0.5
    assert fb.stamp_s == pytest.approx(50.0 - fb.age_s)
    # later reads without a new frame: the age grows with the caller's clock
    st = io.read(50.010, fb)
    assert st & ST_NO_NEW_DATA and not fb.fresh
    assert fb.age_s == pytest.approx(0.010 + (50.0 - fb.stamp_s), abs=1e-9)
    assert io.health.sensor_age_s == fb.age_s


def test_silent_plant_shows_in_missed_cycles_then_stale(rig, monkeypatch):
    io, dev = rig
    fb = Feedback()
    # the sample's age counts its transport delay (wall time from the bus's stamp to the read): frozen here, so
    # that a loaded machine holding this process back between send and read cannot age the sample by itself
    # (seen: stale one cycle early, 'assert not (3 & 2)')
    monkeypatch.setattr(C.time, "time", lambda: 1000.0)
    dev.send(sensor_msg())
    t = 10.0
    io.read(t, fb)
    codes = []
    for k in range(1, 7):
        codes.append(io.read(t + k * 0.001, fb))
        assert io.health.rx_missed_cycles == k
    assert all(c & ST_NO_NEW_DATA for c in codes)
    # the sensor frame's timeout is 5 ms: stale from the 6th missed 1 ms cycle (age > 5 ms)
    assert not codes[3] & ST_STALE and codes[5] & ST_STALE
    dev.send(sensor_msg())
    st = io.read(t + 0.0075, fb)
    assert fb.fresh and not st & (ST_STALE | ST_NO_NEW_DATA) and io.health.rx_missed_cycles == 0


def test_never_any_sample_is_not_valid_and_age_infinite(rig):
    io, _ = rig
    fb = Feedback()
    st = io.read(1.0, fb)
    assert st & ST_NO_NEW_DATA and st & ST_STALE
    assert not fb.valid and math.isinf(fb.age_s)


def test_wrong_dlc_is_dropped_and_counted_and_the_good_sample_kept(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(sensor_msg(0.05))
    dev.send(can.Message(arbitration_id=SENS.id, is_extended_id=False, data=b"\x01\x02\x03"))
    st = io.read(1.0, fb)
    assert st & ST_DECODE_ERROR
    assert io.health.decode_errors == 1 and fb.x1_m == pytest.approx(0.05)
    assert not io.read(1.001, fb) & ST_DECODE_ERROR  # reported in the read that saw it


def test_unknown_ids_extended_and_remote_frames_are_ignored(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)))
    dev.send(can.Message(arbitration_id=SENS.id, is_extended_id=True, data=bytes(8)))
    dev.send(can.Message(arbitration_id=SENS.id, is_extended_id=False, is_remote_frame=True, dlc=8))
    st = io.read(1.0, fb)
    assert st & ST_NO_NEW_DATA and io.health.rx_frames == 0 and io.health.decode_errors == 0


def test_kernel_filters_cover_the_rx_ids():
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel="unused"))
    assert {f["can_id"] for f in io.can_filters()} == set(FM.rx_ids)
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in io.can_filters())


def test_heartbeat_and_emcy_into_health(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(can.Message(arbitration_id=HB.id, is_extended_id=False, data=bytes([127])))
    st = io.read(1.0, fb)
    assert io.health.device_state == 127 and st & ST_DEVICE_FAULT
    assert io.health.heartbeat_age_s >= 0.0
    dev.send(can.Message(arbitration_id=HB.id, is_extended_id=False, data=bytes([5])))
    assert not io.read(1.1, fb) & ST_DEVICE_FAULT
    dev.send(can.Message(arbitration_id=EMCY.id, is_extended_id=False,
                         data=EMCY.codec.encode({"emcy_code": 0x7301, "emcy_register": 0x81})))
    st = io.read(1.2, fb)
    assert st & ST_DEVICE_FAULT and io.health.emcy_count == 1 and io.health.emcy_code == 0x7301
    dev.send(can.Message(arbitration_id=EMCY.id, is_extended_id=False, data=EMCY.codec.encode({"emcy_code": 0})))
    assert not io.read(1.3, fb) & ST_DEVICE_FAULT
    assert io.health.emcy_count == 2 and io.health.emcy_code == 0


def test_device_alive_counter_jumps_and_status(rig):
    io, dev = rig
    fb = Feedback()
    for a in (7, 8, 9, 11, 12):   # 10 lost
        dev.send(can.Message(arbitration_id=STATUS.id, is_extended_id=False,
                             data=STATUS.codec.encode({"dev_alive": a, "dev_status": F.DEV_SAFE_STATE})))
        io.read(1.0, fb)
    assert io.health.alive_errors == 1
    assert io.health.device_status == F.DEV_SAFE_STATE
    dev.send(can.Message(arbitration_id=STATUS.id, is_extended_id=False, data=STATUS.codec.encode({"dev_alive": 13})))
    io.read(1.1, fb)
    assert io.health.alive_errors == 1


# ------------------------------------------------------------------------------------------------ error frames


def test_bus_off_then_restarted(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(err_frame(C.CAN_ERR_BUSOFF))
    st = io.read(1.0, fb)
    assert st & ST_BUS_ERROR and io.health.bus_off == 1 and io.health.error_frames == 1
    assert io.read(1.001, fb) & ST_BUS_ERROR  # while bus-off
    dev.send(err_frame(C.CAN_ERR_RESTARTED))
    io.read(1.002, fb)
    assert io.health.bus_off == 0 and io.health.bus_restarts == 1
    assert not io.read(1.003, fb) & ST_BUS_ERROR


@pytest.mark.parametrize("bit,field", [
    (C.CAN_ERR_CRTL_RX_WARNING, "error_warning"), (C.CAN_ERR_CRTL_TX_WARNING, "error_warning"),
    (C.CAN_ERR_CRTL_RX_PASSIVE, "error_passive"), (C.CAN_ERR_CRTL_TX_PASSIVE, "error_passive"),
])
def test_controller_warning_and_passive_until_active_again(rig, bit, field):
    io, dev = rig
    fb = Feedback()
    dev.send(err_frame(C.CAN_ERR_CRTL, [0, bit, 0, 0, 0, 0, 0, 0]))
    io.read(1.0, fb)
    assert getattr(io.health, field) == 1
    if field == "error_passive":
        assert io.read(1.001, fb) & ST_BUS_ERROR
    dev.send(err_frame(C.CAN_ERR_CRTL, [0, C.CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0]))
    io.read(1.002, fb)
    assert io.health.error_warning == 0 and io.health.error_passive == 0


def test_overflows_ack_and_error_counters(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(err_frame(C.CAN_ERR_CRTL, [0, C.CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0]))
    dev.send(err_frame(C.CAN_ERR_CRTL, [0, C.CAN_ERR_CRTL_TX_OVERFLOW | C.CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0]))
    dev.send(err_frame(C.CAN_ERR_ACK | C.CAN_ERR_CNT, [0, 0, 0, 0, 0, 0, 136, 12]))
    io.read(1.0, fb)
    h = io.health
    assert (h.rx_overflow, h.tx_overflow, h.ack_errors, h.error_frames) == (2, 1, 1, 3)
    assert (h.tx_error_counter, h.rx_error_counter) == (136, 12)


def test_error_frame_with_short_data_does_not_raise(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(can.Message(arbitration_id=C.CAN_ERR_CRTL | C.CAN_ERR_CNT, is_error_frame=True, data=b"", dlc=0))
    assert io.read(1.0, fb) & ST_BUS_ERROR and io.health.error_frames == 1


def test_a_receive_that_raises_is_counted_not_raised(rig):
    io, _ = rig
    fb = Feedback()

    def boom(timeout=None):
        raise can.CanOperationError("Failed to receive: Network is down")

    io.bus.recv = boom
    st = io.read(1.0, fb)
    assert st & ST_BUS_ERROR and io.health.rx_fail == 1


# ------------------------------------------------------------------------------------------------ write


def test_write_sends_the_command_then_sync_with_an_incrementing_alive(rig):
    io, dev = rig
    drain(dev)
    cmd = FM.command_frame
    for k in range(1, 4):
        assert io.write(2.5 * k, k % 2 == 1) == 0
    msgs = drain(dev)
    assert [m.arbitration_id for m in msgs] == [cmd.id, 0x080] * 3
    decoded = [cmd.codec.decode(m.data) for m in msgs[::2]]
    assert [d["alive"] for d in decoded] == [1, 2, 3]
    assert [d["u_v"] for d in decoded] == pytest.approx([2.5, 5.0, 7.5], abs=1e-3)
    assert [d["holding_valve_open"] for d in decoded] == [1, 0, 1]
    assert all(len(m.data) == 0 for m in msgs[1::2])
    assert io.health.tx_frames == 1 + 6  # NMT start + 3 x (command, SYNC)


def test_bus_pacing_sends_no_sync_and_alive_wraps():
    channel = f"test_can_io_{next(_ids)}"
    dev = can.Bus(interface="virtual", channel=channel)
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel=channel, nmt_start=False), pacing="bus")
    io.open()
    try:
        for _ in range(257):
            io.write(0.0, False)
        msgs = drain(dev)
        assert {m.arbitration_id for m in msgs} == {FM.command_frame.id}
        assert FM.command_frame.codec.decode(msgs[-1].data)["alive"] == 257 % 256
    finally:
        io.close()
        dev.shutdown()


class FailingBus:
    """A bus whose send raises like socketcan's with a full queue."""

    def __init__(self):
        self.sent = []
        self.fail = True

    def send(self, msg, timeout=None):
        if self.fail:
            raise can.CanOperationError("Failed to transmit: No buffer space available", 105)
        self.sent.append(bytes(msg.data))

    def recv(self, timeout=None):
        return None

    def fileno(self):
        raise NotImplementedError

    def shutdown(self):
        pass


def test_failed_sends_are_counted_and_reported_never_raised():
    bus = FailingBus()
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel="unused", nmt_start=False), pacing="timer", bus=bus)
    io.open()
    for _ in range(3):
        st = io.write(1.0, True)
        assert st & ST_TX_FAILED
    assert io.health.tx_fail == 6  # command and SYNC each cycle
    bus.fail = False
    assert io.write(1.0, True) == 0
    # the alive count advanced through the failures: the node sees the gap
    assert FM.command_frame.codec.decode(bus.sent[0])["alive"] == 4


def test_nmt_start_that_cannot_be_sent_fails_open_clearly():
    io = C.CanIO(FM, C.CanParams(interface="virtual", channel="unused"), bus=FailingBus())
    with pytest.raises(IOSetupError, match="NMT start to node 0x10 could not be sent"):
        io.open()


def test_safe_output_and_close_send_null_and_closed(rig):
    io, dev = rig
    drain(dev)
    io.write(7.0, True)
    io.close()
    msgs = [m for m in drain(dev) if m.arbitration_id == FM.command_frame.id]
    last = FM.command_frame.codec.decode(msgs[-1].data)
    assert last["u_v"] == 0.0 and last["holding_valve_open"] == 0
    io.safe_output()  # after close: nothing to send, no exception


def test_nan_command_goes_out_as_null_and_closed(rig):
    io, dev = rig
    drain(dev)
    io.write(math.nan, math.nan)
    d = FM.command_frame.codec.decode(drain(dev)[0].data)
    assert d["u_v"] == 0.0 and d["holding_valve_open"] == 0


# ------------------------------------------------------------------------------------------------ bus pacing


def test_wait_feedback_returns_when_a_sensor_frame_arrives(rig):
    io, dev = rig
    assert not io.wait_feedback(0.0)
    dev.send(can.Message(arbitration_id=HB.id, is_extended_id=False, data=bytes([5])))
    assert not io.wait_feedback(0.005)  # a heartbeat is not a sensor sample
    dev.send(sensor_msg(0.07))
    assert io.wait_feedback(1.0)
    fb = Feedback()
    io.read(1.0, fb)
    assert fb.fresh and fb.x1_m == pytest.approx(0.07)
    assert io.health.device_state == 5


# ------------------------------------------------------------------------------------------------ consumer timeouts


def hb_msg(state=5):
    return can.Message(arbitration_id=HB.id, is_extended_id=False, data=bytes([state]))


def test_heartbeat_timeout_of_the_frame_map_is_enforced_and_names_the_node(rig):
    io, dev = rig
    fb = Feedback()
    t = 1.0
    for k in range(1000):                        # 1 s of 1 ms reads, a heartbeat every 100 ms: never lost
        if k % 100 == 0:
            dev.send(hb_msg())
        assert not io.read(t, fb) & ST_DEVICE_FAULT
        t += 1e-3
    assert io.health.heartbeat_lost == 0
    k_lost = None
    for k in range(1, 1000):                     # the heartbeat stops
        st = io.read(t, fb)
        t += 1e-3
        if st & ST_DEVICE_FAULT:
            k_lost = k
            break
    # 0.35 s (HB.timeout_s) after the last heartbeat's read, give or take a read
    assert k_lost is not None and abs(k_lost + 99 - 1000 * HB.timeout_s) <= 2, k_lost
    assert io.health.heartbeat_lost == FM.node_id == 0x10
    dev.send(hb_msg())                           # it comes back: the condition is gone
    assert not io.read(t, fb) & ST_DEVICE_FAULT and io.health.heartbeat_lost == 0


def test_a_stall_of_the_controller_is_not_a_lost_heartbeat(rig):
    io, dev = rig
    fb = Feedback()
    dev.send(hb_msg())
    io.read(1.0, fb)
    # the controller stalls 2 s; the node's heartbeats wait in the socket
    dev.send(hb_msg())
    assert not io.read(3.0, fb) & ST_DEVICE_FAULT
    # without them, a 2 s stall still counts only 20 ms of the node's time: the next reads judge it
    assert not io.read(5.0, fb) & ST_DEVICE_FAULT
    t = 5.0
    lost_after = None
    for k in range(1, 500):
        t += 1e-3
        if io.read(t, fb) & ST_DEVICE_FAULT:
            lost_after = k
            break
    assert lost_after is not None and 300 <= lost_after <= 350, lost_after


def test_status_pdo_timeout_counts_sensor_samples_and_names_the_node(rig):
    io, dev = rig
    fb = Feedback()
    limit = round(STATUS.timeout_s / SENS.period_s)          # 50 samples
    dev.send(hb_msg())
    alive = 0
    for k in range(200):                                       # TPDO2 every 10th sample: fine
        dev.send(sensor_msg())
        if k % 10 == 0:
            dev.send(can.Message(arbitration_id=STATUS.id, is_extended_id=False,
                                 data=STATUS.codec.encode({"dev_alive": alive, "dev_status": 0})))
            alive += 1
        assert not io.read(1.0 + k * 1e-4, fb) & ST_DEVICE_FAULT
    lost = None
    for k in range(1, 200):                                    # the status PDO stops, the sensor frames go on
        dev.send(sensor_msg())
        if io.read(1.02 + k * 1e-4, fb) & ST_DEVICE_FAULT:
            lost = k
            break
    assert lost is not None and limit - 10 <= lost <= limit + 1, lost
    assert io.health.status_lost == 0x10
    dev.send(can.Message(arbitration_id=STATUS.id, is_extended_id=False,
                         data=STATUS.codec.encode({"dev_alive": alive, "dev_status": 0})))
    dev.send(sensor_msg())
    assert not io.read(1.05, fb) & ST_DEVICE_FAULT and io.health.status_lost == 0
