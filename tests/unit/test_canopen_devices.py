"""CANopen devices over python-can's virtual bus: configuration errors with key paths, set-up end to end
through canopen (identity, heartbeat, PDO mapping written and read back), a wrong or missing node, the
CiA 408 valve's state machine and fault reaction, the I/O node's error values, heartbeat loss, and the frame
map derived from / checked against the same PDO mapping."""

from __future__ import annotations

import json
import time

import pytest
import yaml

canopen = pytest.importorskip("canopen")

from presscontrol.devices import profiles as P  # noqa: E402
from presscontrol.devices import setup  # noqa: E402
from presscontrol.devices.framemap import check_frame_map, derive_frame_map  # noqa: E402
from presscontrol.devices.health import NodeHealth  # noqa: E402
from presscontrol.errors import ConfigError  # noqa: E402
from presscontrol.frames import load_frame_map  # noqa: E402

from canopen_bench import CFG_PATH, Bench, cfg_data, node_index, parse, wait_until  # noqa: E402


@pytest.fixture
def bench():
    b = Bench()
    yield b
    b.close()


# --- configuration ------------------------------------------------------------------------------------------


def test_shipped_configuration_loads_and_derives_a_frame_map_with_the_controller_signals():
    cfg = parse(cfg_data())
    fm = derive_frame_map(cfg)
    assert fm.signal("u_v").frame.id == 0x220 and fm.signal("x1_m").frame.id == 0x1B0
    assert fm.signal("holding_valve_open").frame.id == 0x240 and fm.signal("enable_permissive").frame.id == 0x1C0
    # the same compiled struct codecs as a map file: x1 int32 at byte 0, p1/p2 int16 at 4/6, 800 Pa per LSB
    codec = fm.by_name["transducers_tpdo1"].codec
    data = codec.encode({"x1_m": 0.1234567, "p1_pa": 8.0e6, "p2_pa": 1.6e6})
    assert data == (1234567).to_bytes(4, "little") + (10000).to_bytes(2, "little") + (2000).to_bytes(2, "little")
    assert fm.bus_load() < 0.7


@pytest.mark.parametrize("edit, path", [
    (lambda d: d["nodes"][0].__setitem__("node_id", 200), "nodes[0].node_id"),
    (lambda d: d["nodes"][1].__setitem__("node_id", 0x20), "nodes[1].node_id"),
    (lambda d: d["nodes"][0].__setitem__("eds", "nowhere.eds"), "nodes[0].eds"),
    (lambda d: d["nodes"][0]["tpdos"][0]["entries"][0].__setitem__("index", 0x6999), "nodes[0].tpdos[0].entries[0].index"),
    (lambda d: d["nodes"][0]["rpdos"][0]["entries"].append({"index": 0x6041, "signal": "sw2"}), "nodes[0].rpdos[0].entries[3].index"),
    (lambda d: d["nodes"][0].__setitem__("heartbeat_consumer_s", 0.05), "nodes[0].heartbeat_consumer_s"),
    (lambda d: d["nodes"][2]["tpdos"][0]["entries"][0]["bits"][1].__setitem__("signal", "estop_ok"), "nodes[2].tpdos[0].entries[0]"),
    (lambda d: d["nodes"][1]["tpdos"][0]["entries"].append({"index": 0x9130, "subindex": 2}), "nodes[1].tpdos[0].entries"),
    (lambda d: d["nodes"][0].__setitem__("profile", "valve_cia999"), "nodes[0].profile"),
    (lambda d: d["nodes"][0].__setitem__("heartbeat_producer", 0.1), "nodes[0].heartbeat_producer"),
])
def test_configuration_errors_name_the_key_path(edit, path):
    data = cfg_data()
    edit(data)
    with pytest.raises(ConfigError) as exc:
        parse(data)
    assert any(p == path for p, _, _ in exc.value.problems), exc.value.problems
    assert str(exc.value).startswith("test.yaml: ")


def test_bus_conventions_leave_interface_and_channel_to_python_can_when_not_configured():
    cfg = parse(cfg_data())
    assert "interface" not in setup.bus_kwargs(cfg.params) and "channel" not in setup.bus_kwargs(cfg.params)
    data = cfg_data()
    data.update(interface="pcan", channel="PCAN_USBBUS1")
    kw = setup.bus_kwargs(parse(data).params)
    assert kw["interface"] == "pcan" and kw["channel"] == "PCAN_USBBUS1"


# --- set-up -------------------------------------------------------------------------------------------------


def test_set_up_end_to_end_writes_and_reads_back_every_node(bench):
    reports = bench.up()
    assert [r.identity for r in reports] == [(0x00505343, 0x0408, 0x00010000), (0x00505343, 0x0404, 0x00010000),
                                             (0x00505343, 0x0401, 0x00010000)]
    valve, trans, io = (bench.devices[k] for k in ("valve", "transducers", "io"))
    # what the devices now hold was written by SDO
    assert valve.read(0x1017) == 100 and valve.read(0x1016, 1) == (0x7F << 16) | 200
    assert valve.read(0x1600, 0) == 3 and valve.read(0x1600, 1) == 0x60400010 and valve.read(0x1600, 2) == 0x63000110
    assert valve.read(0x1400, 1) == 0x220 and valve.read(0x6042) == 1 and valve.read(0x2011) == 5
    assert trans.read(0x1A01, 0) == 3 and trans.read(0x1801, 2) == 10
    assert io.read(0x6206, 1) == 0x01
    # unused PDOs are disabled: valve TPDO2
    assert valve.read(0x1801, 1) & 0x80000000
    # the cycle's frames: SYNC -> the transducer TPDO, decoded by the derived map's codec
    fm = derive_frame_map(bench.cfg)
    got = []
    bench.net.subscribe(0x1B0, lambda cid, data, ts: got.append(bytes(data)))
    trans.set_values(0.25, 1.2e7, 4.0e5)
    bench.net.send_message(0x080, b"")
    assert wait_until(lambda: got)
    values = fm.by_name["transducers_tpdo1"].codec.decode(got[-1])
    assert values == pytest.approx({"x1_m": 0.25, "p1_pa": 1.2e7, "p2_pa": 4.0e5})


def test_wrong_identity_names_the_node_and_what_was_expected():
    data = cfg_data()
    data["nodes"][node_index(data, "valve")]["product_code"] = 0x0409
    b = Bench(data)
    try:
        with pytest.raises(setup.DeviceSetupError) as exc:
            setup.set_up(b.net, b.cfg)
        text = str(exc.value)
        assert "node valve (node-id 0x20" in text and "0x1018:2" in text
        assert "got 0x00000408" in text.replace("'", "") and "expected 0x00000409" in text
        assert len(exc.value.problems) == 1      # the other nodes were set up fine
    finally:
        b.close()


def test_missing_node_names_the_node_id():
    data = cfg_data()
    data["boot_timeout_s"] = 0.2
    data["sdo_timeout_s"] = 0.05
    b = Bench(data, devices=("valve", "transducers"))
    try:
        with pytest.raises(setup.DeviceSetupError) as exc:
            setup.set_up(b.net, b.cfg)
        assert "node io (node-id 0x40, io_cia401)" in str(exc.value) and "0x1000" in str(exc.value)
    finally:
        b.close()


def test_pdo_read_back_mismatch_is_refused():
    """A node that silently keeps a different mapping (here: sub-index 0 of the mapping is read-only, as on
    some fixed-mapping devices) is caught by reading the mapping back."""
    b = Bench()
    try:
        od = b.devices["transducers"].node.object_dictionary
        od[0x1A00][0].access_type = "ro"
        with pytest.raises(setup.DeviceSetupError) as exc:
            setup.set_up(b.net, b.cfg)
        assert "node transducers (node-id 0x30" in str(exc.value) and "TPDO1" in str(exc.value)
    finally:
        b.close()


# --- CiA 408 valve ------------------------------------------------------------------------------------------


def _command(bench, fm, cw, u_v, alive=0):
    bench.net.send_message(0x220, fm.by_name["valve_rpdo1"].codec.encode({"valve_controlword": cw, "u_v": u_v, "alive": alive}))


def test_valve_state_machine_disabled_hold_active_and_back(bench):
    bench.up()
    fm = derive_frame_map(bench.cfg)
    valve = bench.devices["valve"]
    valve.write(P.OBJ_HOLD_SETPOINT, 1, 0)
    assert valve.state == P.VALVE_DISABLED
    _command(bench, fm, P.CW_DISABLE, 5.0)              # a setpoint in Disabled is ignored
    assert wait_until(lambda: valve.read(P.OBJ_SETPOINT, 1) == 8192)
    assert valve.spool_raw == 0 and valve.read(P.OBJ_STATUSWORD) == P.SW_READY
    _command(bench, fm, P.CW_HOLD, 5.0)
    assert wait_until(lambda: valve.state == P.VALVE_HOLD) and valve.spool_raw == 0
    _command(bench, fm, P.CW_ACTIVE, 5.0)
    assert wait_until(lambda: valve.state == P.VALVE_ACTIVE)
    assert valve.spool_raw == 8192 and valve.spool_fraction == pytest.approx(0.5)
    assert P.valve_state_from_statusword(valve.read(P.OBJ_STATUSWORD)) == P.VALVE_ACTIVE
    _command(bench, fm, P.CW_DISABLE, 5.0)              # disable: spool null at once
    assert wait_until(lambda: valve.state == P.VALVE_DISABLED) and valve.spool_raw == 0
    _command(bench, fm, P.CW_ACTIVE, 2.0)
    assert wait_until(lambda: valve.state == P.VALVE_ACTIVE)
    bench.net[0x20].nmt.send_command(setup.NMT_STOP)    # stop: spool null, no fault
    assert wait_until(lambda: valve.state == P.VALVE_DISABLED) and valve.spool_raw == 0


def test_valve_refuses_device_mode_active_unless_setpoint_via_bus(bench):
    bench.up()
    fm = derive_frame_map(bench.cfg)
    valve = bench.devices["valve"]
    bench.net[0x20].sdo.download(P.OBJ_DEVICE_MODE, 0, bytes([0]))
    _command(bench, fm, P.CW_ACTIVE, 3.0)
    assert wait_until(lambda: valve.read(P.OBJ_SETPOINT, 1) != 0)
    assert valve.state == P.VALVE_DISABLED and valve.spool_raw == 0


def test_valve_setpoint_timeout_takes_the_fault_reaction_and_needs_a_fault_reset(bench):
    bench.up()
    health = NodeHealth(bench.net, bench.cfg)
    fm = derive_frame_map(bench.cfg)
    valve = bench.devices["valve"]
    valve.write(P.OBJ_HOLD_SETPOINT, 1, 123)             # hold setpoint, the configured fault reaction (0x2010 = 1)
    _command(bench, fm, P.CW_ACTIVE, 5.0)
    assert wait_until(lambda: valve.state == P.VALVE_ACTIVE)
    valve.poll(time.monotonic() + 0.006)                # 6 ms without a setpoint RPDO (timeout 5 ms)
    assert valve.state == P.VALVE_FAULT and valve.spool_raw == 123
    assert valve.read(P.OBJ_STATUSWORD) & P.SW_FAULT and not valve.read(P.OBJ_STATUSWORD) & P.SW_READY
    assert wait_until(lambda: any(code == P.EMCY_RPDO_TIMEOUT for _, code, _ in health.nodes[0x20].emcy))
    _command(bench, fm, P.CW_ACTIVE, 5.0)               # commands in Fault are ignored
    time.sleep(0.02)
    assert valve.state == P.VALVE_FAULT and valve.spool_raw == 123
    _command(bench, fm, P.CW_ACTIVE | P.CW_R, 5.0)      # fault reset (rising edge): back to Disabled, not Active
    assert wait_until(lambda: valve.state == P.VALVE_DISABLED) and valve.spool_raw == 0
    _command(bench, fm, P.CW_ACTIVE, 5.0)
    assert wait_until(lambda: valve.state == P.VALVE_ACTIVE)


def test_controller_heartbeat_loss_faults_the_valve_and_makes_the_io_outputs_safe(bench):
    bench.up()
    fm = derive_frame_map(bench.cfg)
    valve, io = bench.devices["valve"], bench.devices["io"]
    bench.net.send_message(0x240, fm.by_name["io_rpdo1"].codec.encode({"holding_valve_open": 1}))
    assert wait_until(lambda: io.outputs == 0x01)
    _command(bench, fm, P.CW_HOLD, 0.0)
    assert wait_until(lambda: valve.state == P.VALVE_HOLD)
    valve.poll(), io.poll()
    assert valve.state == P.VALVE_HOLD and io.outputs == 0x01      # heartbeat still coming
    bench.heartbeat.stop()
    bench.heartbeat = None
    later = time.monotonic() + 0.25                                 # consumer time 0.2 s
    valve.poll(later), io.poll(later)
    assert valve.state == P.VALVE_FAULT and P.EMCY_HEARTBEAT in valve.emcy_sent
    assert io.outputs == 0x00 and P.EMCY_HEARTBEAT in io.emcy_sent


# --- per-node health ----------------------------------------------------------------------------------------


def test_heartbeat_loss_is_detected_within_the_consumer_time_and_names_the_node(bench):
    bench.up()
    health = NodeHealth(bench.net, bench.cfg)
    assert wait_until(lambda: all(s.last_heartbeat is not None for s in health.nodes.values()))
    health.expect_operational()
    bench.devices["io"].stop()                        # the I/O node's heartbeat stops
    time.sleep(0.25)                                  # the others' keep coming (every 100 ms)
    last = health.nodes[0x40].last_heartbeat
    assert health.check(last + 0.349) == []           # consumer time 0.35 s
    faults = health.check(last + 0.351)
    assert len(faults) == 1 and faults[0].startswith("node io (0x40) lost") and "consumer time 0.35 s" in faults[0]
    assert health.check(last + 0.351) == faults       # latched
    # and in real time: detected without anyone passing a clock value
    assert wait_until(lambda: health.check() != [], timeout=2.0)
    assert health.reset(last + 0.351) == faults       # still lost: the latch stays


def test_node_leaving_operational_latches_a_fault(bench):
    bench.up()
    health = NodeHealth(bench.net, bench.cfg)
    health.expect_operational()
    bench.net[0x30].nmt.send_command(setup.NMT_PRE_OPERATIONAL)
    assert wait_until(lambda: health.check() != [], timeout=1.0)
    assert "node transducers (0x30) left OPERATIONAL" in health.check()[0]


# --- the frame map and the PDO mapping cannot disagree ------------------------------------------------------


def test_frame_map_checked_against_the_pdo_mapping():
    cfg = parse(cfg_data())
    fm = derive_frame_map(cfg)
    assert check_frame_map(fm, cfg) == []
    # the single-node default map does not describe these nodes: every difference is named
    problems = check_frame_map(load_frame_map(), cfg)
    text = "\n".join(p for p, _, _ in problems)
    assert "tpdo1_sensors" in text and "nodes[1].tpdos[0]" in text


def test_a_changed_mapping_is_caught_by_the_check():
    cfg = parse(cfg_data())
    fm = derive_frame_map(cfg)
    data = cfg_data()
    data["nodes"][1]["tpdos"][0]["entries"][1]["scale"] = 400.0      # the map says 800 Pa per LSB
    problems = check_frame_map(fm, parse(data))
    assert len(problems) == 1 and "transducers_tpdo1" in problems[0][0] and "nodes[1].tpdos[0]" in problems[0][2]


# --- pressctl can scan / setup ------------------------------------------------------------------------------


def _pressctl(capsys, *argv):
    from presscontrol.cli import main

    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_pressctl_can_scan_lists_nodes_with_identity_and_nmt_state(capsys):
    b = Bench()
    try:
        b.up()
        rc, out, err = _pressctl(capsys, "can", "scan", "--interface", "virtual", "--channel", b.channel,
                                 "--timeout", "0.3", "--json")
        assert rc == 0, err
        nodes = {e["node_id"]: e for e in json.loads(out)["nodes"]}
        # the bench's controller heartbeat (0x7F) is on the bus too: listed, without an SDO server's identity
        assert set(nodes) == {0x20, 0x30, 0x40, 0x7F} and nodes[0x7F]["vendor_id"] is None
        assert nodes[0x7F]["nmt_state"] == "OPERATIONAL"
        assert nodes[0x20]["product_code"] == 0x0408 and nodes[0x20]["nmt_state"] == "OPERATIONAL"
        assert nodes[0x40]["name"] == "presscontrol sim CiA 401 I/O"
        rc, out, err = _pressctl(capsys, "can", "scan", "--interface", "virtual", "--channel", b.channel,
                                 "--timeout", "0.3", "--config", str(CFG_PATH))
        assert rc == 0, err
        assert " 0x30  OPERATIONAL" in out and "4 node(s)" in out
    finally:
        b.close()


def test_pressctl_can_scan_with_a_configuration_exits_2_naming_the_missing_node(capsys):
    b = Bench(devices=("valve", "transducers"))
    try:
        rc, out, err = _pressctl(capsys, "can", "scan", "--interface", "virtual", "--channel", b.channel,
                                 "--timeout", "0.3", "--config", str(CFG_PATH))
        assert rc == 2
        assert "node io (node-id 0x40, io_cia401)" in err and "no answer" in err
    finally:
        b.close()


def test_pressctl_can_setup_configures_and_exits_2_on_a_wrong_identity(capsys, tmp_path):
    b = Bench()
    try:
        rc, out, err = _pressctl(capsys, "can", "setup", "--interface", "virtual", "--channel", b.channel,
                                 "--config", str(CFG_PATH))
        assert rc == 0, err
        assert "0x1600:0   <- 0x3" in out and "3 node(s) configured (pre-operational)" in out
        data = cfg_data()
        data["nodes"][2]["vendor_id"] = 0x1234
        for n in data["nodes"]:
            n["eds"] = str((CFG_PATH.parent / n["eds"]).resolve())
        bad = tmp_path / "bad.yaml"
        bad.write_text(yaml.safe_dump(data))
        rc, out, err = _pressctl(capsys, "can", "setup", "--interface", "virtual", "--channel", b.channel,
                                 "--config", str(bad))
        assert rc == 2 and "node io (node-id 0x40, io_cia401): vendor-ID 0x1018:1" in err and "0x00001234" in err
    finally:
        b.close()


def test_pressctl_can_refuses_a_bus_it_cannot_open(capsys):
    rc, out, err = _pressctl(capsys, "can", "scan", "--interface", "no_such_interface", "--channel", "x")
    assert rc == 2 and "--interface/--channel" in err and "no_such_interface" in err
    rc, out, err = _pressctl(capsys, "can", "scan", "--interface", "virtual", "--channel", "x", "--timeout", "-1")
    assert rc == 2 and "--timeout" in err


def test_periodic_heartbeats_fall_back_to_a_thread_without_the_kernel_broadcast_manager(monkeypatch):
    """A kernel without can-bcm refuses python-can's socketcan send_periodic (OSError 93): canopen's heartbeat
    (and every SDO write of 0x1017 on a LocalNode) would fail; the project's Network falls back to a thread."""
    import can

    from presscontrol.devices.network import Network

    tx = can.Bus(interface="virtual", channel="canopen-bcm-test")
    rx = can.Bus(interface="virtual", channel="canopen-bcm-test")

    def no_bcm(*a, **k):
        raise OSError(93, "Protocol not supported")

    monkeypatch.setattr(tx, "send_periodic", no_bcm)
    net = Network(tx)
    with pytest.raises(OSError):
        canopen.Network(tx).send_periodic(0x77F, b"\x05", 0.01)
    task = net.send_periodic(0x77F, b"\x05", 0.01)
    try:
        got = [rx.recv(timeout=2.0) for _ in range(3)]
        assert all(m is not None and m.arbitration_id == 0x77F and bytes(m.data) == b"\x05" for m in got)
        task.update(b"\x04")
        assert wait_until(lambda: (m := rx.recv(timeout=0.5)) is not None and bytes(m.data) == b"\x04")
    finally:
        task.stop()
        tx.shutdown()
        rx.shutdown()
