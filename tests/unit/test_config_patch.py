"""Press configuration patches (``patch_of:``): what ``pressctl tune`` and ``pressctl identify`` write."""

from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.config import load_press_config
from presscontrol.errors import ConfigError

PRESS = Path(__file__).resolve().parents[2] / "config" / "press.yaml"


def _patch(tmp_path, text, name="patch.yaml"):
    p = tmp_path / name
    p.write_text(f"patch_of: {PRESS}\n" + text)
    return p


def test_a_patch_is_its_base_with_its_keys_replaced(tmp_path):
    cfg = load_press_config(_patch(tmp_path, "press:\n  mass_kg: 200.0\ncontrol:\n  edo:\n    lam_ps: 120.0\n"),
                            environment=True)  # the frame map stays relative to the base
    base = load_press_config(PRESS)
    assert cfg.press.mass_kg == 200.0 and cfg.control.edo.lam_ps == 120.0
    assert cfg.press.stroke_m == base.press.stroke_m and cfg.control.edo.c3_ps == base.control.edo.c3_ps


def test_config_check_accepts_a_patch_and_names_a_bad_key_in_it(tmp_path, capsys):
    assert main(["config", "check", str(_patch(tmp_path, "press:\n  mass_kg: 200.0\n"))]) == 0
    bad = _patch(tmp_path, "press:\n  mass_kg: -1.0\n", name="bad.yaml")
    capsys.readouterr()
    assert main(["config", "check", str(bad)]) == 2
    out = capsys.readouterr()
    assert "press.mass_kg" in out.out + out.err


@pytest.mark.parametrize("patch_of, what", [("nosuch.yaml", "an existing press configuration file"),
                                            ("", "the press configuration this patch changes"),
                                            ("[1, 2]", "the press configuration this patch changes")])
def test_a_patch_whose_base_is_missing_is_refused_naming_patch_of(tmp_path, patch_of, what):
    p = tmp_path / "p.yaml"
    p.write_text(f"patch_of: {patch_of}\npress:\n  mass_kg: 200.0\n")
    with pytest.raises(ConfigError) as ei:
        load_press_config(p)
    assert ei.value.problems[0][0] == "patch_of" and what in ei.value.problems[0][2]


def test_a_patch_of_a_patch_is_refused(tmp_path):
    first = _patch(tmp_path, "press:\n  mass_kg: 200.0\n", name="first.yaml")
    second = tmp_path / "second.yaml"
    second.write_text(f"patch_of: {first.name}\npress:\n  mass_kg: 210.0\n")
    with pytest.raises(ConfigError) as ei:
        load_press_config(second)
    assert "itself a patch" in ei.value.problems[0][2]
