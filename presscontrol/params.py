"""Parameter records with units: the one place where every parameter is declared.

Each parameter is declared once, as a field of a frozen dataclass, with :func:`param`: its default, SI unit,
allowed range and a description. From that declaration come

* validation of YAML input (:func:`from_mapping`): unknown keys, wrong types, out-of-range values and
  cross-field inconsistencies (each record's ``check()``) are reported with the key path, the value and what
  was expected;
* the configuration reference in ``docs/configuration.md`` (:func:`reference_markdown`, ``pressctl config
  reference``);
* defaults for code that builds records directly (tests, the simulator).

SI units inside: m, s, kg, N, Pa, m^3, V. A key's unit is part of its name (``mass_kg``, ``stroke_m``) so
that a YAML file is readable without this module.

The 1 kHz code never reads these records in the cycle: controllers and the plant copy what they need into
plain float attributes when they are built.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

from presscontrol.errors import MISSING, ConfigError, join_path

# --------------------------------------------------------------------------------------------------
# the declaration mechanism


def param(default, unit: str, doc: str, lo=None, hi=None, *, lo_open=False, hi_open=False, choices=None,
          zero_ok=False, required=False, octal=False, renamed_choices=None):
    """Declare one parameter: default, SI unit ('-' for none), description, allowed closed range [lo, hi]
    (``lo_open``/``hi_open`` make an end open), and for strings the allowed ``choices``.

    ``zero_ok``: 0 is allowed besides [lo, hi] (a key where 0 means "none" or "off" but a tiny positive value
    is physical nonsense, e.g. a sensor resolution of 5e-324 m). ``required``: a file must give the key (the
    default is only for records built in code); a record class may instead set ``ALL_REQUIRED = True``.
    ``octal``: the reference shows the default and range in octal (file modes). ``renamed_choices``: {old: new}
    for choices that had another name (pre-1.0: the old one is refused, and the message names the new one)."""
    meta = dict(unit=unit, doc=doc, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices,
                zero_ok=zero_ok, required=required, octal=octal, renamed_choices=dict(renamed_choices or {}))
    if isinstance(default, (list, dict)) or dataclasses.is_dataclass(default):
        factory = default if callable(default) and not dataclasses.is_dataclass(default) else None
        if factory is None:
            if isinstance(default, list):
                value = list(default)
                factory = lambda: list(value)  # noqa: E731
            elif isinstance(default, dict):
                value = dict(default)
                factory = lambda: dict(value)  # noqa: E731
            else:
                value = default
                factory = lambda: value  # noqa: E731 - frozen records may be shared
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def section(cls, doc: str, *, required=False, complete=False):
    """Declare a nested record (a YAML mapping) with its default instance. ``required``: a file must have the
    section; ``complete``: it must also give every key in it, nested sections included (the description of
    the press itself and of its protection: a default there is the paper's press, not yours)."""
    return field(default_factory=cls, metadata=dict(unit="", doc=doc, section=True, required=required or complete,
                                                    complete=complete))


def is_required(cls, f, complete: bool = False) -> bool:
    """Whether a file must give field ``f`` of record ``cls`` (``complete``: inside a complete section)."""
    return complete or bool(f.metadata.get("required")) or bool(getattr(cls, "ALL_REQUIRED", False))


def _range_text(meta) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    if lo is None and hi is None:
        return ""
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    num = (lambda v: f"0o{v:o}") if meta.get("octal") else _num
    text = f"{left}{num(lo) if lo is not None else '-inf'}, {num(hi) if hi is not None else 'inf'}{right}"
    return "0 or " + text if meta.get("zero_ok") else text


def _num(v) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:g}"
    return repr(v)


def _expected(tp, meta) -> str:
    name = _type_name(tp)
    rng = _range_text(meta or {})
    unit = (meta or {}).get("unit")
    text = name
    if rng:
        text += f" in {rng}"
    if unit and unit != "-":
        text += f" {unit}"
    return text


def _type_name(tp) -> str:
    origin = typing.get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (tuple, list):
        args = typing.get_args(tp)
        return f"a list of {_type_name(args[0])}" if args else "a list"
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if all(dataclasses.is_dataclass(a) for a in args):
            return "a mapping with 'type' one of " + ", ".join(repr(getattr(a, "TYPE", a.__name__)) for a in args)
        return " or ".join(_type_name(a) for a in args) + " or null"
    if dataclasses.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    return getattr(tp, "__name__", str(tp))


# --------------------------------------------------------------------------------------------------
# loading YAML mappings into records


_join = join_path
#: the longest string and list a file may give for any key (paths included: PATH_MAX is 4096)
MAX_STRING = 4096
MAX_ITEMS = 1000


def from_mapping(cls, data, path: str = "", problems: list | None = None):
    """Build a record of type ``cls`` from a YAML mapping, collecting every problem.

    Raises :class:`ConfigError` listing all problems found (when called at the top, ``problems=None``).
    """
    top = problems is None
    problems = [] if top else problems
    result = _load_record(cls, data, path, problems)
    if top and problems:
        raise ConfigError(problems)
    return result


def _hints(cls):
    return typing.get_type_hints(cls)


def _load_record(cls, data, path, problems, complete=False):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        problems.append((path, data, f"a mapping of {cls.__name__} keys ({', '.join(f.name for f in dataclasses.fields(cls))})"))
        return None
    hints = _hints(cls)
    n_before = len(problems)
    for f in dataclasses.fields(cls):
        if f.init and f.name not in data and is_required(cls, f, complete):
            what = "a mapping (the section)" if dataclasses.is_dataclass(hints[f.name]) else _expected(hints[f.name], f.metadata)
            problems.append((_join(path, f.name), MISSING, f"{what}: a required key, a configuration must declare it"))
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs = {}
    for key in data:
        if not isinstance(key, str) or key not in fields:
            close = _close_match(str(key), fields)
            hint = f" (did you mean {close!r}?)" if close else ""
            problems.append((_join(path, key), data[key], f"no such key here; known keys: {', '.join(fields)}{hint}"))
    for name, f in fields.items():
        if name not in data:
            continue
        meta = dict(f.metadata, complete=True) if complete else f.metadata
        value = _load_value(hints[name], data[name], _join(path, name), meta, problems)
        kwargs[name] = value
    if len(problems) != n_before:
        return None
    try:
        record = cls(**kwargs)
    except ConfigError as exc:  # a __post_init__ that validates
        problems.extend((_join(path, p) if p else path, v, e) for p, v, e in exc.problems)
        return None
    check = getattr(record, "check", None)
    if check is not None:
        for sub, value, expected in check():
            problems.append((_join(path, sub), value, expected))
    return record


def _close_match(key: str, names) -> str | None:
    import difflib

    m = difflib.get_close_matches(key, list(names), n=1, cutoff=0.6)
    return m[0] if m else None


def _load_value(tp, value, path, meta, problems):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None and len(args) != len(typing.get_args(tp)):
            return None
        if len(args) == 1:
            return _load_value(args[0], value, path, meta, problems)
        # a tagged union of records: pick by the "type" key
        if all(dataclasses.is_dataclass(a) for a in args):
            return _load_tagged(args, value, path, problems)
        problems.append((path, value, _expected(tp, meta)))
        return None
    if dataclasses.is_dataclass(tp):
        return _load_record(tp, value, path, problems, bool((meta or {}).get("complete")))
    if origin in (tuple, list):
        (item_tp, *rest) = typing.get_args(tp) or (Any,)
        if not isinstance(value, list):
            problems.append((path, value, f"a list (YAML sequence) of {_type_name(item_tp)}"))
            return None
        limit = (meta or {}).get("max_items") or MAX_ITEMS
        if len(value) > limit:
            problems.append((path, f"{len(value)} items", f"a list of at most {limit} items"))
            return None
        n_before = len(problems)
        items = [_load_value(item_tp, v, _join(path, i), meta, problems) for i, v in enumerate(value)]
        if len(problems) != n_before:
            return None
        return tuple(items) if origin is tuple else items
    if origin is Literal:
        allowed = typing.get_args(tp)
        if value not in allowed or isinstance(value, bool) != any(isinstance(a, bool) for a in allowed if a == value):
            problems.append((path, value, "one of " + ", ".join(repr(a) for a in allowed)))
            return None
        return value
    if tp is bool:
        if not isinstance(value, bool):
            problems.append((path, value, "true or false"))
            return None
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer() and not isinstance(value, bool):
                value = int(value)
            else:
                problems.append((path, value, _expected(tp, meta)))
                return None
        return _check_range(value, path, meta, problems, tp)
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 reads "1e5" (no dot) as a string; accept plain numeric strings of that form
            try:
                value = float(value)
            except ValueError:
                problems.append((path, value, _expected(tp, meta)))
                return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append((path, value, _expected(tp, meta)))
            return None
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            value = math.inf
        if not math.isfinite(value):
            problems.append((path, value, "a finite " + _expected(tp, meta)[2:]))
            return None
        return _check_range(value, path, meta, problems, tp)
    if tp is str:
        if not isinstance(value, str):
            problems.append((path, value, _expected(tp, meta)))
            return None
        if len(value) > MAX_STRING:
            problems.append((path, value, f"a string of at most {MAX_STRING} characters (it has {len(value)})"))
            return None
        choices = (meta or {}).get("choices")
        if choices and value not in choices:
            new = ((meta or {}).get("renamed_choices") or {}).get(value)
            close = None if new else _close_match(value, choices)  # a misspelt name: as --controller says
            hint = (f" (did you mean {new!r}? {value!r} is its old name)" if new else
                    f" (did you mean {close!r}?)" if close else "")
            problems.append((path, value, "one of " + ", ".join(repr(c) for c in choices) + hint))
            return None
        return value
    if tp is dict or origin is dict:
        if not isinstance(value, dict):
            problems.append((path, value, "a mapping"))
            return None
        return dict(value)
    return value


def _check_range(value, path, meta, problems, tp):
    meta = meta or {}
    lo, hi = meta.get("lo"), meta.get("hi")
    if value == 0 and meta.get("zero_ok"):
        return value
    bad = False
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        bad = True
    if hi is not None and (value > hi or (meta.get("hi_open") and value == hi)):
        bad = True
    if bad:
        problems.append((path, value, _expected(tp, meta)))
        return None
    return value


def _load_tagged(classes, value, path, problems):
    tags = {c.TYPE: c for c in classes}
    if not isinstance(value, dict):
        problems.append((path, value, f"a mapping with 'type' one of {', '.join(map(repr, tags))}"))
        return None
    tag = value.get("type", MISSING)
    if not isinstance(tag, str) or tag not in tags:
        problems.append((_join(path, "type"), tag, "one of " + ", ".join(repr(t) for t in tags)))
        return None
    rest = {k: v for k, v in value.items() if k != "type"}
    return _load_record(tags[tag], rest, path, problems)


def to_mapping(record) -> dict:
    """The inverse of :func:`from_mapping` (for writing effective configurations)."""
    out = {}
    for f in dataclasses.fields(record):
        v = getattr(record, f.name)
        out[f.name] = _to_plain(v)
    if hasattr(record, "TYPE"):
        out = {"type": record.TYPE, **out}
    return out


def _to_plain(v):
    if dataclasses.is_dataclass(v):
        return to_mapping(v)
    if isinstance(v, (list, tuple)):
        return [_to_plain(x) for x in v]
    return v


# --------------------------------------------------------------------------------------------------
# the configuration reference, generated from the declarations


def reference_rows(cls, path: str = "", complete: bool = False):
    """(key path, type, default, unit, range, description) for every parameter of ``cls``, recursively; the
    default of a key a file must give reads ``required``."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        key = _join(path, f.name)
        meta = f.metadata
        required = is_required(cls, f, complete)
        if meta.get("section") or dataclasses.is_dataclass(tp):
            inner = complete or bool(meta.get("complete"))
            yield (key, "section", ("required, every key" if inner else "required") if required else "", "", "",
                   meta.get("doc", ""))
            yield from reference_rows(tp, key, inner)
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = "(required)"
        shown = "required" if required else (f"0o{default:o}" if meta.get("octal") else _plain_default(default))
        yield (key, _type_name(tp), shown, meta.get("unit", ""), _range_text(meta), meta.get("doc", ""))
        origin = typing.get_origin(tp)
        if origin in (tuple, list):
            item = typing.get_args(tp)[0]
            item_origin = typing.get_origin(item)
            variants = typing.get_args(item) if item_origin in (typing.Union, types.UnionType) else (item,)
            for v in variants:
                if dataclasses.is_dataclass(v):
                    tag = f" (type: {v.TYPE})" if hasattr(v, "TYPE") else ""
                    yield (f"{key}[]{tag}", "item", "", "", "", (v.__doc__ or "").strip().splitlines()[0])
                    yield from reference_rows(v, f"{key}[]")


def _plain_default(v):
    if isinstance(v, (list, tuple)) and not v:
        return "[]"
    if isinstance(v, float):
        return f"{v:g}"
    if v is None:
        return "null"
    if isinstance(v, bool):
        return str(v).lower()
    return str(v)


def reference_markdown(records: list[tuple[str, type]]) -> str:
    lines = []
    for title, cls in records:
        lines.append(f"## {title}\n")
        doc = (cls.__doc__ or "").strip()
        if doc:
            lines.append(doc + "\n")
        lines.append("| key | type | default | unit | allowed | description |")
        lines.append("|---|---|---|---|---|---|")
        for key, tp, default, unit, rng, desc in reference_rows(cls):
            if tp == "section":
                lines.append(f"| **{key}** | section | {default} | | | {desc} |")
            else:
                lines.append(f"| `{key}` | {tp} | {default} | {unit} | {rng} | {desc} |")
        lines.append("")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------
# the press: the nominal model of eqs (1)-(7), shared by the simulator and the model-based controllers


@dataclass(frozen=True)
class PressParams:
    """The nominal model of the valve-controlled single-rod cylinder (paper Table 1, eqs 1-7).

    +x is downwards (the working stroke); x = 0 is the top end stop, x = stroke at the bottom. Chamber 1 is the
    cap side (area A1), chamber 2 the rod side (A2). Gravity acts in +x. What the paper leaves out is an
    engineering choice documented in docs/model.md: the bulk modulus (1.2e9 Pa, a mineral oil with little
    entrained air), the friction velocity scale (the paper's tanh(x2) with x2 in m/s would be a 1200 N s/m
    viscous term, not Coulomb friction) and the laminar region of the orifice law.
    """

    mass_kg: float = param(175.0, "kg", "equivalent moving mass m (ram, piston, rod, tooling)", 1.0, 1e6)
    area_cap_m2: float = param(5.0265e-3, "m^2", "cap-side piston area A1 (Table 1's 5.0265 is in 1e-3 m^2: 80 mm bore)", 1e-6, 10.0)
    area_rod_m2: float = param(3.0361e-3, "m^2", "rod-side annulus area A2 (Table 1: 3.0361e-3 m^2)", 1e-6, 10.0)
    stroke_m: float = param(0.21, "m", "cylinder stroke L (end stops at 0 and L)", 1e-3, 10.0)
    dead_volume_cap_m3: float = param(3.0877e-4, "m^3", "cap-side volume at x = 0, V01 (hoses and dead volume)", 1e-7, 1.0, lo_open=True)
    dead_volume_rod_m3: float = param(2.3529e-4, "m^3", "rod-side volume at x = L, V02", 1e-7, 1.0, lo_open=True)
    supply_pressure_pa: float = param(2.0e7, "Pa", "pump supply pressure ps (constant-pressure pump)", 1e5, 1e8)
    tank_pressure_pa: float = param(0.0, "Pa", "tank (return) pressure pt, gauge", 0.0, 5e6)
    bulk_modulus_pa: float = param(1.2e9, "Pa", "effective bulk modulus beta_e (not in the paper; 0.7e9-1.4e9 is typical)", 1e7, 5e9)
    flow_gain: float = param(3.5635e-8, "m^3/(s V Pa^0.5)", "valve flow gain kqv of eq (4), per volt of command", 1e-12, 1e-4)
    viscous_damping_nspm: float = param(1.0e5, "N s/m", "viscous damping b (eq 1)", 0.0, 1e8)
    coulomb_friction_n: float = param(1.2e3, "N", "Coulomb friction Fco (eq 1)", 0.0, 1e6)
    friction_velocity_mps: float = param(2e-3, "m/s", "velocity scale v_s of the friction law Fco tanh(v/v_s)", 1e-6, 1.0)
    gravity_mps2: float = param(9.81, "m/s^2", "gravity acceleration; G = m g acts in +x (downwards)", 0.0, 20.0)
    laminar_dp_pa: float = param(1e5, "Pa", "below this pressure drop the orifice flow is linear (laminar) instead of sqrt, so dQ/dp stays finite", 1.0, 1e6)
    valve_max_v: float = param(10.0, "V", "valve command range +-u_max (saturation)", 0.1, 100.0)
    relief_pressure_pa: float | None = param(1.4e7, "Pa", "setting of the cap-side pressure relief valve (the tonnage limiter; the paper's item 7: 14 MPa); press-cycle recipes asking for more than A1 x min(supply, relief) are refused (null: none fitted, the supply pressure limits)", 1e5, 1e8)
    # the valve's data sheet, as the model-based controllers know it (the simulated valve's own values are the
    # scenario's plant.valve section; they may differ, as a real valve differs from its data sheet)
    valve_bandwidth_hz: float = param(80.0, "Hz", "valve data sheet: frequency of the -90 deg phase lag of the spool "
                                      "(modelled as a 2nd-order lag of this natural frequency); its low-frequency lag "
                                      "2 zeta / (2 pi f) is what the controllers' feed-forward leads by", 1.0, 2000.0)
    valve_damping: float = param(0.7, "-", "valve data sheet: damping ratio zeta of the 2nd-order spool model", 0.05, 5.0)
    valve_overlap_v: float = param(0.0, "V", "valve data sheet: spool overlap (positive lap, dead band) in command volts, "
                                   "e.g. 0.5 % of 10 V = 0.05 V: no flow for |spool| below it (0 = zero lap); the "
                                   "controllers add it in the direction of the reference velocity", 1e-4, 5.0, zero_ok=True)
    valve_null_leakage: float = param(3e-13, "m^3/(s Pa)", "valve data sheet: null (internal) leakage per metering edge, "
                                      "laminar: flow into chamber i = k_l (ps + pt - 2 p_i) (3e-13: about 0.2 L/min per "
                                      "edge at 10 MPa); the EDO's flow estimate bounds its leakage to 3x this", 1e-18, 1e-9, zero_ok=True)

    def check(self):
        out = []
        if self.tank_pressure_pa >= self.supply_pressure_pa:
            out.append(("tank_pressure_pa", self.tank_pressure_pa, f"less than supply_pressure_pa ({self.supply_pressure_pa:g} Pa)"))
        if self.area_rod_m2 >= self.area_cap_m2:
            out.append(("area_rod_m2", self.area_rod_m2, f"less than area_cap_m2 ({self.area_cap_m2:g} m^2) for a single-rod cylinder"))
        return out


# --------------------------------------------------------------------------------------------------
# the simulated press: what only the plant knows


@dataclass(frozen=True)
class ValveParams:
    """The servo-proportional valve as the simulated plant sees it (the controllers know only flow_gain)."""

    bandwidth_hz: float = param(80.0, "Hz", "natural frequency of the 2nd-order spool dynamics (paper: above 80 Hz)", 1.0, 2000.0)
    damping: float = param(0.7, "-", "damping ratio of the spool dynamics", 0.05, 5.0)
    null_leakage: float = param(3e-13, "m^3/(s Pa)", "null leakage per edge, laminar (3e-13: about 0.2 L/min at 10 MPa)", 1e-18, 1e-9, zero_ok=True)
    overlap_v: float = param(0.0, "V", "spool overlap (dead band) in command volts: no flow for |spool| below it", 1e-4, 5.0, zero_ok=True)
    gain_a_factor: float = param(1.0, "-", "flow-gain factor of the edges to/from chamber 1 (P->A, A->T)", 0.1, 3.0)
    gain_b_factor: float = param(1.0, "-", "flow-gain factor of the edges to/from chamber 2 (P->B, B->T)", 0.1, 3.0)
    fail_safe: str = param("center", "-", "the spool position the valve takes BY ITSELF when its enable is "
                           "removed (the I/O node's safe outputs, its command timeout): 'center' = the spool goes "
                           "to null (null leakage as usual: with the holding valve closed the ram creeps about "
                           "1 mm down); 'vent' = P blocked, A->T and B->T through fail_safe_opening (a press "
                           "valve's fail-safe option, e.g. Rexroth 4WRREH): the ram settles once, upwards, by the "
                           "rod-side decompression (0.4-3.8 mm), then holds (docs/model.md)",
                           choices=("vent", "center"))
    fail_safe_opening: float = param(0.02, "-", "'vent': opening of the A->T and B->T edges in the fail-safe "
                                     "position, as a fraction of the full opening (flow_gain x valve_max_v)",
                                     1e-4, 0.5)


@dataclass(frozen=True)
class ReliefParams:
    """Pressure relief valve (the paper's item 7, 14 MPa). It cannot sit on the 20 MPa supply line, so it is on
    the cap side by default (a tonnage limiter that never opens while tracking); on the rod side it would open
    on every upstroke because of pressure intensification (p2 about 16.5 MPa)."""

    pressure_pa: float = param(14e6, "Pa", "cracking pressure", 1e5, 1e8)
    chamber: str = param("cap", "-", "where the relief valve sits", choices=("cap", "rod", "both", "none"))
    flow_gain: float = param(1e-9, "m^3/(s Pa)", "relief flow per Pa above the cracking pressure (1e-9: 60 L/min at +1 MPa)", 1e-13, 1e-6)


@dataclass(frozen=True)
class FrictionExtras:
    """Friction the nominal model does not have (hardware-like scenarios)."""

    stribeck_ratio: float = param(1.0, "-", "static/Coulomb friction ratio Fs/Fco (1 = no Stribeck effect)", 1.0, 5.0)
    stribeck_velocity_mps: float = param(1e-3, "m/s", "Stribeck velocity v_st", 1e-6, 1.0)
    seal_coefficient: float = param(0.0, "-", "seal friction as a fraction of (p1 A1 + p2 A2), acting like Coulomb friction", 1e-6, 0.1, zero_ok=True)


@dataclass(frozen=True)
class Deviations:
    """The simulated plant's parameters as factors of the nominal press (1 = the controllers' model is right)."""

    mass_factor: float = param(1.0, "-", "plant mass / nominal", 0.1, 10.0)
    damping_factor: float = param(1.0, "-", "plant viscous damping / nominal", 0.01, 10.0, zero_ok=True)
    bulk_modulus_factor: float = param(1.0, "-", "plant bulk modulus / nominal", 0.1, 10.0)
    coulomb_factor: float = param(1.0, "-", "plant Coulomb friction / nominal", 0.01, 10.0, zero_ok=True)
    flow_gain_factor: float = param(1.0, "-", "plant valve flow gain / nominal (both edges)", 0.1, 10.0)
    supply_pressure_factor: float = param(1.0, "-", "plant supply pressure / nominal", 0.1, 2.0)


@dataclass(frozen=True)
class PositionSensor:
    """Displacement transducer (e.g. magnetostrictive, SSI/CANopen CiA 406)."""

    resolution_m: float = param(1e-6, "m", "quantisation step of the reading (0: none)", 1e-9, 1e-3, zero_ok=True)
    noise_rms_m: float = param(0.3e-6, "m", "white noise before quantisation", 1e-10, 1e-3, zero_ok=True)
    offset_m: float = param(0.0, "m", "reading minus true position", -0.01, 0.01)
    range_min_m: float = param(-0.01, "m", "lowest reading the transducer can report", -10.0, 10.0)
    range_max_m: float = param(0.25, "m", "highest reading the transducer can report", -10.0, 10.0)

    def check(self):
        if self.range_max_m <= self.range_min_m:
            return [("range_max_m", self.range_max_m, f"greater than range_min_m ({self.range_min_m:g} m)")]
        return []


@dataclass(frozen=True)
class PressureSensor:
    """Pressure transducer with a 4-20 mA output (paper: WIKA S-10, 0-25 MPa) read by a 16-bit ADC."""

    range_pa: float = param(25e6, "Pa", "pressure at 20 mA (4 mA = 0 Pa)", 1e5, 1e9)
    adc_bits: int = param(16, "bit", "resolution of the reading over the transducer range", 8, 24)
    noise_rms_pa: float = param(2.5e3, "Pa", "white noise on the reading", 0.1, 1e6, zero_ok=True)
    offset_p1_pa: float = param(0.0, "Pa", "zero offset of the cap-side transducer", -1e6, 1e6)
    offset_p2_pa: float = param(0.0, "Pa", "zero offset of the rod-side transducer", -1e6, 1e6)
    current_min_ma: float = param(3.6, "mA", "below this loop current the reading is a broken wire (NAMUR NE 43)", 0.0, 4.0)
    current_max_ma: float = param(21.0, "mA", "above this loop current the reading is a short / overrange (NAMUR NE 43)", 20.0, 30.0)


@dataclass(frozen=True)
class SensorParams:
    position: PositionSensor = section(PositionSensor, "displacement transducer")
    pressure: PressureSensor = section(PressureSensor, "chamber pressure transducers")


@dataclass(frozen=True)
class StepLoad:
    """A force step: ``force_n`` from ``on_s`` until ``off_s``."""

    TYPE = "step"
    force_n: float = param(5000.0, "N", "force; positive opposes +x (resists the downstroke)", -1e7, 1e7)
    on_s: float = param(0.0, "s", "switch-on time", 0.0, 1e6)
    off_s: float = param(1e9, "s", "switch-off time", 0.0, 1e9)

    def check(self):
        if self.off_s <= self.on_s:
            return [("off_s", self.off_s, f"later than on_s ({self.on_s:g} s)")]
        return []


@dataclass(frozen=True)
class SineLoad:
    """A sinusoidal force ``offset_n + amplitude_n sin(2 pi f t + phase_rad)``."""

    TYPE = "sine"
    amplitude_n: float = param(1000.0, "N", "amplitude; positive opposes +x", 0.0, 1e7)
    frequency_hz: float = param(0.05, "Hz", "frequency (0: a constant force)", 1e-6, 1000.0, zero_ok=True)
    phase_rad: float = param(0.0, "rad", "phase at t = 0", -10.0, 10.0)
    offset_n: float = param(0.0, "N", "constant part", -1e7, 1e7)


@dataclass(frozen=True)
class ContactLoad:
    """A workpiece: a contact spring (and damper) that pushes back once the ram passes ``onset_m``."""

    TYPE = "contact"
    onset_m: float = param(0.1, "m", "position where the tool touches the workpiece", 0.0, 10.0)
    stiffness_npm: float = param(5e7, "N/m", "workpiece stiffness (the plant's RK4 step must resolve it: checked against plant.substep_s)", 1.0, 1e11, zero_ok=True)
    damping_nspm: float = param(0.0, "N s/m", "workpiece damping (acts only while in contact and compressing)", 1e-3, 1e9, zero_ok=True)


@dataclass(frozen=True)
class CsvLoad:
    """A force time series from a CSV file with columns ``t_s`` and ``force_n`` (linear interpolation, held
    outside the recorded span). The path is relative to the scenario file."""

    TYPE = "csv"
    file: str = param("", "-", "CSV file with columns t_s, force_n (positive opposes +x)")
    scale: float = param(1.0, "-", "factor applied to the force column", -100.0, 100.0)

    def check(self):
        return [("file", self.file, "a CSV file name")] if not self.file else []


Load = StepLoad | SineLoad | ContactLoad | CsvLoad


@dataclass(frozen=True)
class PlantParams:
    """The simulated press: the nominal press times the deviations, plus what only the plant knows."""

    deviations: Deviations = section(Deviations, "plant parameters relative to the nominal press")
    valve: ValveParams = section(ValveParams, "servo-proportional valve dynamics and imperfections")
    relief: ReliefParams = section(ReliefParams, "pressure relief valve")
    friction: FrictionExtras = section(FrictionExtras, "friction beyond the nominal model")
    initial_position_m: float | None = param(None, "m", "ram position at t = 0 (null: the reference's start)", 0.0, 10.0)
    substep_s: float = param(2e-4, "s", "fixed RK4 integration step inside each sample (accuracy: docs/model.md)", 1e-6, 1e-3)
    cavitation_pa: float = param(0.0, "Pa", "chamber pressure floor (vapour pressure, gauge)", -1e5, 1e6)


# --------------------------------------------------------------------------------------------------
# references


@dataclass(frozen=True)
class Move:
    """One jerk-limited point-to-point move, followed by a dwell."""

    to_m: float = param(0.1, "m", "target position", 0.0, 10.0)
    v_max_mps: float = param(0.05, "m/s", "velocity limit", 1e-6, 10.0)
    a_max_mps2: float = param(0.5, "m/s^2", "acceleration limit", 1e-6, 1000.0)
    j_max_mps3: float = param(10.0, "m/s^3", "jerk limit", 1e-6, 1e6)
    dwell_s: float = param(0.5, "s", "hold time after arriving", 0.0, 1e6)


@dataclass(frozen=True)
class TrajectoryParams:
    """The reference. ``paper``: x = A sin(2 pi t / T + pi/2) + A + offset, the paper's (37) (T = 12 s, A = 60 mm);
    trajectory II (38) is the same formula over 0-6 s. The offset keeps the ram off the top end stop, which (37)
    touches exactly at t = 6, 18, ... s. ``moves``: jerk-limited point-to-point moves from the start position."""

    kind: str = param("paper", "-", "reference type", choices=("paper", "moves", "hold"))
    amplitude_m: float = param(0.06, "m", "sine amplitude A (paper: 60 mm)", 0.0, 10.0)
    period_s: float = param(12.0, "s", "sine period T (paper: 2 pi / (pi/6) = 12 s)", 0.01, 1e6)
    offset_m: float = param(0.005, "m", "added to the paper's formula so that the ram stays off the end stop", 0.0, 10.0)
    start_m: float = param(0.1, "m", "start position for 'moves' and the position for 'hold'", 0.0, 10.0)
    moves: tuple[Move, ...] = param([], "-", "the moves of a 'moves' reference, in order")

    def span(self) -> tuple[float, float]:
        """Lowest and highest reference position [m]."""
        if self.kind == "paper":
            return self.offset_m, self.offset_m + 2.0 * self.amplitude_m
        pts = [self.start_m] + [m.to_m for m in self.moves]
        return min(pts), max(pts)

    def check(self):
        if self.kind == "moves" and not self.moves:
            return [("moves", [], "at least one move for kind 'moves'")]
        return []


# --------------------------------------------------------------------------------------------------
# a scenario: what is simulated (the controllers' configuration comes from the press configuration)


@dataclass(frozen=True)
class Scenario:
    """An offline experiment on the simulated press: the reference, the plant's deviations and imperfections,
    the loads, the sensors and the random seed. The press's nominal parameters and the controllers' gains come
    from ``press_config`` (a path relative to the scenario file)."""

    description: str = param("", "-", "one line shown in reports")
    press_config: str = param("../press.yaml", "-", "the press configuration (nominal model, gains), relative to this file")
    press: dict = param({}, "-", "this press's own values of press: keys (e.g. its valve's data sheet: valve_overlap_v, "
                        "valve_bandwidth_hz), replacing those of press_config for this scenario; the controllers use them "
                        "(what a user would write into the press configuration of that press)")
    duration_s: float = param(120.0, "s", "simulated time", 1e-3, 1e6)
    seed: int = param(1, "-", "random seed of the sensor noise", 0, 2**32 - 1)
    trajectory: TrajectoryParams = section(TrajectoryParams, "the reference")
    plant: PlantParams = section(PlantParams, "the simulated plant")
    sensors: SensorParams = section(SensorParams, "the sensor models")
    loads: tuple[Load, ...] = param([], "-", "external forces on the ram; each item has a 'type'")
    computation_delay_samples: int = param(0, "samples", "samples between reading the sensors and the command reaching the valve", 0, 10)
    metric_start_s: float = param(0.5, "s", "errors are counted from this time on (the paper's figures skip the start)", 0.0, 1e6)
    step_window_s: float = param(0.3, "s", "'outside steps' metrics exclude this long after each load step edge", 0.0, 100.0)
    recipe: str | None = param(None, "-", "a press-cycle recipe (config/recipes/*.yaml), relative to this file: the run executes its steps from the trajectory's start position instead of following the trajectory (null: none)")
    identify: str | None = param(None, "-", "an identification stroke (config/recipes/identify.yaml, relative to this file): "
                                 "`pressctl sim` runs it, with its position guard, instead of a controller")

    def check(self):
        out = []
        if self.metric_start_s >= self.duration_s:
            out.append(("metric_start_s", self.metric_start_s, f"less than duration_s ({self.duration_s:g} s)"))
        return out


def check_scenario_against_press(scn: Scenario, press: PressParams) -> list:
    """Cross-file checks: the reference and the start position must fit in the stroke."""
    out = []
    lo, hi = scn.trajectory.span()
    if hi > press.stroke_m or lo < 0.0:
        key = "trajectory.offset_m" if scn.trajectory.kind == "paper" else "trajectory.moves"
        out.append((key, round(hi, 9) if hi > press.stroke_m else round(lo, 9),
                    f"a reference within the stroke [0, {press.stroke_m:g}] m (reference spans {lo:g}..{hi:g} m)"))
    x0 = scn.plant.initial_position_m
    if x0 is not None and x0 > press.stroke_m:
        out.append(("plant.initial_position_m", x0, f"within the stroke [0, {press.stroke_m:g}] m"))
    pos = scn.sensors.position
    if pos.range_min_m > 0.0 or pos.range_max_m < press.stroke_m:
        key = "sensors.position.range_min_m" if pos.range_min_m > 0.0 else "sensors.position.range_max_m"
        out.append((key, getattr(pos, key.rsplit(".", 1)[1]), f"a transducer range covering the stroke [0, {press.stroke_m:g}] m (the simulated reading is clamped to it)"))
    return out
