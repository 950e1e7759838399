"""Issue 9, configuration: every file a clumsy or hostile operator can write is refused with exit 2 and a
message naming the file and the key path (or line), never a traceback, a hang or a silent default."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.config import RK4_STEP_LIMIT, load_any, load_press_config, load_scenario, plant_step_problems
from presscontrol.errors import MAX_SHOWN, ConfigError, show_value
from presscontrol.params import ContactLoad
from presscontrol.yamlio import MAX_BYTES, MAX_DEPTH, MAX_NODES, BadScalar, parse_yaml, read_yaml

ROOT = Path(__file__).resolve().parents[2]
PRESS = ROOT / "config" / "press.yaml"
SCN = ROOT / "config" / "scenarios"
FRAMES = ROOT / "config" / "frames" / "canopen-aio.yaml"


def press_text() -> str:
    """config/press.yaml with its frame map path made absolute (so that a copy in tmp_path still finds it)."""
    return PRESS.read_text().replace("frame_map: frames/canopen-aio.yaml", f"frame_map: {FRAMES}")


def write(tmp_path, text, name="press.yaml") -> Path:
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def refused(path, *, environment=True) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        if environment:
            load_any(path)
        else:
            load_press_config(path)
    err = info.value
    assert str(path) in str(err)
    return err


def paths(err: ConfigError) -> list[str]:
    return [p for p, _, _ in err.problems]


def check_exit(capsys, path) -> str:
    assert main(["config", "check", str(path)]) == 2
    return capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ bytes


def test_non_utf8_file_names_file_line_and_byte(tmp_path, capsys):
    p = write(tmp_path, press_text().encode().replace(b"mass_kg: 175.0", b"mass_kg: 175\xff0"))
    err = check_exit(capsys, p)
    assert str(p) in err and "UTF-8" in err and "0xFF" in err and "line 6" in err


def test_binary_file_is_refused(tmp_path, capsys):
    p = write(tmp_path, b"\x7fELF\x02\x01\x01\x00" + bytes(range(256)) * 4)
    err = check_exit(capsys, p)
    assert str(p) in err and "NUL" in err


def test_control_characters_and_oversized_files(tmp_path):
    assert "U+0007" in str(refused(write(tmp_path, "press:\n  mass_kg: \x07\n")))
    big = write(tmp_path, "a: 1\n" + "#" * (MAX_BYTES + 10), name="big.yaml")
    assert "at most" in str(refused(big))


def test_directory_and_missing_file(tmp_path):
    assert "regular file" in str(refused(tmp_path))
    assert "an existing file" in str(refused(tmp_path / "none.yaml"))


# ------------------------------------------------------------------------------------------------ structure


@pytest.mark.parametrize("nest", ["[" * 900 + "]" * 900, "{a: " * 900 + "1" + "}" * 900,
                                  "".join(f"\n{'  ' * (i + 1)}k{i}:" for i in range(900)) + " 1"])
def test_deep_nesting_is_refused_with_its_line(tmp_path, capsys, nest):
    p = write(tmp_path, press_text() + "\nextra: " + nest + "\n")
    err = check_exit(capsys, p)
    assert f"at most {MAX_DEPTH} levels" in err and "line" in err


BOMB = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{n}: &{n} [{', '.join(['*' + p] * 9)}]\n" for p, n in zip("abcdefgh", "bcdefghi"))


def test_alias_bomb_is_refused_while_composing_and_the_message_is_short(tmp_path, capsys):
    # 9^9 = 387 million values once expanded: refused from the composed graph (linear in the file)
    p = write(tmp_path, BOMB)
    err = check_exit(capsys, p)
    assert f"at most {MAX_NODES} values" in err and len(err) < 1000
    # the same bomb under a list-valued key of a real configuration
    p = write(tmp_path, press_text().replace("cpu_affinity: []", "cpu_affinity: *i").replace("loop:\n", BOMB.replace("\n", "\n  ").join(["loop:\n  bomb:\n    ", "\n"]), 1))
    assert "values" in str(refused(p))


def test_recursive_anchor_is_refused(tmp_path):
    assert "contains itself" in str(refused(write(tmp_path, "a: &x [1, *x]\n")))
    assert "contains itself" in str(refused(write(tmp_path, "a: &x {b: *x}\n")))


def test_the_error_formatter_never_renders_a_whole_value():
    # a 9^12-leaf structure of shared lists and a 5000-digit integer: repr() of either would not finish (or
    # raise); the message shows a bounded part
    v = ["x"]
    for _ in range(12):
        v = [v] * 9
    err = ConfigError([("a", v, "a number"), ("b", 10 ** 5000, "a number"), ("c", "y" * 10**6, "a string")])
    lines = str(err).splitlines()
    assert len(lines) == 3 and all(len(line) < MAX_SHOWN + 60 for line in lines)
    assert "digits" in show_value(10 ** 5000)


def test_duplicate_keys_are_refused_naming_the_key_and_both_lines(tmp_path, capsys):
    p = write(tmp_path, press_text() + "\nsafety:\n  enabled: false\n")
    err = check_exit(capsys, p)
    assert f"{p}: safety: got \"a second 'safety' at line" in err and "the first 'safety' is at line" in err
    nested = press_text().replace("  enabled: true ", "  enabled: true\n  enabled: false ")
    assert paths(refused(write(tmp_path, nested))) == ["safety.enabled"]
    # the same key spelt two ways (YAML 1.1 reads both as the integer 1)
    assert "a second 1" in str(refused(write(tmp_path, "a: {1: x, 0x1: y}\n", name="s.yaml")))


def test_merge_keys_may_be_overridden():
    assert parse_yaml("base: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n")["c"] == {"x": 3, "y": 2}


# ------------------------------------------------------------------------------------------------ scalars


@pytest.mark.parametrize("literal, shown", [
    ("1" * 5000, "5000 digits"),            # int(): ValueError above 4300 digits
    ("9" * 400, "400 digits"),              # float(): OverflowError above 1e308
    ("!!float abc", "not a number"),
    ("!!int 12abc", "not an integer"),
    ("!!bool maybe", "not true or false"),
    ("!!timestamp 2020-13-45", "not a date"),
])
def test_unbuildable_scalars_are_named_by_key(tmp_path, capsys, literal, shown):
    p = write(tmp_path, press_text().replace("mass_kg: 175.0 ", f"mass_kg: {literal} "))
    err = check_exit(capsys, p)
    assert f"{p}: press.mass_kg: got" in err and shown in err and "expected a number in [1, 1e+06] kg" in err


def test_bad_scalar_is_a_value_not_an_exception():
    v = parse_yaml("a: !!float abc\nb: " + "7" * 99)
    assert isinstance(v["a"], BadScalar) and isinstance(v["b"], BadScalar) and "99 digits" in repr(v["b"])


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system ['true']", "!!python/name:os.system",
                                 "!!python/tuple [1, 2]", "!mytag 1"])
def test_python_and_local_tags_are_refused_by_key(tmp_path, capsys, tag):
    p = write(tmp_path, press_text().replace("mass_kg: 175.0 ", f"mass_kg: {tag} "))
    err = check_exit(capsys, p)
    assert f"{p}: press.mass_kg: got 'the tag" in err


def test_unhashable_load_type_is_named(tmp_path, capsys):
    (tmp_path / "press.yaml").write_text(press_text())
    p = write(tmp_path, "press_config: press.yaml\nloads: [{type: [1]}, {type: {a: 1}}]\n", name="s.yaml")
    err = check_exit(capsys, p)
    assert "loads[0].type: got [1], expected one of 'step'" in err and "loads[1].type" in err


# ------------------------------------------------------------------------------------------------ what a file must declare


def test_an_empty_press_configuration_says_what_it_must_declare(tmp_path, capsys):
    err = check_exit(capsys, write(tmp_path, ""))
    for section in ("press", "sensors", "loop", "control", "safety"):
        assert f": {section}: got nothing (key missing)" in err


def test_every_truncation_of_the_press_configuration_is_refused(tmp_path):
    text = press_text()
    lines = text.splitlines(keepends=True)
    content = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    last = content[-1]
    cuts = [sum(len(ln) for ln in lines[:i]) for i in range(last + 1)]            # at every line boundary
    cuts += [sum(len(ln) for ln in lines[:i]) + len(lines[i]) // 2 for i in content]  # in the middle of a line
    passed = []
    for n in sorted(set(cuts)):
        p = write(tmp_path, text[:n])
        try:
            load_press_config(p)
        except ConfigError as exc:
            assert str(p) in str(exc)
        else:
            passed.append(n)
    assert passed == [], f"truncated at {passed} and accepted"
    load_press_config(write(tmp_path, text))  # the whole file is fine


def test_a_missing_key_in_a_complete_section_is_named(tmp_path):
    err = refused(write(tmp_path, press_text().replace("  bulk_modulus_pa: 1.2e+9", "  #")), environment=False)
    assert paths(err) == ["press.bulk_modulus_pa"] and "required" in err.problems[0][2]


# ------------------------------------------------------------------------------------------------ cross-checks


@pytest.mark.parametrize("old, new, key", [
    ("p1_max_pa: 2.1e+7", "p1_max_pa: 3.0e+7", "safety.p1_max_pa"),                 # above the 25 MPa transducer
    ("p2_max_pa: 2.1e+7", "p2_max_pa: 2.6e+7", "safety.p2_max_pa"),
    ("force_max_n: 1.05e+5", "force_max_n: 2.0e+5", "safety.force_max_n"),          # beyond A1 x 25 MPa
    ("force_min_n: -7.0e+4", "force_min_n: -9.0e+4", "safety.force_min_n"),
    ("pressure_margin_pa: 5.0e+5", "pressure_margin_pa: 7.0e+6", "safety.pressure_margin_pa"),  # a broken wire reads -6.25 MPa
    ("range_max_m: 0.25", "range_max_m: 0.15", "sensors.position.range_max_m"),      # shorter than the 0.21 m stroke
    ("range_min_m: -0.01", "range_min_m: 0.02", "sensors.position.range_min_m"),
    ("position_margin_m: 5.0e-3", "position_margin_m: 0.05", "safety.position_margin_m"),
    ("resolution_m: 1.0e-6", "resolution_m: 5.0e-324", "sensors.position.resolution_m"),
    ("noise_rms_pa: 2500.0", "noise_rms_pa: 1.0e-300", "sensors.pressure.noise_rms_pa"),
    ("spin_us: 100.0", "spin_us: 1500.0", "loop.spin_us"),                          # longer than the 1 ms period
    ("velocity_filter_hz: 100.0", "velocity_filter_hz: 600.0", "control.velocity_filter_hz"),
    ("frozen_u_min_v: 0.0 ", "frozen_u_min_v: 1.0e-300 ", "safety.frozen_u_min_v"),
])
def test_values_in_range_that_contradict_the_press_are_refused(tmp_path, old, new, key):
    text = press_text()
    assert old in text
    assert paths(refused(write(tmp_path, text.replace(old, new)))) == [key]


@pytest.mark.parametrize("service, key", [
    ("soft_limit_margin_m: 0.15", "service.soft_limit_margin_m"),   # 2 x 0.15 m > the 0.21 m stroke
    ("socket_mode: 0o777", "service.socket_mode"),
    ("socket_mode: 0o662", "service.socket_mode"),
    ("socket_mode: 0o060", "service.socket_mode"),
    ("move_speed_max_mps: 0.2", "service.move_speed_max_mps"),     # above the 0.15 m/s over-speed limit
    ("jog_speed_max_mps: 0.5", "service.jog_speed_max_mps"),
    ("socket_group: 'no such group!'", "service.socket_group"),
    ("socket_group: nosuchgroup4711", "service.socket_group"),     # well formed, but not on this machine
    ("capture_pre_s: 29.8", "service.capture_post_s"),
])
def test_service_settings_are_cross_checked(tmp_path, capsys, service, key):
    p = write(tmp_path, press_text() + f"\nservice:\n  {service}\n")
    assert paths(refused(p)) == [key]
    assert key in check_exit(capsys, p)


def test_socket_mode_0777_names_the_mode(tmp_path):
    err = refused(write(tmp_path, press_text() + "\nservice:\n  socket_mode: 0o777\n"))
    assert "got '0777'" in str(err) and "others" in str(err)


def test_missing_or_bad_frame_map_is_refused_by_config_check(tmp_path, capsys):
    p = write(tmp_path, press_text().replace(str(FRAMES), "frames/nope.yaml"))
    load_press_config(p)  # on its own (pressctl sim) the frame map is not needed...
    err = check_exit(capsys, p)  # ...but config check and pressd look for it
    assert "frame_map: got 'frames/nope.yaml'" in err and "an existing file" in err
    bad = write(tmp_path, FRAMES.read_text().replace("id: 0x190", "id: 0x990"), name="fm.yaml")
    err = check_exit(capsys, write(tmp_path, press_text().replace(str(FRAMES), str(bad))))
    assert "frame_map" in err and "frames[2].id" in err


def test_loop_rate_must_match_the_frame_maps_sync(tmp_path):
    assert paths(refused(write(tmp_path, press_text().replace("rate_hz: 1000.0", "rate_hz: 500.0")))) == ["loop.rate_hz"]


# ------------------------------------------------------------------------------------------------ the plant's integrator


def _workpiece_with(stiffness):
    ls = load_scenario(SCN / "workpiece.yaml")
    loads = (ContactLoad(onset_m=0.1, stiffness_npm=stiffness, damping_nspm=2e4),)
    return ls, dataclasses.replace(ls.scenario, loads=loads)


def _spurious_speed(ls, scn) -> float:
    """Largest |velocity| of the simulated ram pressed against the workpiece by a constant small command
    (it should come to rest): an unresolved contact mode makes it bounce."""
    from presscontrol.sim.plant import Plant

    p = Plant(ls.config.press, scn.plant, scn.sensors, scn.loads, seed=1)
    p.reset(0.1)
    peak = 0.0
    for k in range(2000):
        p.step(0.5)
        if k > 1000:
            peak = max(peak, abs(p.x2_mps)) if math.isfinite(p.x2_mps) else math.inf
    return peak


def test_contact_stiffness_beyond_the_rk4_step_is_refused_and_would_have_misbehaved(tmp_path):
    ls, ok = _workpiece_with(2e10)
    _, bad = _workpiece_with(4e10)
    assert plant_step_problems(ok, ls.config.press) == []
    probs = plant_step_problems(bad, ls.config.press)
    assert [p[0] for p in probs] == ["loads[0].stiffness_npm"] and str(RK4_STEP_LIMIT) in probs[0][2]
    assert _spurious_speed(ls, ok) < 1e-6          # comes to rest against the part
    assert _spurious_speed(ls, bad) > 1e-3         # bounces: the step does not resolve the contact
    text = (SCN / "workpiece.yaml").read_text().replace("press_config: ../press.yaml", f"press_config: {PRESS}")
    p = write(tmp_path, text.replace("stiffness_npm: 2.0e+7", "stiffness_npm: 1.0e+11"), name="w.yaml")
    assert paths(refused(p)) == ["loads[0].stiffness_npm"]


def test_relief_flow_gain_beyond_the_rk4_step_is_refused(tmp_path):
    text = (SCN / "paper-I.yaml").read_text().replace("press_config: ../press.yaml", f"press_config: {PRESS}")
    p = write(tmp_path, text.replace("flow_gain: 1.0e-9", "flow_gain: 1.0e-6"), name="s.yaml")
    assert paths(refused(p)) == ["plant.relief.flow_gain"]


def test_every_shipped_file_passes():
    for f in [PRESS, FRAMES, *sorted(SCN.glob("*.yaml"))]:
        load_any(f)


# ------------------------------------------------------------------------------------------------ pressd start-up


def _pressd(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "presscontrol.service.daemon", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def test_pressd_refuses_bad_start_up_with_exit_2(tmp_path):
    cfg = write(tmp_path, press_text())
    base = ["--config", str(cfg), "--backend", "inprocess", "--scenario", str(SCN / "paper-II.yaml")]
    long_sock = tmp_path / ("s" * 120 + ".sock")
    r = _pressd(*base, "--socket", str(long_sock))
    assert r.returncode == 2 and "--socket" in r.stderr and "at most 107" in r.stderr and "Traceback" not in r.stderr
    afile = write(tmp_path, "x", name="not-a-dir")
    r = _pressd(*base, "--socket", str(tmp_path / "p.sock"), "--record-dir", str(afile / "rec"))
    assert r.returncode == 2 and "--record-dir" in r.stderr and "Traceback" not in r.stderr
    r = _pressd(*base, "--socket", str(afile))
    assert r.returncode == 2 and "not a socket" in r.stderr and afile.exists()
    grp_cfg = write(tmp_path, press_text() + "\nservice:\n  socket_group: nosuchgroup4711\n", name="g.yaml")
    r = _pressd("--config", str(grp_cfg), *base[2:], "--socket", str(tmp_path / "p.sock"))
    assert r.returncode == 2 and "service.socket_group" in r.stderr and "Traceback" not in r.stderr


def test_frames_does_not_import_config():
    # issue 8 item 8: config -> io.can -> frames -> config was a cycle; YAML reading is the leaf yamlio
    code = "import sys, presscontrol.frames, presscontrol.yamlio; print('presscontrol.config' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.stdout.strip() == "False", r.stderr
    import presscontrol.yamlio as Y

    imported = {n for n in vars(Y).values() if getattr(n, "__module__", "").startswith("presscontrol.")}
    assert {n.__module__ for n in imported} <= {"presscontrol.errors", "presscontrol.yamlio"}


def test_read_yaml_top_level_must_be_a_mapping(tmp_path):
    assert read_yaml(write(tmp_path, "# nothing\n")) == {}
    with pytest.raises(ConfigError, match="mapping at the top level"):
        read_yaml(write(tmp_path, "- 1\n"))


def test_strings_and_lists_are_bounded(tmp_path):
    (tmp_path / "press.yaml").write_text(press_text())
    p = write(tmp_path, "press_config: press.yaml\ndescription: '" + "d" * 5000 + "'\n", name="s.yaml")
    assert paths(refused(p)) == ["description"]
    many = "[" + ", ".join(["0"] * 1500) + "]"
    assert paths(refused(write(tmp_path, press_text().replace("cpu_affinity: []", f"cpu_affinity: {many}")))) == ["loop.cpu_affinity"]
    assert paths(refused(write(tmp_path, press_text().replace("cpu_affinity: []", "cpu_affinity: [0, 4096]")))) == ["loop.cpu_affinity[1]"]


@pytest.mark.parametrize("content, said", [
    (b"t_s,force_n\n0,1\n1,\xff\n", "UTF-8"),
    (b"t_s,force_n\n0,1\x00\n", "NUL"),
    (b't_s,force_n\n0,"' + b"9" * 200_000 + b'"\n', "field larger than field limit"),
    (b"t_s,force_n\n0,1\n1,1e400\n", "a finite number"),
])
def test_a_bad_force_series_is_refused_by_config_check(tmp_path, capsys, content, said):
    (tmp_path / "press.yaml").write_text(press_text())
    (tmp_path / "f.csv").write_bytes(content)
    p = write(tmp_path, "press_config: press.yaml\nloads: [{type: csv, file: f.csv}]\n", name="s.yaml")
    err = check_exit(capsys, p)
    assert "loads[0].file" in err and said in err and "Traceback" not in err


def test_the_frame_map_must_carry_what_the_monitors_look_for(tmp_path):
    # over CAN the node clamps a reading to the signal's range: a limit at or above it is never seen
    fm = write(tmp_path, FRAMES.read_text().replace("max: 2.6e+7,\n         doc: \"cap-side", "max: 2.0e+7,\n         doc: \"cap-side"), name="fm.yaml")
    assert "max: 2.0e+7" in fm.read_text()
    p = write(tmp_path, press_text().replace(str(FRAMES), str(fm)))
    assert paths(refused(p)) == ["safety.p1_max_pa"]
    fm2 = write(tmp_path, FRAMES.read_text().replace("min: -0.05, max: 1.0", "min: -0.05, max: 0.1"), name="fm2.yaml")
    assert paths(refused(write(tmp_path, press_text().replace(str(FRAMES), str(fm2))))) == ["frame_map"]


def test_a_simulated_position_transducer_must_cover_the_stroke(tmp_path):
    (tmp_path / "press.yaml").write_text(press_text())
    p = write(tmp_path, "press_config: press.yaml\nsensors: {position: {range_max_m: 0.1}}\n", name="s.yaml")
    assert paths(refused(p)) == ["sensors.position.range_max_m"]


def test_a_frame_map_truncated_before_its_frames_is_checked_as_a_frame_map(tmp_path, capsys):
    text = FRAMES.read_text()
    p = write(tmp_path, text[: text.index("frames:")], name="fm.yaml")
    err = check_exit(capsys, p)
    assert "frames: got nothing (key missing)" in err and "press" not in err.split("\n", 1)[1]
