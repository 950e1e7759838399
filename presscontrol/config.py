"""Load and validate YAML configuration into the parameter records of :mod:`presscontrol.params`.

Nothing runs on a configuration that did not validate: every problem (YAML syntax, unknown key, wrong type,
out-of-range or inconsistent value, a missing referenced file) is collected and raised as one
:class:`~presscontrol.errors.ConfigError` naming the file, key path, value and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

from presscontrol.control.gains import ControlParams
from presscontrol.errors import ConfigError, show_value
from presscontrol.frames import load_frame_map
from presscontrol.hydraulics import HydraulicModel
from presscontrol.devices.params import DevicesParams
from presscontrol.io.can import CanParams
from presscontrol.params import (
    ContactLoad,
    PressParams,
    Scenario,
    SensorParams,
    check_scenario_against_press,
    from_mapping,
    param,
    section,
)
from presscontrol.ident.condition import ConditionParams
from presscontrol.rt.params import LoopParams
from presscontrol.safety.params import SafetyParams
from presscontrol.service.params import ServiceParams
from presscontrol.sim.loads import read_force_csv
from presscontrol.yamlio import read_yaml  # noqa: F401 - re-exported: the one YAML reader


def _press_config_fields():
    # records declared beside the code that uses them (gains in control/, loop settings in rt/, ...)
    return [
        ("press", PressParams, section(PressParams, "the nominal model (Table 1 and what the paper leaves out)", complete=True)),
        ("sensors", SensorParams, section(SensorParams, "the transducers' ranges, as the controller converts them", complete=True)),
        ("control", ControlParams, section(ControlParams, "controllers, gain sets and the velocity estimator", required=True)),
        ("loop", LoopParams, section(LoopParams, "the real-time loop", required=True)),
        ("service", ServiceParams, section(ServiceParams, "the daemon: operator socket, soft limits, jog, logs")),
        ("can", CanParams, section(CanParams, "the CAN backend (python-can)")),
        ("devices", DevicesParams, section(DevicesParams, "CANopen devices (the canopen backend)")),
        ("safety", SafetyParams, section(SafetyParams, "the safety monitors: limits, time filters, reaction per fault", complete=True)),
        ("condition", ConditionParams, section(ConditionParams, "condition monitoring in pressd: leakage and friction trends against commissioning (docs/condition-monitoring.md)")),
        ("frame_map", str, param("frames/canopen-aio.yaml", "-", "CAN frame map, relative to this file (checked by pressctl config check and at pressd start-up)")),
    ]


PressConfig = dataclasses.make_dataclass(
    "PressConfig",
    _press_config_fields(),
    frozen=True,
    namespace={"__doc__": "config/press.yaml: the press, its transducers, the controllers and the loop."},
)


#: a press configuration PATCH names the configuration it changes: ``patch_of: ../press.yaml`` (relative to the
#: patch); its other keys replace the base's, section by section (what ``pressctl tune`` and ``pressctl identify``
#: write). The result is validated as a whole configuration; file names in it stay relative to the base.
PATCH_KEY = "patch_of"


def _merged(base: dict, patch: dict) -> dict:
    out = dict(base)
    for k, v in patch.items():
        out[k] = _merged(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def press_data(path) -> tuple[dict, Path]:
    """The mapping of a press configuration and the file its relative names are relative to: the file itself,
    or for a patch (``patch_of:``) its base with the patch merged over it (a patch of a patch is refused)."""
    path = Path(path)
    data = read_yaml(path)
    if PATCH_KEY not in data:
        return data, path
    rel = data[PATCH_KEY]
    if not isinstance(rel, str) or not rel.strip():
        raise ConfigError([(PATCH_KEY, rel, "the press configuration this patch changes (a file name relative to the patch)")], source=str(path))
    base_path, why = _named_file(path.parent, rel)
    if why:
        raise ConfigError([(PATCH_KEY, rel, f"an existing press configuration file ({why})")], source=str(path))
    base = read_yaml(base_path)
    if PATCH_KEY in base:
        raise ConfigError([(PATCH_KEY, rel, f"a complete press configuration ({base_path} is itself a patch)")], source=str(path))
    return _merged(base, {k: v for k, v in data.items() if k != PATCH_KEY}), base_path


def load_press_config(path, *, environment: bool = False):
    """Load ``config/press.yaml`` (or another press configuration): every key validated, then the sections
    checked against each other (:func:`press_config_problems`); a patch (``patch_of:``) merged over its base first.
    ``environment``: also what the file names
    outside itself (:func:`environment_problems`: the frame map, the socket group), as ``pressctl config
    check`` and pressd's start-up do."""
    data, base_path = press_data(path)
    try:
        cfg = from_mapping(PressConfig, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    problems = press_config_problems(cfg)
    if environment and not problems:
        problems = environment_problems(cfg, base_path)
    if problems:
        raise ConfigError(problems, source=str(path))
    return cfg


#: a broken 4-20 mA wire (0 mA) reads this fraction of the transducer range below zero: (0 - 4) / 16
_BROKEN_WIRE_READING = -0.25
_GROUP_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]{0,31}$")


def press_config_problems(cfg) -> list:
    """(key path, value, expected) for values that are each in range but contradict each other: limits a
    transducer cannot see, ranges shorter than the stroke, an operator speed the safety monitor would trip
    on, a world-writable operator socket. (The frame map and the socket group: :func:`environment_problems`.)"""
    out = []
    press, pos, pr, sf, sv, loop = cfg.press, cfg.sensors.position, cfg.sensors.pressure, cfg.safety, cfg.service, cfg.loop
    stroke = press.stroke_m
    # the transducers must cover what is measured
    if pos.range_min_m > 0.0:
        out.append(("sensors.position.range_min_m", pos.range_min_m, "at most 0 m: the transducer must read the whole stroke from the top end stop"))
    if pos.range_max_m < stroke:
        out.append(("sensors.position.range_max_m", pos.range_max_m, f"at least press.stroke_m ({stroke:g} m): a position range shorter than the stroke"))
    lo, hi = -sf.position_margin_m, stroke + sf.position_margin_m
    if pos.range_min_m <= 0.0 <= stroke <= pos.range_max_m and not (pos.range_min_m < lo and hi < pos.range_max_m):
        out.append(("safety.position_margin_m", sf.position_margin_m, f"a margin whose window [{lo:g}, {hi:g}] m lies inside the transducer's range ({pos.range_min_m:g}, {pos.range_max_m:g}) m, so that a reading pinned at an end of the range is implausible"))
    rng = pr.range_pa
    for key in ("p1_max_pa", "p2_max_pa"):
        v = getattr(sf, key)
        if v > rng:
            out.append((f"safety.{key}", v, f"at most sensors.pressure.range_pa ({rng:g} Pa): a limit above the transducer range is never seen"))
    if sf.force_max_n > press.area_cap_m2 * rng:
        out.append(("safety.force_max_n", sf.force_max_n, f"at most A1 x range_pa = {press.area_cap_m2 * rng:g} N: the largest force the transducers can show"))
    if sf.force_min_n < -press.area_rod_m2 * rng:
        out.append(("safety.force_min_n", sf.force_min_n, f"at least -A2 x range_pa = {-press.area_rod_m2 * rng:g} N: the largest pulling force the transducers can show"))
    if sf.pressure_margin_pa >= -_BROKEN_WIRE_READING * rng:
        out.append(("safety.pressure_margin_pa", sf.pressure_margin_pa, f"less than range_pa / 4 = {-_BROKEN_WIRE_READING * rng:g} Pa: a broken wire (0 mA) reads {_BROKEN_WIRE_READING * rng:g} Pa and must fall outside the window"))
    if sf.frozen_u_min_v >= press.valve_max_v:
        out.append(("safety.frozen_u_min_v", sf.frozen_u_min_v, f"less than press.valve_max_v ({press.valve_max_v:g} V), or 0 = off"))
    # the operator's limits inside the stroke and below the monitors' trip points
    if 2.0 * sv.soft_limit_margin_m >= stroke:
        out.append(("service.soft_limit_margin_m", sv.soft_limit_margin_m, f"less than half the stroke ({stroke / 2:g} m): the soft limits [margin, stroke - margin] must leave room to move"))
    if sf.enabled and sv.move_speed_max_mps >= sf.velocity_max_mps:
        out.append(("service.move_speed_max_mps", sv.move_speed_max_mps, f"less than safety.velocity_max_mps ({sf.velocity_max_mps:g} m/s): an operator move at full speed would latch OVER_SPEED"))
    if sv.jog_speed_max_mps > sv.move_speed_max_mps:
        out.append(("service.jog_speed_max_mps", sv.jog_speed_max_mps, f"at most service.move_speed_max_mps ({sv.move_speed_max_mps:g} m/s)"))
    if sv.jog_lease_s > sv.jog_lease_max_s:
        out.append(("service.jog_lease_s", sv.jog_lease_s, f"at most service.jog_lease_max_s ({sv.jog_lease_max_s:g} s)"))
    if sv.capture_pre_s + sv.capture_post_s > sv.capture_ring_s:
        out.append(("service.capture_post_s", sv.capture_post_s, f"at most capture_ring_s - capture_pre_s ({sv.capture_ring_s - sv.capture_pre_s:g} s): a fault capture must fit in the ring"))
    mode = sv.socket_mode
    if mode & 0o007:
        out.append(("service.socket_mode", f"0{mode:o}", "a mode without access for others (e.g. 0660): anyone on the machine could command the press"))
    if mode & 0o600 != 0o600:
        out.append(("service.socket_mode", f"0{mode:o}", "a mode that lets the owner read and write (0600 at least)"))
    if sv.socket_group and not _GROUP_RE.match(sv.socket_group):
        out.append(("service.socket_group", sv.socket_group, "a group name (letters, digits, _ . -; at most 32 characters) or ''"))
    # the loop: timings inside the cycle
    period_us = 1e6 / loop.rate_hz
    if loop.spin_us >= period_us:
        out.append(("loop.spin_us", loop.spin_us, f"less than the period ({period_us:g} us at {loop.rate_hz:g} Hz)"))
    if loop.pacing == "bus" and loop.bus_timeout_s * 1e6 < period_us:
        out.append(("loop.bus_timeout_s", loop.bus_timeout_s, f"at least the period ({period_us / 1e6:g} s): the sensor frame comes once per cycle"))
    if cfg.control.velocity_filter_hz >= 0.5 * loop.rate_hz:
        out.append(("control.velocity_filter_hz", cfg.control.velocity_filter_hz, f"below the Nyquist frequency of the loop ({0.5 * loop.rate_hz:g} Hz)"))
    return out


def frame_map_path(cfg, path) -> Path:
    """The frame map a press configuration names, relative to the configuration file."""
    p = Path(path).parent / cfg.frame_map
    try:
        return p.resolve()
    except (OSError, ValueError):
        return p


def _frame_range_problems(cfg, fm, fm_path) -> list:
    """What the frame map's sensor signals can carry must contain what the monitors look for: a pressure
    limit above the p1/p2 signal's largest value, or a stroke beyond the x1 signal's, is never seen over CAN
    (the I/O node clamps to the signal's range)."""
    out = []
    for sig, key in (("p1_pa", "p1_max_pa"), ("p2_pa", "p2_max_pa")):
        limit = getattr(cfg.safety, key)
        hi = fm.signal(sig).physical_limits()[1]
        if limit >= hi:
            out.append((f"safety.{key}", limit, f"less than the largest value the frame map's {sig} signal carries ({hi:g} Pa, {fm_path})"))
    lo, hi = fm.signal("x1_m").physical_limits()
    if lo > 0.0 or hi < cfg.press.stroke_m:
        out.append(("frame_map", cfg.frame_map, f"a frame map whose x1_m signal carries the whole stroke [0, {cfg.press.stroke_m:g}] m (it carries [{lo:g}, {hi:g}] m)"))
    return out


def environment_problems(cfg, path, *, frame_map: bool = True) -> list:
    """What a press configuration names outside itself: the frame map (it must exist and validate, its SYNC
    period must be the loop's and its node-id the CAN section's; skipped with ``frame_map=False``, for the
    simulated backend) and the operator socket's group."""
    import grp

    out = []
    fm_path = frame_map_path(cfg, path)
    try:
        fm = load_frame_map(fm_path) if frame_map else None
    except ConfigError as exc:
        for where, value, expected in exc.problems:
            inner = f"{where}: " if where else ""
            out.append(("frame_map", cfg.frame_map, f"a valid frame map file ({fm_path}: {inner}got {show_value(value)}, expected {expected})"))
    if frame_map and not out:
        cycle = fm.cycle_s
        if cycle and abs(cycle * cfg.loop.rate_hz - 1.0) > 1e-6:
            out.append(("loop.rate_hz", cfg.loop.rate_hz, f"1 / the frame map's SYNC period = {1.0 / cycle:g} Hz ({fm_path})"))
        out.extend((f"can.{k}", v, e) for k, v, e in cfg.can.check_against(fm))
        out.extend(_frame_range_problems(cfg, fm, fm_path))
    if cfg.service.socket_group:
        try:
            grp.getgrnam(cfg.service.socket_group)
        except KeyError:
            out.append(("service.socket_group", cfg.service.socket_group, "a group that exists on this machine (getent group NAME), or '' for the daemon's own"))
    return out


@dataclass(frozen=True)
class LoadedScenario:
    path: Path
    scenario: Scenario
    press_path: Path
    config: object  # PressConfig

    @property
    def name(self) -> str:
        return self.path.stem

    def resolve(self, relative: str) -> Path:
        """A path named in the scenario, relative to the scenario file."""
        return (self.path.parent / relative).resolve()


def _named_file(base: Path, relative: str):
    """(resolved path, None) for an existing regular file named relative to ``base``, else (None, why)."""
    try:
        p = (base / relative).resolve()
        if p.is_file():
            return p, None
        return None, f"looked for {show_value(str(p))}"
    except (OSError, ValueError, RuntimeError) as exc:  # a name too long, a NUL byte, a symlink loop (RuntimeError)
        return None, f"a usable file name: {type(exc).__name__}"


def load_recipe(path, config=None, relief_pa: float | None = None):
    """A press-cycle recipe checked against ``config`` (a PressConfig; None: the press configuration the recipe
    names in ``press_config``, relative to the recipe)."""
    from presscontrol.cycle import recipe as rcp

    path = Path(path)
    if config is None:
        pc, why = _named_file(path.parent, rcp.read_recipe(path).press_config)
        if why:
            raise ConfigError([("press_config", rcp.read_recipe(path).press_config, f"a press configuration file ({why})")], source=str(path))
        config = load_press_config(pc)
    return rcp.load_recipe(path, config, relief_pa)


def load_scenario(path) -> LoadedScenario:
    """Load a scenario and the press configuration it names; check them against each other."""
    path = Path(path)
    data = read_yaml(path)
    try:
        scn = from_mapping(Scenario, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    press_path, why = _named_file(path.parent, scn.press_config)
    if why:
        raise ConfigError([("press_config", scn.press_config, f"a press configuration file ({why})")], source=str(path))
    cfg = load_press_config(press_path)
    if scn.press:  # this press's own press: values (e.g. its valve's data sheet), validated as press: keys
        try:
            press = from_mapping(PressParams, {**dataclasses.asdict(cfg.press), **scn.press}, "press")
        except ConfigError as exc:
            raise ConfigError(exc.problems, source=str(path)) from None
        cfg = dataclasses.replace(cfg, press=press)
    problems = check_scenario_against_press(scn, cfg.press) + plant_step_problems(scn, cfg.press)
    for i, load in enumerate(scn.loads):
        if getattr(load, "TYPE", "") == "csv":
            csv_path, why = _named_file(path.parent, load.file)
            if why:
                problems.append((f"loads[{i}].file", load.file, f"an existing CSV file ({why})"))
                continue
            try:
                read_force_csv(csv_path, key=f"loads[{i}].file")
            except ConfigError as exc:
                problems.extend((f"loads[{i}].file", load.file, f"a valid force series ({csv_path}: {w or 'file'}: got "
                                 f"{show_value(v)}, expected {e})") for w, v, e in exc.problems[:5])
    if scn.recipe is not None:
        recipe_path, why = _named_file(path.parent, scn.recipe)
        if why:
            problems.append(("recipe", scn.recipe, f"an existing recipe file ({why})"))
    if scn.identify is not None:
        stroke_path, why = _named_file(path.parent, scn.identify)
        if why:
            problems.append(("identify", scn.identify, f"an existing identification stroke file ({why})"))
        else:
            from presscontrol.ident.stroke import load_stroke

            load_stroke(stroke_path, cfg)  # its own errors name the recipe file
    if problems:
        raise ConfigError(problems, source=str(path))
    if scn.recipe is not None:  # the whole recipe, against this press and the simulated relief valve
        rel = scn.plant.relief
        load_recipe(path.parent / scn.recipe, cfg, rel.pressure_pa if rel.chamber in ("cap", "both") else None)
    return LoadedScenario(path=path, scenario=scn, press_path=press_path, config=cfg)


#: RK4 is stable for h |lambda| up to 2.785 on the negative real axis and 2.828 on the imaginary axis; the
#: plant's fastest mode must stay below this (a margin of about 10 %)
RK4_STEP_LIMIT = 2.5


def plant_step_problems(scn, press) -> list:
    """The simulated plant's fastest modes against its fixed RK4 step ``plant.substep_s``: a stiffer contact,
    a stiffer oil column or a faster pressure mode than the step resolves makes the simulation diverge.

    Bounds of the linearised plant (conservative; docs/model.md has the model): the mechanical mode, mass m on
    the oil columns of both chambers at their smallest volumes plus every contact spring, damped by the
    viscous and contact damping, |lambda| <= a + sqrt(a^2 + k/m) with a = c / 2m; the pressure mode of the
    smallest chamber, |lambda| = beta / V dQ/dp, with the valve's laminar slope at full opening, the null
    leakage and the relief valve's flow gain. (Friction is left out: its force is bounded, so a too-steep
    tanh makes the simulation chatter but not diverge.)"""
    plant = scn.plant
    hm = HydraulicModel.with_factors(press, plant.deviations)
    h = plant.substep_s
    k_hyd = hm.beta * (hm.A1 ** 2 / hm.V01 + hm.A2 ** 2 / hm.V02)
    contacts = [(i, ld) for i, ld in enumerate(scn.loads) if isinstance(ld, ContactLoad)]
    k_c = sum(ld.stiffness_npm for _, ld in contacts)
    c = hm.b + sum(ld.damping_nspm for _, ld in contacts)
    a = c / (2.0 * hm.m)
    lam = a + math.sqrt(a * a + (k_hyd + k_c) / hm.m)
    out = []
    if lam * h > RK4_STEP_LIMIT:
        what = (f"|lambda| h = {lam * h:.3g} > {RK4_STEP_LIMIT} (the mechanical mode: stiffness {k_c:g} N/m contact + "
                f"{k_hyd:g} N/m oil, damping {c:g} N s/m, plant mass {hm.m:g} kg, step {h:g} s)")
        if contacts and k_c >= k_hyd:
            i, ld = max(contacts, key=lambda il: il[1].stiffness_npm)
            out.append((f"loads[{i}].stiffness_npm", ld.stiffness_npm, f"a stiffness the plant's RK4 step resolves: {what}; lower it or plant.substep_s"))
        else:
            out.append(("plant.substep_s", h, f"a step that resolves the plant: {what}"))
    v = plant.valve
    slope = hm.kqv * hm.u_max * max(v.gain_a_factor, v.gain_b_factor) * hm.inv_sqrt_lin + 2.0 * v.null_leakage
    if plant.relief.chamber != "none":
        slope += plant.relief.flow_gain
    lam_p = hm.beta / min(hm.V01, hm.V02) * slope
    if lam_p * h > RK4_STEP_LIMIT:
        what = (f"|lambda| h = {lam_p * h:.3g} > {RK4_STEP_LIMIT} (the pressure mode of the smaller dead volume: beta / V x "
                f"dQ/dp = {hm.beta:g} Pa / {min(hm.V01, hm.V02):g} m^3 x {slope:g} m^3/(s Pa), step {h:g} s)")
        key, val = ("plant.relief.flow_gain", plant.relief.flow_gain) if plant.relief.chamber != "none" and plant.relief.flow_gain > 0.5 * slope else ("plant.substep_s", h)
        out.append((key, val, f"a value the plant's RK4 step resolves: {what}"))
    return out


def load_any(path):
    """Load a file as whatever it is (used by ``pressctl config check``): a scenario if it has scenario keys,
    a frame map if it has ``frames``, a CANopen configuration if it has ``nodes``, otherwise a press configuration.
    Returns (kind, object)."""
    data = read_yaml(path)
    if "steps" in data:
        return "recipe", load_recipe(path)
    if "nodes" in data:  # (it has bitrate_bps too: it was checked, and refused, as a frame map)
        from presscontrol.devices.params import load_canopen_config

        from presscontrol.devices.backend import controller_signal_problems

        co = load_canopen_config(path)
        problems = controller_signal_problems(co)  # what --backend canopen refuses, found here first
        if problems:
            raise ConfigError(problems, source=str(path))
        return "CANopen configuration", co
    if {"frames", "bitrate_bps", "node_id"} & set(data):  # also a frame map truncated before its frames
        return "frame map", load_frame_map(path)
    if "identify" in data and not ({"trajectory", "plant", "press_config"} & set(data)):
        from presscontrol.ident.stroke import load_stroke

        return "identification stroke", load_stroke(path)
    if {"trajectory", "plant", "loads", "duration_s", "press_config"} & set(data):
        return "scenario", load_scenario(path)
    return "press configuration", load_press_config(path, environment=True)
