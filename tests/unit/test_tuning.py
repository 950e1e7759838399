"""The tuning package: the declared spread and its sampler, the search spaces, the objective."""

import dataclasses
import math
from pathlib import Path

import pytest

from presscontrol.config import load_scenario
from presscontrol.control.gains import ControlParams
from presscontrol.tuning import space, spread
from presscontrol.tuning.evaluate import DIVERGED_M, with_gains
from presscontrol.tuning.tuner import (DU_REF_V, E_MARGIN_M, E_MARGIN_REF_M, E_REF_M, U_ENABLE_REF_V, U_ENABLE_V,
                                       W_DIV, objective)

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


def _run(e, du=1e-3, diverged=False, rms=None):
    return {"max_abs_error_true_m": e, "max_abs_error_outside_steps_true_m": e, "rms_error_true_m": e / 3.0 if rms is None else rms,
            "rms_du_v": du, "diverged": diverged, "finite": math.isfinite(e)}


def test_objective_terms():
    J, p = objective([_run(E_REF_M * 3.0, DU_REF_V, rms=E_REF_M)], [_run(20e-6)])
    assert p["tracking"] == pytest.approx(math.log(4.0)) and p["rms"] == pytest.approx(math.log(2.0))
    assert p["valve"] == pytest.approx(math.log(2.0))
    assert p["margin"] == 0.0 and p["instability"] == 0.0 and p["enable"] == 0.0
    assert J == pytest.approx(math.log(16.0))
    # relative: halving the error of either scenario is worth the same
    a, _ = objective([_run(400e-6, rms=100e-6), _run(8e-6, rms=8e-6)], [])
    b, _ = objective([_run(200e-6, rms=50e-6), _run(8e-6, rms=8e-6)], [])
    c, _ = objective([_run(400e-6, rms=100e-6), _run(4e-6, rms=4e-6)], [])
    assert a - b == pytest.approx(a - c, rel=0.2)
    # beyond the margin on a perturbed plant: penalised
    J2, p2 = objective([_run(E_REF_M * 3.0, DU_REF_V, rms=E_REF_M)], [_run(E_MARGIN_M + 2 * E_MARGIN_REF_M)])
    assert p2["margin"] == pytest.approx(math.log(3.0)) and J2 > J
    # a divergence (non-finite) costs the clipped error plus the instability weight
    J3, p3 = objective([_run(E_REF_M * 3.0, DU_REF_V, rms=E_REF_M)], [_run(math.inf, math.nan, diverged=True)])
    assert p3["diverged"] == 1
    assert p3["margin"] == pytest.approx(math.log1p((DIVERGED_M - E_MARGIN_M) / E_MARGIN_REF_M))
    assert p3["instability"] == pytest.approx(W_DIV / 2)
    assert J3 > J2


def test_objective_counts_the_rms_error_and_not_a_quiet_valve():
    """The flat ridge the first objective drifted along (docs/tuning.md, "Gains that follow"): the EDO tuned on
    the identified hardware-I went from 14.2 um max / 1.1 um RMS / 14.8 mV to 16.6 / 2.1 / 3.2 (J lower by
    0.48 with ln(1 + dU / 10 mV) and max|e| only). The objective must now prefer the set that tracks."""
    start = _run(14.2e-6, 14.8e-3, rms=1.11e-6)
    soft = _run(16.6e-6, 3.2e-3, rms=2.13e-6)
    assert objective([start], [])[0] < objective([soft], [])[0]
    # the RMS error counts as much as the max: doubling either costs the same
    j0 = objective([_run(10e-6, 5e-3, rms=3e-6)], [])[0]
    j_max = objective([_run(21e-6, 5e-3, rms=3e-6)], [])[0]
    j_rms = objective([_run(10e-6, 5e-3, rms=7e-6)], [])[0]
    assert j_max - j0 == pytest.approx(j_rms - j0, rel=1e-9)
    # the valve term: nearly free far below du_ref, ln 2 per doubling far above it (chatter is paid for)
    v = [objective([_run(10e-6, du)], [])[1]["valve"] for du in (2e-3, 4e-3, 160e-3, 320e-3)]
    assert v[0] < 0.02 and v[1] < 0.05
    assert v[3] - v[2] == pytest.approx(2 * math.log(2.0), rel=0.02)


def test_objective_penalises_an_enable_kick_above_the_bound():
    tr = [_run(5e-6, 5e-3)]
    base, p0 = objective(tr, [])
    assert p0["enable"] == 0.0
    ok, p1 = objective(tr, [], [{"enable_kick_v": U_ENABLE_V * 0.99}])
    assert p1["enable"] == 0.0 and ok == base
    bad, p2 = objective(tr, [], [{"enable_kick_v": U_ENABLE_V + 2 * U_ENABLE_REF_V}])
    assert p2["enable"] == pytest.approx(math.log(3.0)) and bad > base
    nan, p3 = objective(tr, [], [{"enable_kick_v": math.nan}])
    assert p3["enable"] > p2["enable"]


def test_enable_kick_of_the_shipped_and_of_a_kicking_edo():
    """The enable check the objective uses measures what tests/sim/test_closed_loop.py bounds: the shipped EDO
    stays under 50 mV; the set the first tuner found (K = c1 + c2/phi 593 1/s) kicked 67 mV."""
    from presscontrol.tuning.evaluate import Case, run_case

    scn = str(SCN / "paper-I.yaml")
    shipped = run_case(Case(scn, "edo", (), None, None, "t:enable", kind="enable"))
    assert 0.0 < shipped["enable_kick_v"] < U_ENABLE_V and shipped["finite"] and not shipped["diverged"]
    first = (("c3_ps", 327.5), ("flow_window_s", 0.4702), ("lam_i_ps2", 2186.0), ("lam_ps", 255.5),
             ("observer_bandwidth_radps", 286.7), ("phi_mps", 0.01744))
    kicked = run_case(Case(scn, "edo", first, None, None, "t:enable", kind="enable"))
    assert kicked["enable_kick_v"] > U_ENABLE_V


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
