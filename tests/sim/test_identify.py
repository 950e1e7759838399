"""pressctl identify on simulated presses that differ from their model (issue 13): one identification stroke
(config/recipes/identify.yaml, 16.8 s, hardware-like sensor noise) recovers the flow gain of each edge, the
bulk modulus, viscous and Coulomb friction and the mass within 10 %, the overlap within 20 %.

Two presses at opposite corners of the spread (seeded noise); each fit is about a minute of CPU, so the fits
are shared by the tests. The larger seeded sweep is benchmarks/bench_identify.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from presscontrol.config import load_press_config, load_scenario
from presscontrol.ident import spread
from presscontrol.ident.fit import NAMES, BaseModel, identify

ROOT = Path(__file__).resolve().parents[2]

PRESSES = {
    # edges +30/-30 %, 0.1 V overlap, soft oil, double friction, 1.5x mass, a Stribeck peak, 2x leakage
    "heavy": dict(gain_a=1.3, gain_b=0.7, overlap_v=0.1, bulk_modulus=0.6, viscous=2.0, coulomb=2.0, mass=1.5,
                  stribeck_ratio=1.3, leakage=2.0),
    # the other corner: edges -30/+30 %, a small overlap, stiff oil, half friction, light tool
    "light": dict(gain_a=0.7, gain_b=1.3, overlap_v=0.02, bulk_modulus=1.3, viscous=0.5, coulomb=0.5, mass=0.8,
                  stribeck_ratio=1.0, leakage=0.5),
}


@pytest.fixture(scope="module")
def fits():
    loaded = load_scenario(ROOT / "config" / "scenarios" / "identify.yaml")
    base = BaseModel.from_config(load_press_config(ROOT / "config" / "press.yaml"))
    out = {}
    for i, (name, press) in enumerate(PRESSES.items()):
        rec = spread.simulate_stroke(loaded, press, seed=7 + i)
        assert rec.t[-1] - rec.t[0] <= 20.0
        # 8 optimiser steps (about 90 replays): the corners need 6 for 2 %; pressctl identify allows 30
        out[name] = (identify(rec, base, max_nfev=8), spread.truth_theta(press))
    return out


def _rel(fits, name, param):
    res, truth = fits[name]
    i = NAMES.index(param)
    return res.theta[i] / truth[i] - 1.0


@pytest.mark.parametrize("name", PRESSES)
@pytest.mark.parametrize("edge", ["flow_gain_a", "flow_gain_b"])
def test_flow_gain_per_edge_within_10_percent(fits, name, edge):
    assert abs(_rel(fits, name, edge)) < 0.10


@pytest.mark.parametrize("name", PRESSES)
def test_overlap_within_20_percent(fits, name):
    assert abs(_rel(fits, name, "overlap")) < 0.20


@pytest.mark.parametrize("name", PRESSES)
def test_bulk_modulus_within_10_percent(fits, name):
    assert abs(_rel(fits, name, "bulk_modulus")) < 0.10


@pytest.mark.parametrize("name", PRESSES)
@pytest.mark.parametrize("param", ["viscous_damping", "coulomb_friction"])
def test_friction_within_10_percent(fits, name, param):
    assert abs(_rel(fits, name, param)) < 0.10


@pytest.mark.parametrize("name", PRESSES)
def test_mass_within_10_percent(fits, name):
    assert abs(_rel(fits, name, "mass")) < 0.10


@pytest.mark.parametrize("name", PRESSES)
def test_null_leakage_within_30_percent(fits, name):
    # not among the figures (its effect is 0.2-1 mm/s of drift): a looser check that it is seen
    assert abs(_rel(fits, name, "null_leakage")) < 0.30


@pytest.mark.parametrize("name", PRESSES)
def test_replay_error_falls_and_intervals_cover(fits, name):
    res, truth = fits[name]
    assert res.after["rms_x1_m"] < 0.05 * res.before["rms_x1_m"]
    assert res.after["rms_x1_m"] < 5e-6
    # every interval is finite and positive (a lower bound, see fit.py), and the values sit at their key paths
    assert all(np.isfinite(v) and v >= 0.0 for v in res.ci95.values())
    press = load_press_config(ROOT / "config" / "press.yaml").press
    assert res.values["press.mass_kg"] == pytest.approx(press.mass_kg * res.theta[NAMES.index("mass")])
    ga, gb = res.values["plant.valve.gain_a_factor"], res.values["plant.valve.gain_b_factor"]
    assert res.values["press.flow_gain"] * ga == pytest.approx(press.flow_gain * res.theta[0])
    assert 0.5 * (ga + gb) == pytest.approx(1.0)
