"""The frame map: validation errors naming the key path, struct codecs (round trips, clamping), bus load."""

from __future__ import annotations

import math
import struct

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from presscontrol import frames as F
from presscontrol.errors import ConfigError


def default_data() -> dict:
    return yaml.safe_load(F.DEFAULT_FRAME_MAP.read_text())


def frame_index(data, name) -> int:
    return next(i for i, f in enumerate(data["frames"]) if f["name"] == name)


def problems_of(data) -> list[tuple]:
    with pytest.raises(ConfigError) as excinfo:
        F.parse_frame_map(data, source="test.yaml")
    err = excinfo.value
    assert str(err).startswith("test.yaml: ")
    return err.problems


def paths(problems) -> list[str]:
    return [p for p, _, _ in problems]


# ------------------------------------------------------------------------------------------------ the default map


def test_default_map_loads_and_has_the_controller_signals():
    m = F.load_frame_map()
    assert m.node_id == 0x10 and m.bitrate_bps == 1_000_000
    assert [f.name for f in m.sensor_frames] == ["tpdo1_sensors"]
    assert m.command_frame.name == "rpdo1_command"
    assert m.service("heartbeat").id == 0x710 and m.service("emcy").id == 0x090
    assert m.service("nmt").id == 0 and m.service("sync").id == 0x080
    assert set(m.rx_ids) == {0x190, 0x290, 0x090, 0x710}
    assert m.cycle_s == 0.001
    load = F.bus_load(m)
    assert 0.25 < load < 0.35  # SYNC 55 + TPDO1 135 + RPDO1 95 bit per ms, + TPDO2/heartbeat
    text = F.describe(m)
    assert "29.4% of 1000000 bit/s" in text and ": ok" in text
    assert "tpdo1_sensors  0x190 rx" in text


def test_worst_case_frame_bits():
    # 47 fixed + 8 per byte + stuff bits over the 34 + 8n stuffed bits
    assert F.frame_bits_worst(0) == 55
    assert F.frame_bits_worst(8) == 135
    assert F.frame_bits_worst(4) == 95


def test_default_command_codec_matches_cia408_scaling():
    m = F.load_frame_map()
    c = m.command_frame.codec
    assert c.encode({"u_v": 10.0, "holding_valve_open": True, "alive": 7}) == struct.pack("<hBB", 16384, 1, 7)
    assert c.encode({"u_v": -10.0, "holding_valve_open": False, "alive": 255}) == struct.pack("<hBB", -16384, 0, 255)
    assert c.encode({"u_v": 5.0, "holding_valve_open": 1, "alive": 0})[:2] == struct.pack("<h", 8192)


def test_sensor_codec_decodes_si_units():
    m = F.load_frame_map()
    c = m.by_name["tpdo1_sensors"].codec
    raw = struct.pack("<iHH", 1_234_567, 25000, 12500)  # 0.1234567 m, 10 MPa, 5 MPa
    out = [0.0, 0.0, 0.0]
    assert c.decode_into(raw, out)
    assert out == pytest.approx([0.1234567, 10e6, 5e6])


# ------------------------------------------------------------------------------------------------ encode policy


def test_encode_clamps_to_min_max_and_nan_to_zero():
    m = F.load_frame_map()
    c = m.command_frame.codec
    assert c.decode(c.encode({"u_v": 12.5}))["u_v"] == 10.0
    assert c.decode(c.encode({"u_v": -math.inf}))["u_v"] == -10.0
    assert c.decode(c.encode({"u_v": math.nan, "holding_valve_open": math.nan}))["u_v"] == 0.0
    assert c.decode(c.encode({"u_v": 1.0, "holding_valve_open": math.nan}))["holding_valve_open"] == 0
    assert c.decode(c.encode({"alive": 300}))["alive"] == 255
    s = m.by_name["tpdo1_sensors"].codec
    d = s.decode(s.encode({"x1_m": -1.0, "p1_pa": -5.0, "p2_pa": 1e9}))
    assert d == {"x1_m": pytest.approx(-0.05), "p1_pa": 0.0, "p2_pa": 400.0 * 65000}


def test_decode_refuses_wrong_length_and_leaves_out_untouched():
    m = F.load_frame_map()
    c = m.by_name["tpdo1_sensors"].codec
    out = [1.0, 2.0, 3.0]
    assert not c.decode_into(b"\x00" * 7, out)
    assert not c.decode_into(b"\x00" * 9, out)
    assert out == [1.0, 2.0, 3.0]
    assert c.decode(b"") is None


def test_encode_into_reuses_the_buffer_and_zeroes_unused_bits():
    m = F.load_frame_map()
    c = m.command_frame.codec
    buf = c.new_buffer()
    c.encode_into(buf, [1.0, True, 1])
    first = bytes(buf)
    c.encode_into(buf, [0.0, False, 2])
    assert bytes(buf) == struct.pack("<hBB", 0, 0, 2)
    assert first == struct.pack("<hBB", 1638, 1, 1)


# ------------------------------------------------------------------------------------------------ round trips


def one_signal_map(sig: dict, dlc: int = 8, extra=()) -> F.FrameMap:
    data = default_data()
    data["frames"].append({"name": "probe", "id": 0x390, "direction": "rx", "dlc": dlc, "signals": [sig, *extra]})
    return F.parse_frame_map(data)


INT_TYPES = [t for t in F.SIGNAL_TYPES if t not in ("bool", "float32")]


@st.composite
def int_signal_and_value(draw):
    typ = draw(st.sampled_from(INT_TYPES))
    nbytes = F.SIGNAL_TYPES[typ][1]
    order = draw(st.sampled_from(["little", "big"]))
    start = draw(st.integers(0, 8 - nbytes))
    scale = draw(st.sampled_from([1.0, 0.5, 1e-7, 400.0, 10 / 16384, -0.25, 3.3]))
    offset = draw(st.sampled_from([0.0, -100.0, 12.5]))
    _, _, rmin, rmax = F.SIGNAL_TYPES[typ]
    raw = draw(st.integers(rmin, rmax) | st.sampled_from([rmin, rmax, 0]))
    jitter = draw(st.floats(-0.49, 0.49))
    sig = dict(name="probe_sig", start_byte=start, type=typ, byte_order=order, scale=scale, offset=offset)
    return sig, raw, (raw + jitter) * scale + offset


@settings(max_examples=300, deadline=None)
@given(int_signal_and_value())
def test_integer_signals_round_trip_to_the_nearest_step(case):
    sig, raw, value = case
    m = one_signal_map(sig)
    c = m.by_name["probe"].codec
    payload = c.encode({"probe_sig": value})
    code = F.SIGNAL_TYPES[sig["type"]][0]
    fmt = ("<" if sig["byte_order"] == "little" else ">") + code
    assert struct.unpack_from(fmt, payload, sig["start_byte"])[0] == raw
    # nothing outside the signal's bytes was written
    n = F.SIGNAL_TYPES[sig["type"]][1]
    assert payload[: sig["start_byte"]] == bytes(sig["start_byte"])
    assert payload[sig["start_byte"] + n:] == bytes(8 - sig["start_byte"] - n)
    decoded = c.decode(payload)["probe_sig"]
    assert decoded == pytest.approx(raw * sig["scale"] + sig["offset"], rel=1e-12, abs=1e-12)
    assert abs(decoded - value) <= abs(sig["scale"]) * 0.5 * (1 + 1e-9) + 1e-12


@settings(max_examples=200, deadline=None)
@given(typ=st.sampled_from(INT_TYPES), order=st.sampled_from(["little", "big"]),
       beyond=st.floats(1.0, 1e30), low=st.booleans())
def test_values_beyond_the_type_range_saturate_at_the_edge(typ, order, beyond, low):
    _, _, rmin, rmax = F.SIGNAL_TYPES[typ]
    m = one_signal_map(dict(name="probe_sig", type=typ, byte_order=order, scale=2.0))
    c = m.by_name["probe"].codec
    v = (rmin * 2.0 - beyond) if low else (rmax * 2.0 + beyond)
    assert c.decode(c.encode({"probe_sig": v}))["probe_sig"] == (rmin if low else rmax) * 2.0


@settings(max_examples=200, deadline=None)
@given(value=st.floats(allow_nan=False, width=32, allow_infinity=False), order=st.sampled_from(["little", "big"]),
       start=st.integers(0, 4))
def test_float32_round_trips_exactly(value, order, start):
    m = one_signal_map(dict(name="probe_sig", start_byte=start, type="float32", byte_order=order))
    c = m.by_name["probe"].codec
    assert c.decode(c.encode({"probe_sig": value}))["probe_sig"] == value


@settings(max_examples=100, deadline=None)
@given(lo=st.floats(-1000, 0), span=st.floats(1, 1000), v=st.floats(-1e6, 1e6))
def test_min_max_clamp_on_encode(lo, span, v):
    hi = lo + span
    m = one_signal_map(dict(name="probe_sig", type="int32", scale=0.01, min=lo, max=hi))
    sig = m.signal("probe_sig")
    c = m.by_name["probe"].codec
    d = c.decode(c.encode({"probe_sig": v}))["probe_sig"]
    assert lo - 1e-9 <= d <= hi + 1e-9  # never outside [min, max]
    if lo + 0.01 <= v <= hi - 0.01:
        assert abs(d - v) <= 0.005 + 1e-9
    plo, phi = sig.physical_limits()
    assert lo - 1e-9 <= plo and phi <= hi + 1e-9


@settings(max_examples=100, deadline=None)
@given(a=st.floats(-3e4, 3e4), b=st.integers(0, 65535), bits=st.lists(st.booleans(), min_size=3, max_size=3),
       c=st.floats(-1e4, 1e4))
def test_mixed_byte_orders_and_bools_do_not_clobber_each_other(a, b, bits, c):
    sigs = [
        dict(name="s_le", start_byte=0, type="int16", byte_order="little"),
        dict(name="s_be", start_byte=2, type="uint16", byte_order="big"),
        dict(name="f0", start_byte=4, bit=0, type="bool"),
        dict(name="f3", start_byte=4, bit=3, type="bool"),
        dict(name="f7", start_byte=4, bit=7, type="bool"),
        dict(name="s_be32", start_byte=5, type="int16", byte_order="big", scale=0.5),
    ]
    m = one_signal_map(sigs[0], extra=sigs[1:])
    codec = m.by_name["probe"].codec
    values = {"s_le": a, "s_be": b, "f0": bits[0], "f3": bits[1], "f7": bits[2], "s_be32": c}
    payload = codec.encode(values)
    d = codec.decode(payload)
    assert d["s_le"] == round(a)
    assert d["s_be"] == b
    assert [d["f0"], d["f3"], d["f7"]] == [int(x) for x in bits]
    assert d["s_be32"] == round(c / 0.5) * 0.5
    assert payload[4] == bits[0] | bits[1] << 3 | bits[2] << 7
    assert payload[2:4] == struct.pack(">H", b)
    assert payload[7] == 0


# ------------------------------------------------------------------------------------------------ validation errors


def test_overlapping_signals_are_refused_with_both_names():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["signals"][1]["start_byte"] = 3  # p1 (uint16) over the top byte of x1 (int32)
    probs = problems_of(data)
    assert (f"frames[{i}].signals[1]", "p1_pa") in [(p, v) for p, v, _ in probs]
    assert any("not overlapping 'x1_m'" in e and "bit 24" in e for _, _, e in probs)


def test_overlapping_bools_are_refused():
    data = default_data()
    i = frame_index(data, "rpdo1_command")
    data["frames"][i]["signals"].append({"name": "spare_bit", "start_byte": 2, "bit": 0, "type": "bool"})
    probs = problems_of(data)
    assert any(p == f"frames[{i}].signals[3]" and "'holding_valve_open'" in e for p, _, e in probs)


def test_duplicate_ids_are_refused():
    data = default_data()
    i = frame_index(data, "tpdo2_status")
    data["frames"][i]["id"] = 0x190
    probs = problems_of(data)
    j = frame_index(data, "tpdo1_sensors")
    assert (f"frames[{i}].id", 0x190) in [(p, v) for p, v, _ in probs]
    assert any(f"frames[{j}] ('tpdo1_sensors', 0x190)" in e for _, _, e in probs)


def test_duplicate_frame_and_signal_names_are_refused():
    data = default_data()
    i = frame_index(data, "tpdo2_status")
    data["frames"][i]["name"] = "tpdo1_sensors"
    data["frames"][i]["signals"][0]["name"] = "x1_m"
    probs = problems_of(data)
    got = [(p, v) for p, v, _ in probs]
    assert (f"frames[{i}].name", "tpdo1_sensors") in got
    assert (f"frames[{i}].signals[0].name", "x1_m") in got


def test_signal_beyond_dlc_is_refused():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["dlc"] = 6
    probs = problems_of(data)
    assert (f"frames[{i}].signals[2].start_byte", 6) in [(p, v) for p, v, _ in probs]
    assert any("inside the 6-byte payload" in e and "p2_pa" in e for _, _, e in probs)


def test_dlc_above_eight_is_refused():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["dlc"] = 9
    assert (f"frames[{i}].dlc", 9) in [(p, v) for p, v, _ in problems_of(data)]


@pytest.mark.parametrize("missing,direction", [("x1_m", "rx"), ("p2_pa", "rx"), ("u_v", "tx"), ("alive", "tx"), ("holding_valve_open", "tx")])
def test_a_missing_controller_signal_is_named(missing, direction):
    data = default_data()
    for f in data["frames"]:
        for s in f.get("signals", []):
            if s["name"] == missing:
                s["name"] = missing + "_typo"
    probs = problems_of(data)
    hit = [e for p, v, e in probs if p == "frames" and v == missing]
    assert hit and f"in a {direction} frame" in hit[0] and missing + "_typo" in hit[0]


def test_a_sensor_signal_in_a_tx_frame_is_refused():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["direction"] = "tx"
    probs = problems_of(data)
    assert (f"frames[{i}].direction", "tx") in [(p, v) for p, v, _ in probs]


@pytest.mark.parametrize("kind", ["nmt", "sync", "heartbeat", "emcy"])
def test_each_canopen_service_frame_is_required(kind):
    data = default_data()
    data["frames"] = [f for f in data["frames"] if f.get("kind") != kind]
    probs = problems_of(data)
    assert any(p == "frames" and v == kind and f"kind: {kind}" in e for p, v, e in probs)


def test_heartbeat_id_must_match_node_id():
    data = default_data()
    data["node_id"] = 0x11
    i = frame_index(data, "heartbeat")
    probs = problems_of(data)
    assert any(p == f"frames[{i}].id" and "0x711" in e for p, _, e in probs)


def test_bad_type_is_refused_with_the_choices():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["signals"][0]["type"] = "int24"
    probs = problems_of(data)
    assert any(p == f"frames[{i}].signals[0].type" and v == "int24" and "'int32'" in e for p, v, e in probs)


@pytest.mark.parametrize("bad", [0x800, -1, 0x1FFFFFFF])
def test_ids_out_of_the_11_bit_range_are_refused(bad):
    data = default_data()
    i = frame_index(data, "tpdo2_status")
    data["frames"][i]["id"] = bad
    probs = problems_of(data)
    assert any(p == f"frames[{i}].id" and v == bad and "0x000..0x7FF" in e for p, v, e in probs)


def test_timeout_shorter_than_period_is_refused():
    data = default_data()
    i = frame_index(data, "heartbeat")
    data["frames"][i]["timeout_s"] = 0.05
    probs = problems_of(data)
    assert any(p == f"frames[{i}].timeout_s" and v == 0.05 and "period_s (0.1 s)" in e for p, v, e in probs)


def test_sensor_frame_needs_a_timeout():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    del data["frames"][i]["timeout_s"]
    assert f"frames[{i}].timeout_s" in paths(problems_of(data))


def test_min_max_outside_the_wire_range_is_refused():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["signals"][1]["max"] = 3.0e7  # uint16 * 400 Pa tops out at 26.2 MPa
    probs = problems_of(data)
    hit = [e for p, v, e in probs if p == f"frames[{i}].signals[1].max" and v == 3.0e7]
    assert hit and "[0, 2.6214e+07] Pa" in hit[0], probs


def test_bit_offset_on_a_non_bool_and_zero_scale_are_refused():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["signals"][1]["bit"] = 3
    data["frames"][i]["signals"][2]["scale"] = 0
    got = paths(problems_of(data))
    assert f"frames[{i}].signals[1].bit" in got and f"frames[{i}].signals[2].scale" in got


def test_unknown_key_is_named_with_a_suggestion():
    data = default_data()
    i = frame_index(data, "tpdo1_sensors")
    data["frames"][i]["timout_s"] = 0.005
    probs = problems_of(data)
    assert any(p == f"frames[{i}].timout_s" and "did you mean 'timeout_s'" in e for p, _, e in probs)


def test_counter_must_be_an_unscaled_unsigned_integer():
    data = default_data()
    i = frame_index(data, "rpdo1_command")
    data["frames"][i]["signals"][2]["type"] = "int8"
    assert f"frames[{i}].signals[2].type" in paths(problems_of(data))


def test_a_map_above_70_percent_bus_load_is_refused():
    data = default_data()
    data["bitrate_bps"] = 250_000  # 294 kbit/s worst case does not fit
    probs = problems_of(data)
    hit = [e for p, v, e in probs if p == "bitrate_bps" and v == 250_000]
    assert hit and "at most 70%" in hit[0] and "117.7%" in hit[0]
    data["bitrate_bps"] = 500_000  # 58.8 %: accepted
    m = F.parse_frame_map(data)
    assert F.bus_load(m) == pytest.approx(294150 / 500_000)
    assert F.bus_load(m, 1_000_000) == pytest.approx(0.29415)


def test_load_frame_map_reports_missing_files_and_yaml_errors(tmp_path):
    with pytest.raises(ConfigError) as e1:
        F.load_frame_map(tmp_path / "nope.yaml")
    assert "an existing file" in str(e1.value)
    bad = tmp_path / "bad.yaml"
    bad.write_text("frames: [\n")
    with pytest.raises(ConfigError) as e2:
        F.load_frame_map(bad)
    assert "valid YAML" in str(e2.value) and str(bad) in str(e2.value)


def test_config_load_any_routes_frame_maps_here():
    from presscontrol.config import load_any

    kind, m = load_any(F.DEFAULT_FRAME_MAP)
    assert kind == "frame map" and isinstance(m, F.FrameMap)


# ------------------------------------------------------------------------------------------------ DBC export


def _dbc_roundtrip_db(fm, tmp_path):
    import cantools

    from presscontrol.commands.dbc import frame_map_to_dbc

    path = tmp_path / "map.dbc"
    path.write_text(frame_map_to_dbc(fm))
    return cantools.database.load_file(str(path))


def test_dbc_export_decodes_identically_to_the_codecs(tmp_path):
    fm = F.load_frame_map()
    db = _dbc_roundtrip_db(fm, tmp_path)
    assert {m.frame_id for m in db.messages} == {f.id for f in fm.frames}
    assert db.get_message_by_name("tpdo1_sensors").cycle_time == 1
    assert db.get_message_by_name("heartbeat").cycle_time == 100
    samples = {
        "tpdo1_sensors": {"x1_m": 0.1234567, "p1_pa": 12.3456e6, "p2_pa": 4.4e6},
        "rpdo1_command": {"u_v": -3.21, "holding_valve_open": 1, "alive": 201},
        "emcy": {"emcy_code": 0x7301, "emcy_register": 0x81, "emcy_info": 0xDEADBEEF},
        "heartbeat": {"nmt_state": 127},
    }
    for name, values in samples.items():
        f = fm.by_name[name]
        payload = f.codec.encode(values)
        mine = f.codec.decode(payload)
        theirs = db.get_message_by_name(name).decode(payload, decode_choices=False)
        assert set(theirs) == set(mine)
        for k in mine:
            assert theirs[k] == pytest.approx(mine[k], rel=1e-12, abs=1e-12), (name, k)
        # and cantools' encoding of our decoded values gives the same bytes
        assert db.get_message_by_name(name).encode(mine, strict=False) == payload


@settings(max_examples=40, deadline=None)
@given(a=st.integers(-0x8000, 0x7FFF), b=st.integers(0, 0xFFFF), c=st.integers(-0x80000000, 0x7FFFFFFF),
       f0=st.booleans(), f5=st.booleans(), fl=st.floats(-1e6, 1e6, width=32))
def test_dbc_export_of_mixed_byte_orders_and_floats(tmp_path_factory, a, b, c, f0, f5, fl):
    import cantools  # noqa: F401

    data = default_data()
    data["frames"].append({"name": "probe", "id": 0x390, "direction": "rx", "dlc": 8, "signals": [
        dict(name="s_le", start_byte=0, type="int16", scale=0.5, offset=-3.0),
        dict(name="s_be", start_byte=2, type="uint16", byte_order="big", scale=400.0),
        dict(name="f0", start_byte=4, bit=0, type="bool"),
        dict(name="f5", start_byte=4, bit=5, type="bool"),
        dict(name="s_u8", start_byte=5, type="int8"),
    ]})
    data["frames"].append({"name": "probe2", "id": 0x391, "direction": "rx", "dlc": 8, "signals": [
        dict(name="s_be32", start_byte=0, type="int32", byte_order="big", scale=1e-7),
        dict(name="s_fl", start_byte=4, type="float32", byte_order="big"),
    ]})
    fm = F.parse_frame_map(data)
    db = _dbc_roundtrip_db(fm, tmp_path_factory.mktemp("dbc"))
    p1 = bytearray(8)
    struct.pack_into("<h", p1, 0, a)
    struct.pack_into(">H", p1, 2, b)
    p1[4] = int(f0) | int(f5) << 5
    p1[5] = a & 0xFF
    p2 = struct.pack(">if", c, fl)
    for name, payload in (("probe", bytes(p1)), ("probe2", p2)):
        mine = fm.by_name[name].codec.decode(payload)
        theirs = db.get_message_by_name(name).decode(payload, decode_choices=False)
        for k in mine:
            assert theirs[k] == pytest.approx(mine[k], rel=1e-9, abs=1e-12), (name, k, payload.hex())


def test_pressctl_dbc_writes_a_file_and_refuses_a_bad_map(tmp_path, capsys):
    from presscontrol.cli import main

    out = tmp_path / "x.dbc"
    assert main(["dbc", "--out", str(out)]) == 0
    assert "BO_ 400 tpdo1_sensors: 8 IoNode" in out.read_text()
    bad = tmp_path / "bad.yaml"
    data = default_data()
    data["frames"][frame_index(data, "tpdo2_status")]["id"] = 0x190
    bad.write_text(yaml.safe_dump(data))
    assert main(["dbc", "--frame-map", str(bad), "--out", str(tmp_path / "y.dbc")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: frames[3].id: got 400" in err
