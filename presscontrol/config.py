"""Load and validate YAML configuration into the parameter records of :mod:`presscontrol.params`.

Nothing runs on a configuration that did not validate: every problem (YAML syntax, unknown key, wrong type,
out-of-range or inconsistent value, a missing referenced file) is collected and raised as one
:class:`~presscontrol.errors.ConfigError` naming the file, key path, value and what was expected.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from pathlib import Path

import yaml

from presscontrol.control.gains import ControlParams
from presscontrol.errors import ConfigError
from presscontrol.io.can import CanParams
from presscontrol.params import (
    PressParams,
    Scenario,
    SensorParams,
    check_scenario_against_press,
    from_mapping,
    param,
    section,
)
from presscontrol.rt.params import LoopParams
from presscontrol.safety.params import SafetyParams
from presscontrol.service.params import ServiceParams


def _press_config_fields():
    # records declared beside the code that uses them (gains in control/, loop settings in rt/, ...)
    return [
        ("press", PressParams, section(PressParams, "the nominal model (Table 1 and what the paper leaves out)")),
        ("sensors", SensorParams, section(SensorParams, "the transducers' ranges, as the controller converts them")),
        ("control", ControlParams, section(ControlParams, "controllers, gain sets and the velocity estimator")),
        ("loop", LoopParams, section(LoopParams, "the real-time loop")),
        ("service", ServiceParams, section(ServiceParams, "the daemon: operator socket, soft limits, jog, logs")),
        ("can", CanParams, section(CanParams, "the CAN backend (python-can)")),
        ("safety", SafetyParams, section(SafetyParams, "the safety monitors: limits, time filters, reaction per fault")),
        ("frame_map", str, param("frames/canopen-aio.yaml", "-", "CAN frame map, relative to this file")),
    ]


PressConfig = dataclasses.make_dataclass(
    "PressConfig",
    _press_config_fields(),
    frozen=True,
    namespace={"__doc__": "config/press.yaml: the press, its transducers, the controllers and the loop."},
)


def read_yaml(path) -> dict:
    """Parse a YAML file into a mapping; syntax errors and missing files become ConfigError."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError([("", str(p), "an existing file")], source=str(p)) from None
    except OSError as exc:
        raise ConfigError([("", str(p), f"a readable file ({exc.strerror})")], source=str(p)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        lines = text.splitlines()
        near = lines[mark.line].strip() if mark and mark.line < len(lines) else "the end of the file"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError([(f"YAML syntax at {where}", near, f"valid YAML ({problem})")], source=str(p)) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([("", data, "a YAML mapping at the top level")], source=str(p))
    return data


def load_press_config(path):
    """Load ``config/press.yaml`` (or another press configuration)."""
    data = read_yaml(path)
    try:
        return from_mapping(PressConfig, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None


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


def load_scenario(path) -> LoadedScenario:
    """Load a scenario and the press configuration it names; check them against each other."""
    path = Path(path)
    data = read_yaml(path)
    try:
        scn = from_mapping(Scenario, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None
    press_path = (path.parent / scn.press_config).resolve()
    if not press_path.is_file():
        raise ConfigError([("press_config", scn.press_config, f"a press configuration file (looked for {press_path})")], source=str(path))
    cfg = load_press_config(press_path)
    if scn.press:  # this press's own press: values (e.g. its valve's data sheet), validated as press: keys
        try:
            press = from_mapping(PressParams, {**dataclasses.asdict(cfg.press), **scn.press}, "press")
        except ConfigError as exc:
            raise ConfigError(exc.problems, source=str(path)) from None
        cfg = dataclasses.replace(cfg, press=press)
    problems = check_scenario_against_press(scn, cfg.press)
    for i, load in enumerate(scn.loads):
        if getattr(load, "TYPE", "") == "csv" and not (path.parent / load.file).is_file():
            problems.append((f"loads[{i}].file", load.file, f"an existing CSV file (looked for {(path.parent / load.file).resolve()})"))
    if problems:
        raise ConfigError(problems, source=str(path))
    return LoadedScenario(path=path, scenario=scn, press_path=press_path, config=cfg)


def load_any(path):
    """Load a file as whatever it is (used by ``pressctl config check``): a scenario if it has scenario keys,
    a frame map if it has ``frames``, otherwise a press configuration. Returns (kind, object)."""
    data = read_yaml(path)
    if "frames" in data:
        frames = importlib.import_module("presscontrol.frames")
        return "frame map", frames.load_frame_map(path)
    if {"trajectory", "plant", "loads", "duration_s", "press_config"} & set(data):
        return "scenario", load_scenario(path)
    return "press configuration", load_press_config(path)
