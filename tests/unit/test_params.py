"""The parameter declaration mechanism: every bad value is named by its key path, value and expectation."""

from __future__ import annotations

from pathlib import Path

import pytest

from presscontrol.config import PressConfig, load_press_config, read_yaml
from presscontrol.errors import ConfigError
from presscontrol.params import PressParams, Scenario, from_mapping, reference_rows

ROOT = Path(__file__).resolve().parents[2]


def problems(cls, data):
    with pytest.raises(ConfigError) as info:
        from_mapping(cls, data)
    return info.value.problems, str(info.value)


def shipped(changes: dict) -> dict:
    """config/press.yaml as a mapping with ``changes`` (nested mappings) applied: a complete configuration
    with the values under test."""
    data = read_yaml(ROOT / "config" / "press.yaml")

    def merge(into, new):
        for k, v in new.items():
            if isinstance(v, dict) and isinstance(into.get(k), dict):
                merge(into[k], v)
            else:
                into[k] = v
    merge(data, changes)
    return data


def test_defaults_are_the_paper_press():
    p = PressParams()
    assert p.area_cap_m2 == pytest.approx(5.0265e-3)
    assert p.area_rod_m2 == pytest.approx(3.0361e-3)
    assert p.supply_pressure_pa == 2e7 and p.mass_kg == 175.0


def test_config_press_yaml_equals_declared_defaults():
    cfg = load_press_config(ROOT / "config" / "press.yaml")
    assert cfg.press == PressParams()


def test_unknown_key_named_with_suggestion():
    probs, text = problems(PressConfig, shipped({"press": {"mass_kgg": 10}}))
    assert probs[0][0] == "press.mass_kgg"
    assert "did you mean 'mass_kg'" in text


@pytest.mark.parametrize(
    "data, path, value",
    [
        ({"press": {"mass_kg": "heavy"}}, "press.mass_kg", "heavy"),
        ({"press": {"mass_kg": True}}, "press.mass_kg", True),
        ({"press": {"mass_kg": float("nan")}}, "press.mass_kg", float("nan")),
        ({"press": {"stroke_m": 0.0}}, "press.stroke_m", 0.0),
        ({"press": {"dead_volume_cap_m3": 0.0}}, "press.dead_volume_cap_m3", 0.0),
        ({"press": {"dead_volume_rod_m3": -1e-4}}, "press.dead_volume_rod_m3", -1e-4),
        ({"press": {"tank_pressure_pa": 3e6, "supply_pressure_pa": 2e6}}, "press.tank_pressure_pa", 3e6),
        ({"press": {"area_rod_m2": 6e-3}}, "press.area_rod_m2", 6e-3),
        ({"press": 5}, "press", 5),
    ],
)
def test_each_class_of_error_names_key_and_value(data, path, value):
    probs, text = problems(PressConfig, shipped(data))
    assert [p[0] for p in probs] == [path]
    got = probs[0][1]
    assert got == value or (got != got and value != value)  # NaN
    assert path in text and "expected" in text


def test_all_problems_reported_at_once():
    probs, _ = problems(PressConfig, shipped({"press": {"mass_kg": -1, "stroke_m": "long", "nope": 1}}))
    assert {p[0] for p in probs} == {"press.mass_kg", "press.stroke_m", "press.nope"}


def test_tagged_union_loads_and_names_bad_type():
    scn = from_mapping(Scenario, {"loads": [{"type": "step", "force_n": 5000, "on_s": 9, "off_s": 15}]})
    assert scn.loads[0].force_n == 5000.0
    probs, _ = problems(Scenario, {"loads": [{"type": "step"}, {"type": "wind"}]})
    assert probs == [("loads[1].type", "wind", "one of 'step', 'sine', 'contact', 'csv'")]


def test_yaml_one_point_one_exponent_strings_are_numbers():
    # PyYAML reads 2e7 (no dot) as a string; a press file written that way must still load
    cfg = from_mapping(PressConfig, shipped({"press": {"supply_pressure_pa": "2e7"}}))
    assert cfg.press.supply_pressure_pa == 2e7


def test_every_parameter_documents_unit_and_description():
    for title_cls in (PressConfig, Scenario):
        for key, tp, _default, unit, _rng, desc in reference_rows(title_cls):
            assert desc, f"{key} has no description"
            if tp in ("a number", "an integer"):
                assert unit, f"{key} has no unit"


def test_reference_document_is_current():
    from presscontrol.commands.config import reference_text

    doc = ROOT / "docs" / "configuration.md"
    assert doc.read_text() == reference_text(), "run: pressctl config reference --out docs/configuration.md"
