"""``pressctl identify``: fit the press model to a recorded identification stroke.

    pressctl identify --csv FILE [--config FILE] [--scenario FILE] [--json] [--out PATCH.yaml]
                      [--scenario-out SCN.yaml]

Replays the recorded command through the simulator's own equations (``presscontrol/sim/plant.py``) in 1 s
windows started from the recorded state and fits flow gain per edge, overlap, null leakage, bulk modulus,
viscous, Coulomb and Stribeck friction and the moving mass to the measured position and pressures
(``presscontrol/ident/fit.py``). Prints each value with its 95 % interval and the replay error before (the
configuration's model) and after. ``--json`` prints the values under their configuration key paths, SI units;
``--out`` writes a patch of the press configuration (``patch_of:``) with the identified ``press:`` values
(``pressctl config check`` accepts it; the changed keys listed at its top), with the plant-side values (edges, overlap, leakage, Stribeck: scenario keys today) beside it as a commented block.
``--scenario-out`` writes a scenario whose plant is the identified press against the configuration's model
(deviations, edges, overlap, leakage, Stribeck; the reference and sensors of ``--scenario`` if given): for
``pressctl sim`` and ``pressctl tune`` on the identified press. ``--scenario`` supplies the valve's data-sheet
dynamics and the computation delay (its plant's deviations are not used). Bad input exits 2 and writes nothing.
"""

from __future__ import annotations

import os
import argparse
import json
import math
import sys
from pathlib import Path

#: the fitted values a press configuration has a key for (the rest are plant keys of a scenario today)
PRESS_KEYS = ("press.mass_kg", "press.bulk_modulus_pa", "press.flow_gain", "press.viscous_damping_nspm",
              "press.coulomb_friction_n")


#: the most optimiser steps --max-steps may ask for (8-10 are typical; each costs ~11 replays of the stroke)
MAX_STEPS = 200


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a positive integer") from None
    if not 1 <= v <= MAX_STEPS:
        shown = text if len(text) <= 20 else text[:12] + f"...({len(text)} characters)"
        raise argparse.ArgumentTypeError(f"got {shown!r}, expected a whole number in [1, {MAX_STEPS}]")
    return v


def add_parser(sub) -> None:
    from presscontrol.commands._args import positive_seconds

    p = sub.add_parser("identify", help="fit the press model (flow gains, overlap, leakage, bulk modulus, friction, mass) to a recorded stroke",
                       description=__doc__.split("\n\n", 1)[1].strip() if __doc__ else None)
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--csv", metavar="FILE",
                      help="recorded stroke: t_s, u_v and the measured x1_m, p1_pa, p2_pa (a capture, pressctl run or sim file)")
    what.add_argument("--stroke", metavar="RECIPE",
                      help="run this identification stroke (config/recipes/identify.yaml) on the press through pressd: "
                           "move to its window centre, run it, print the CSV pressd recorded (fit it with --csv)")
    from presscontrol.commands.operator import DEFAULT_SOCKET

    p.add_argument("--socket", default=DEFAULT_SOCKET, metavar="PATH",
                   help=f"--stroke: pressd's socket (default {DEFAULT_SOCKET}; env PRESSD_SOCKET)")
    p.add_argument("--speed", type=float, default=10.0, metavar="MM/S",
                   help="--stroke: speed of the move to the window centre in mm/s (default 10)")
    p.add_argument("--timeout", type=float, default=120.0, metavar="S",
                   help="--stroke: longest wait for the stroke and its record in s (default 120)")
    p.add_argument("--config", metavar="FILE", default="config/press.yaml",
                   help="press configuration the fit starts from (default config/press.yaml)")
    p.add_argument("--scenario", metavar="FILE", default=None,
                   help="scenario giving the valve's bandwidth/damping, Stribeck velocity and computation delay")
    p.add_argument("--window", metavar="S", type=positive_seconds, default=1.0, help="replay window in s (default 1)")
    p.add_argument("--max-steps", metavar="N", type=_positive_int, default=30,
                   help="most optimiser steps (each costs about 11 replays of the stroke; default 30, 8-10 are typical, at most 200)")
    p.add_argument("--json", action="store_true", help="print the result as JSON (values under their key paths, SI)")
    p.add_argument("--out", metavar="PATCH.yaml", default=None, help="write a press-configuration patch (patch_of: the --config) with the identified values")
    p.add_argument("--scenario-out", metavar="SCN.yaml", default=None,
                   help="write a scenario of the identified press (for pressctl sim / tune)")
    p.set_defaults(func=run)


def run(args) -> int:
    if args.stroke is not None:
        return run_stroke(args)
    from presscontrol.config import load_press_config, load_scenario
    from presscontrol.errors import ConfigError
    from presscontrol.ident.fit import BaseModel, identify, read_recording

    inputs = (args.csv, args.config, args.scenario)
    out = _out_path("--out", args.out, inputs)
    scn_out = _out_path("--scenario-out", args.scenario_out, inputs + (args.out,))
    if not os.path.isfile(args.config):
        raise ConfigError([("--config", args.config, "an existing press configuration file")])
    cfg = load_press_config(args.config)
    scn = None
    if args.scenario is not None:
        if not os.path.isfile(args.scenario):
            raise ConfigError([("--scenario", args.scenario, "an existing scenario YAML file")])
        scn = load_scenario(args.scenario).scenario
    elif scn_out is not None:
        raise ConfigError([("--scenario-out", str(scn_out), "--scenario too (its reference, sensors and valve data "
                            "make the identified press's scenario)")])
    if args.window > 30.0:
        raise ConfigError([("--window", args.window, "a replay window of at most 30 s")])
    rec = read_recording(args.csv)
    if rec.dt_s > 0.01:
        raise ConfigError([("--csv", args.csv, f"a recording at 100 Hz or faster (its sample period is {rec.dt_s * 1e3:g} ms)")])
    base = BaseModel.from_config(cfg, scn)
    res = identify(rec, base, window_s=args.window, max_nfev=args.max_steps)
    finite = all(math.isfinite(v) for v in res.values.values())
    if not finite:
        print(f"pressctl identify: the fit did not converge ({res.status}); nothing written", file=sys.stderr)
        return 1
    from presscontrol.commands._args import write_replacing

    if out is not None:
        text = patch_text(res, args.csv, args.config, out)
        write_replacing(out, lambda tmp: tmp.write_text(text))
    if scn_out is not None:
        write_replacing(scn_out, lambda tmp: write_scenario(tmp, res, scn, args.config, args.csv, final=scn_out))
    if args.json:
        doc = res.to_json()
        doc["csv"] = args.csv
        doc["config"] = args.config
        if out is not None:
            doc["out"] = str(out)
        if scn_out is not None:
            doc["scenario_out"] = str(scn_out)
        print(json.dumps(doc, indent=2))
    else:
        print(format_result(res, args.csv, str(out) if out else None))
    return 0


def _interrupted(c) -> int:
    """Ctrl-C during the move to the window centre or the stroke: stop (the controller holds), exit 1."""
    from presscontrol.commands.operator import EXIT_REFUSED

    r = c.request({"cmd": "stop"})
    print(f"pressctl identify: interrupted: stop {'sent (the controller holds)' if r.get('ok') else 'refused: ' + str(r.get('error'))}",
          file=sys.stderr)
    return EXIT_REFUSED


def run_stroke(args) -> int:
    """``--stroke RECIPE``: run the identification stroke through pressd (the daemon checks the recipe against
    its press configuration; the axis must be enabled). A move to the window's centre first (if the ram is not
    within a tenth of the window of it), then the stroke; the daemon records every cycle of it into a CSV in its
    record directory, whose path is printed (``--json``: the status record of the stroke). Ctrl-C sends stop
    (the controller takes over and holds). Exit 0 when the stroke ran to its end and its record was written."""
    import os
    import time

    from presscontrol.commands.operator import (EXIT_OK, EXIT_REFUSED, EXIT_UNREACHABLE, EXIT_USAGE, Connection,
                                                Unreachable)
    from presscontrol.errors import PressControlError
    from presscontrol.ident.stroke import load_stroke

    def usage(msg):
        print(f"pressctl identify: error: {msg}", file=sys.stderr)
        return EXIT_USAGE

    path = os.path.abspath(args.stroke)
    if not os.path.isfile(path):
        return usage(f"--stroke {args.stroke}: no such file")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        return usage(f"--timeout {args.timeout}: expected a number of seconds > 0")
    if not (math.isfinite(args.speed) and args.speed > 0):
        return usage(f"--speed {args.speed}: expected a speed in mm/s > 0")
    for flag in ("out", "scenario_out"):
        if getattr(args, flag):
            return usage(f"--{flag.replace('_', '-')}: with --csv (fit the record --stroke writes)")
    try:
        stroke = load_stroke(path)  # the daemon checks it against its own press configuration
    except PressControlError as exc:
        return usage(str(exc))

    def say(msg):
        if not args.json:
            print(msg, file=sys.stderr)

    try:
        c = Connection(args.socket)
    except Unreachable as exc:
        print(f"pressctl identify: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    try:
        st = c.request({"cmd": "status"})
        if st.get("state") != "HOLDING":
            print(f"pressctl identify: the axis is {st.get('state')}: enable it and let it hold first (pressctl enable)",
                  file=sys.stderr)
            return EXIT_REFUSED
        seen = int((st.get("identify") or {}).get("count") or 0)
        x = st.get("x1_m")
        if x is None or abs(x - stroke.centre_m) > 0.1 * stroke.window_m:
            rep = c.request({"cmd": "start", "to_m": stroke.centre_m, "speed_mps": args.speed * 1e-3})
            if not rep.get("ok"):
                err = str(rep.get("error"))
                if err.startswith("field 'speed_mps'"):  # a bad --speed: the daemon's limits named, exit 2
                    return usage(f"--speed {args.speed:g} mm/s: refused by pressd: {err}")
                print(f"pressctl identify: the move to the window centre {stroke.centre_m * 1e3:g} mm was refused: "
                      f"{err}", file=sys.stderr)
                return EXIT_REFUSED
            say(f"identify: moving to the window centre {stroke.centre_m * 1e3:g} mm")
            t_end = time.monotonic() + args.timeout
            try:
                while True:
                    time.sleep(0.1)
                    st = c.request({"cmd": "status"})
                    if st.get("state") == "HOLDING":
                        break
                    if st.get("state") != "MOVING" or time.monotonic() > t_end:
                        print(f"pressctl identify: the move to the centre ended {st.get('state')}"
                              + (f" ({', '.join(st.get('faults') or [])})" if st.get("faults") else ""), file=sys.stderr)
                        if st.get("state") == "MOVING":  # timed out: never leave the ram moving
                            c.request({"cmd": "stop"})
                        return EXIT_REFUSED
            except KeyboardInterrupt:
                return _interrupted(c)
        rep = c.request({"cmd": "identify", "recipe": path})
        if not rep.get("ok"):
            err = str(rep.get("error"))
            print(f"pressctl identify: refused: {err}", file=sys.stderr)
            return EXIT_USAGE if err.startswith("field 'recipe'") else EXIT_REFUSED
        say(f"identify: stroke started ({rep.get('duration_s')} s, window {rep['window_m'][0] * 1e3:g}-"
            f"{rep['window_m'][1] * 1e3:g} mm; Ctrl-C stops it and holds)")
        t_end = time.monotonic() + args.timeout
        try:
            while True:
                time.sleep(0.2)
                st = c.request({"cmd": "status"})
                idn = st.get("identify") or {}
                if int(idn.get("count") or 0) > seen:
                    break
                if time.monotonic() > t_end:
                    print(f"pressctl identify: no record after {args.timeout:g} s (state {st.get('state')})", file=sys.stderr)
                    return EXIT_REFUSED
        except KeyboardInterrupt:
            return _interrupted(c)
        last = idn.get("last") or {}
        if args.json:
            print(json.dumps({"ok": bool(last.get("done") and not last.get("error")), "cmd": "identify", **last}))
        elif last.get("error"):
            print(f"pressctl identify: the stroke's record was not written: {last['error']}", file=sys.stderr)
        else:
            print(f"stroke {'done' if last.get('done') else 'ENDED EARLY: ' + str(last.get('reason'))}: "
                  f"{last.get('rows')} rows, {last.get('span_s')} s" + (" (TRUNCATED)" if last.get("truncated") else ""))
            print(last.get("path"))
            if last.get("done"):
                print(f"fit it: pressctl identify --csv {last.get('path')} --out identified.yaml", file=sys.stderr)
        return EXIT_OK if last.get("done") and not last.get("error") and not last.get("truncated") else EXIT_REFUSED
    except Unreachable as exc:
        print(f"pressctl identify: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        c.close()


def _out_path(flag: str, value, inputs=()):
    """An output file of this command (None: not asked for): never a directory, a symbolic link, a device, or
    one of the files it reads (the recording, the configuration, the scenario)."""
    from presscontrol.commands._args import output_file

    return None if value is None else output_file(flag, value, not_same_as=inputs)


def write_scenario(path: Path, res, scenario, config_path: str, csv_path: str, final=None) -> None:
    """A scenario of the identified press: ``scenario`` (reference, sensors, loads, valve dynamics) with its
    plant replaced by the identified one, as factors of the configuration's model. ``final``: where the file will
    end up, if ``path`` is a temporary beside it (its relative press_config is computed from there)."""
    import dataclasses
    import os

    import yaml

    from presscontrol.params import to_mapping

    plant_p, _ = res.base.plant_params(res.theta)
    plant_p = dataclasses.replace(plant_p, relief=scenario.plant.relief, cavitation_pa=scenario.plant.cavitation_pa,
                                  initial_position_m=scenario.plant.initial_position_m,
                                  friction=dataclasses.replace(plant_p.friction, seal_coefficient=0.0))
    plant_p = dataclasses.replace(plant_p, valve=_below_floor_to_zero(plant_p.valve))
    data = to_mapping(dataclasses.replace(scenario, plant=plant_p, identify=None))
    data["description"] = f"identified from {Path(csv_path).name}: {scenario.description}"[:200]
    data["press_config"] = os.path.relpath(Path(config_path).resolve(), Path(final or path).resolve().parent)
    data.pop("identify", None)
    offset = res.si["force_offset"]
    head = (f"# The press identified by pressctl identify from {csv_path} (replay error x1 RMS "
            f"{res.after['rms_x1_m'] * 1e6:.2f} um), as a plant against the model of {config_path}.\n"
            f"# Fitted constant force offset {offset:.0f} N (transducer offsets, a constant load): not a plant key, left out.\n")
    path.write_text(head + yaml.safe_dump(data, sort_keys=False))


def _declared_floor_or_zero(record_cls, name: str, value: float) -> float:
    """``value``, or 0 where it lies between 0 and the key's declared physical floor (a key where 0 means none)."""
    import dataclasses

    meta = {f.name: f.metadata for f in dataclasses.fields(record_cls)}[name]
    lo = meta.get("lo")
    return 0.0 if meta.get("zero_ok") and lo is not None and 0.0 < abs(value) < lo else value


def _below_floor_to_zero(record):
    """A record with every fitted value that lies between 0 and its key's declared physical floor (a key where 0
    means none, e.g. an overlap of 5e-7 V) written as 0: below the floor the fit cannot tell it from none."""
    import dataclasses

    changes = {}
    for f in dataclasses.fields(record):
        lo, v = f.metadata.get("lo"), getattr(record, f.name)
        if f.metadata.get("zero_ok") and isinstance(v, float) and lo is not None and 0.0 < abs(v) < lo:
            changes[f.name] = 0.0
    return dataclasses.replace(record, **changes) if changes else record


def _g(v: float) -> str:
    return f"{v:.5g}"


def format_result(res, csv_path: str, out: str | None) -> str:
    from presscontrol.ident.fit import NAMES, PARAMETERS, SI_UNITS

    nominal = res.base.si(res.base.start())
    lines = [f"identified from {csv_path}: {res.samples} samples, {res.window_s:g} s replay windows, "
             f"{res.evaluations} replays in {res.wall_s:.1f} s ({res.status})",
             f"  {'parameter':<17} {'configuration key':<30} {'model':>11} {'identified':>11} {'+- 95 %':>10}  unit"]
    for name in NAMES:
        key = next(p[1] for p in PARAMETERS if p[0] == name) or "(not a key)"
        if name.startswith("flow_gain"):
            key = "press.flow_gain x " + key.rsplit(".", 1)[1]
        lines.append(f"  {name:<17} {key:<30} {_g(nominal[name]):>11} {_g(res.si[name]):>11} {_g(res.ci95[name]):>10}  {SI_UNITS[name]}")
    b, a = res.before, res.after
    lines.append(f"  replay error, model -> identified: x1 RMS {b['rms_x1_m'] * 1e6:.1f} -> {a['rms_x1_m'] * 1e6:.2f} um "
                 f"(max {b['max_abs_x1_m'] * 1e6:.1f} -> {a['max_abs_x1_m'] * 1e6:.2f} um), "
                 f"p RMS {b['rms_p_pa'] / 1e3:.1f} -> {a['rms_p_pa'] / 1e3:.2f} kPa")
    lines.append("  the intervals treat the residuals as independent: they are lower bounds (presscontrol/ident/fit.py)")
    if out:
        lines.append(f"  patch: {out} (pressctl config check {out})")
    return "\n".join(lines)


def patch_text(res, csv_path: str, config_path: str, out_path=None) -> str:
    """A patch of the press configuration ``config_path`` (``patch_of:``, which ``pressctl config check`` and
    pressd accept) with the identified ``press:`` values, the changed keys listed as comments, and the plant-side
    values as a commented ``plant:`` block for a scenario of this press."""
    import os

    import yaml

    from presscontrol.config import PATCH_KEY, press_data, read_yaml
    from presscontrol.params import PressParams

    v = res.values
    merged, base = press_data(config_path)  # a patch given as --config: the new patch keeps its other keys
    old = dict(merged.get("press") or {})
    own = read_yaml(config_path)
    data = {k: val for k, val in own.items() if k != PATCH_KEY} if PATCH_KEY in own else {}
    press = dict(data.get("press") or {})
    units = {"press.mass_kg": "kg", "press.bulk_modulus_pa": "Pa", "press.flow_gain": "m^3/(s V Pa^0.5), mean of the two edges",
             "press.viscous_damping_nspm": "N s/m", "press.coulomb_friction_n": "N"}
    lines = [f"# Identified by pressctl identify from {csv_path}, a patch of {config_path}.",
             f"# Replay error: x1 RMS {res.before['rms_x1_m'] * 1e6:.1f} um with the model, "
             f"{res.after['rms_x1_m'] * 1e6:.2f} um identified. Changed keys:"]
    for key in PRESS_KEYS:
        name = key.split(".", 1)[1]
        lines.append(f"#   {key}: {old.get(name, '(default)')} -> {v[key]:.6g}    # {units[key]}")
        press[name] = float(f"{v[key]:.6g}")
    # the valve's data sheet as the controllers know it (press.valve_*): the fitted overlap and null leakage
    for key, name, unit in (("plant.valve.overlap_v", "valve_overlap_v", "V"),
                            ("plant.valve.null_leakage", "valve_null_leakage", "m^3/(s Pa) per edge")):
        value = _declared_floor_or_zero(PressParams, name, v[key])
        lines.append(f"#   press.{name}: {old.get(name, '(default)')} -> {value:.6g}    # {unit}")
        press[name] = float(f"{value:.6g}")
    # condition monitoring compares with the press as commissioned (docs/condition-monitoring.md): its valve
    # edges and overlap for the leakage estimate, and the identified leakage as the commissioning value
    cond = dict(data.get("condition") or {})
    for key, name in (("plant.valve.gain_a_factor", "valve_gain_a_factor"), ("plant.valve.gain_b_factor", "valve_gain_b_factor"),
                      ("plant.valve.overlap_v", "valve_overlap_v"), ("plant.valve.null_leakage", "commissioning_leakage")):
        cond[name] = float(f"{max(v[key], 0.0):.6g}")
    lines.append("#   condition.valve_gain_a_factor, valve_gain_b_factor, valve_overlap_v, commissioning_leakage: "
                 "the commissioning values condition monitoring compares with")
    base = Path(base).resolve()
    data = {PATCH_KEY: os.path.relpath(base, Path(out_path).resolve().parent) if out_path is not None else str(base),
            **data, "press": press, "condition": cond}
    lines += ["# The valve edges and Stribeck friction have no press configuration key; for a",
              "# scenario of this press (pressctl tune, pressctl sim), its plant: section:",
              "# plant:",
              "#   valve:",
              f"#     gain_a_factor: {v['plant.valve.gain_a_factor']:.6g}    # -, P->A / A->T edge / press.flow_gain",
              f"#     gain_b_factor: {v['plant.valve.gain_b_factor']:.6g}    # -, P->B / B->T edge / press.flow_gain",
              f"#     overlap_v: {v['plant.valve.overlap_v']:.6g}    # V, spool overlap",
              f"#     null_leakage: {v['plant.valve.null_leakage']:.6g}    # m^3/(s Pa) per edge",
              "#   friction:",
              f"#     stribeck_ratio: {v['plant.friction.stribeck_ratio']:.6g}    # -, static / Coulomb friction",
              f"#     stribeck_velocity_mps: {res.base.stribeck_velocity_mps:g}    # m/s, taken as known",
              ""]
    return "\n".join(lines) + yaml.safe_dump(data, sort_keys=False, default_flow_style=False)

