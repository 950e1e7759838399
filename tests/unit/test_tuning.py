"""The tuning package: the declared spread and its sampler, the search spaces, the objective."""

import dataclasses
import math
from pathlib import Path

import pytest

from presscontrol.config import load_scenario
from presscontrol.control.gains import ControlParams
from presscontrol.tuning import space, spread
from presscontrol.tuning.evaluate import DIVERGED_M, with_gains
from presscontrol.tuning.tuner import DU_REF_V, E_MARGIN_M, E_MARGIN_REF_M, E_REF_M, W_DIV, objective

SCN = Path(__file__).resolve().parents[2] / "config" / "scenarios"


def test_sample_is_seeded_and_inside_the_declared_spread():
    a, b, c = spread.sample(40, 7), spread.sample(40, 7), spread.sample(40, 8)
    assert a == b and a != c
    for ps in a:
        for r in spread.SPREAD:
            v = getattr(ps, r.name)
            assert r.lo <= v <= r.hi, (r.name, v)
        assert ps.delay_samples in (0, 1)
    # the sample really spans the spread (not a constant): both delays, both ends of the flow gain
    assert {ps.delay_samples for ps in a} == {0, 1}
    kq = [ps.flow_gain_a for ps in a]
    assert min(kq) < 0.75 and max(kq) > 1.25
    # every quantity is declared with a unit, once
    names = [r.name for r in spread.SPREAD]
    assert len(names) == len(set(names)) and all(r.unit for r in spread.SPREAD)
    assert spread.spread_table()[-1]["name"] == "delay_samples"


def test_perturb_changes_the_plant_only():
    ls = load_scenario(SCN / "mismatch-I.yaml")
    ps = spread.PlantSample(flow_gain_a=1.4, flow_gain_b=0.7, bulk_modulus=0.5, mass=1.6, viscous_friction=2.0,
                            coulomb_friction=0.5, valve_bandwidth_hz=40.0, null_leakage=3.0, delay_samples=1, seed=99)
    p = spread.perturb(ls, ps)
    assert p.config is ls.config  # the controllers' model and gains: untouched
    assert p.scenario.trajectory == ls.scenario.trajectory and p.scenario.loads == ls.scenario.loads
    dev, v = p.scenario.plant.deviations, p.scenario.plant.valve
    base = ls.scenario.plant
    # factors multiply the base scenario's (mismatch-I: m 1.3, b 0.75, beta 0.7, Fco 1.25)
    assert dev.mass_factor == pytest.approx(1.3 * 1.6)
    assert dev.damping_factor == pytest.approx(0.75 * 2.0)
    assert dev.bulk_modulus_factor == pytest.approx(0.7 * 0.5)
    assert dev.coulomb_factor == pytest.approx(1.25 * 0.5)
    assert (v.gain_a_factor, v.gain_b_factor) == pytest.approx((1.4, 0.7))
    assert v.bandwidth_hz == 40.0 and v.null_leakage == pytest.approx(3.0 * base.valve.null_leakage)
    assert p.scenario.computation_delay_samples == 1 and p.scenario.seed == 99
    assert spread.perturb(ls, None) is ls
    # the plant built from it has the perturbed physics, the nominal press is unchanged
    from presscontrol.sim.plant import Plant

    plant = Plant.from_scenario(p)
    assert plant.model.m == pytest.approx(ls.config.press.mass_kg * 1.3 * 1.6)
    assert ls.config.press.mass_kg == 175.0


@pytest.mark.parametrize("name", sorted(space.SPACES))
def test_search_spaces_lie_inside_the_declared_ranges(name):
    cp = ControlParams()
    rec = getattr(cp, name)
    for k in space.knobs(name):
        meta = space.declared(type(rec), k.key)
        assert meta["unit"], k.key
        assert 0 < k.lo < k.hi
        if meta.get("lo") is not None:
            assert k.lo >= meta["lo"], k.key
        if meta.get("hi") is not None:
            assert k.hi <= meta["hi"], k.key
        # the shipped value is inside the search range (the tuner starts there)
        assert k.lo <= getattr(rec, k.key) <= k.hi, k.key
    z = space.encode(name, rec)
    g = space.decode(name, z)
    for k in space.knobs(name):
        assert g[k.key] == pytest.approx(getattr(rec, k.key), rel=1e-3)
    # a decoded point is a valid record
    with_gains(load_scenario(SCN / "paper-II.yaml").config, name, space.decode(name, [1.0] * len(z)))


def test_tunable_controllers_and_the_literal_paper_sets():
    assert {"edo", "arc", "pid_ff"} <= set(space.tunable())
    for n in ("edo_paper", "pid", "pid_e"):
        assert n not in space.SPACES and "literally" in space.NOT_TUNABLE[n]


def test_knob_log_scale_roundtrip_and_clipping():
    k = space.Knob("x", 10.0, 1000.0)
    assert k.to_unit(100.0) == pytest.approx(0.5)
    assert k.from_unit(0.5) == pytest.approx(100.0)
    assert k.to_unit(1.0) == 0.0 and k.to_unit(1e9) == 1.0
    assert k.from_unit(-3) == 10.0 and k.from_unit(7) == pytest.approx(1000.0)


def _run(e, du=1e-3, diverged=False):
    return {"max_abs_error_true_m": e, "max_abs_error_outside_steps_true_m": e, "rms_du_v": du, "diverged": diverged,
            "finite": math.isfinite(e)}


def test_objective_terms():
    J, p = objective([_run(E_REF_M * 3.0, DU_REF_V)], [_run(20e-6)])
    assert p["tracking"] == pytest.approx(math.log(4.0)) and p["valve"] == pytest.approx(math.log(2.0))
    assert p["margin"] == 0.0 and p["instability"] == 0.0 and J == pytest.approx(math.log(8.0))
    # relative: halving the error of either scenario is worth the same
    a, _ = objective([_run(400e-6), _run(8e-6)], [])
    b, _ = objective([_run(200e-6), _run(8e-6)], [])
    c, _ = objective([_run(400e-6), _run(4e-6)], [])
    assert a - b == pytest.approx(a - c, rel=0.2)
    # beyond the margin on a perturbed plant: penalised
    J2, p2 = objective([_run(E_REF_M * 3.0, DU_REF_V)], [_run(E_MARGIN_M + 2 * E_MARGIN_REF_M)])
    assert p2["margin"] == pytest.approx(math.log(3.0)) and J2 > J
    # a divergence (non-finite) costs the clipped error plus the instability weight
    J3, p3 = objective([_run(E_REF_M * 3.0, DU_REF_V)], [_run(math.inf, math.nan, diverged=True)])
    assert p3["diverged"] == 1
    assert p3["margin"] == pytest.approx(math.log1p((DIVERGED_M - E_MARGIN_M) / E_MARGIN_REF_M))
    assert p3["instability"] == pytest.approx(W_DIV / 2)
    assert J3 > J2


def test_with_gains_checks_the_record():
    from presscontrol.errors import ConfigError

    cfg = load_scenario(SCN / "paper-II.yaml").config
    before = cfg.control.edo.lam_ps
    cfg2 = with_gains(cfg, "edo", {"lam_ps": 99.0})
    assert cfg2.control.edo.lam_ps == 99.0 and cfg.control.edo.lam_ps == before != 99.0
    assert cfg2.control.arc is cfg.control.arc
    with pytest.raises(ConfigError, match="control.edo.b0_nspm"):
        with_gains(cfg, "edo", {"b0_nspm": 1e7})
    assert with_gains(cfg, "edo", {}) is cfg
    assert dataclasses.is_dataclass(cfg2)
