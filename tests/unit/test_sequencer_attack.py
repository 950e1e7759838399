"""The press-cycle sequencer under injected faults (the attack on this wave's sequencer): NaN and wrong force
feedback, the operator's stop and a safety hold in every step. An idealised press (position control tracks
the reference exactly, force control its force reference, a part of 20 kN/mm at 120 mm) is enough to drive
every transition; the invariant is the recipe rule's own: no return (or approach) after pressing starts
unless the MEASURED force is below RETURN_FORCE_MAX_N, and the cycle ends in position control.

The sequencer is presscontrol/cycle/sequencer.py, another helper's file this wave: the defects found are
the xfail(strict) tests below, described in the attack report."""

import math

import pytest

from presscontrol.config import load_press_config
from presscontrol.control.force import MODE_FORCE, SEL_FORCE, SEL_LIMIT, SEL_POSITION
from presscontrol.cycle.pipeline import make_cycle_pipeline
from presscontrol.cycle.recipe import RETURN_FORCE_MAX_N, ApproachStep, PressStep, ReturnStep, load_recipe

CFG = load_press_config("config/press.yaml")
RECIPE = load_recipe("config/recipes/press-50kN.yaml", CFG)
K_NPM = 2e7
SURFACE_M = 0.12
STEPS = range(len(RECIPE.steps))


def _run(fault=None, t_end_s=40.0, dt=1e-3, speed=None):
    """(sequencer, pipeline, starts) of one cycle on the idealised press; ``fault(t, seq, pipe, F)`` returns
    the measured force (and may act on the pipeline), ``speed(t, seq, v)`` the measured speed. ``starts``: (step, measured force, true force) at each
    step's first cycle."""
    pipe = make_cycle_pipeline(CFG, None, RECIPE, 0.02)
    seq, c, a1 = pipe.seq, pipe.controller, pipe.model.A1
    x = 0.02
    pipe.x1, pipe.x2, pipe.p1, pipe.p2 = x, 0.0, 0.0, 0.0
    pipe.reset(0.0, x, 0.0, 0.0)
    starts, k_prev, t = [], seq.k, 0.0
    while t < t_end_s and not seq.done:
        t += dt
        if c.fmode == MODE_FORCE:
            xr = pipe.x1d
            xf = SURFACE_M + seq.fd / K_NPM if seq.fd > 0.0 else min(xr, SURFACE_M)
            xn, c.sel = (xr, SEL_LIMIT) if xf > xr else (xf, SEL_FORCE)
        else:
            xn, c.sel = pipe.x1d, SEL_POSITION
        v, x = (xn - x) / dt, xn
        f_true = K_NPM * max(0.0, x - SURFACE_M)
        f_meas = fault(t, seq, pipe, f_true) if fault else f_true
        v_meas = speed(t, seq, v) if speed else v
        pipe.x1, pipe.x2, pipe.p1, pipe.p2 = x, v_meas, f_meas / a1, 0.0
        pipe.reference(t)
        if seq.k != k_prev:
            starts.append((seq.steps[seq.k] if 0 <= seq.k < len(seq.steps) else seq.k, f_meas, f_true))
            k_prev = seq.k
    return seq, pipe, starts


def _moves_after_pressing(starts):
    pressed, out = False, []
    for step, fm, ft in starts:
        pressed = pressed or isinstance(step, PressStep)
        if pressed and isinstance(step, (ReturnStep, ApproachStep)):
            out.append((step.name, fm, ft))
    return out


def _from_step(k, value):
    """The measured force replaced by value(F) from 50 ms into step k on."""
    state = {"on": False}

    def fault(t, seq, pipe, f):
        if seq.k == k and t - seq.t0_step >= 0.05:
            state["on"] = True
        return value(f) if state["on"] else f
    return fault


def _ends_safe(seq, pipe, starts):
    assert seq.done
    assert pipe.controller.fmode != MODE_FORCE
    for name, fm, ft in _moves_after_pressing(starts):
        assert fm < RETURN_FORCE_MAX_N and ft < RETURN_FORCE_MAX_N, (name, fm, ft)


def test_the_idealised_press_runs_the_shipped_recipe_ok():
    seq, pipe, starts = _run()
    assert seq.ok and [getattr(s, "name", s) for s, _, _ in starts][-2:] == ["return", len(RECIPE.steps)]
    _ends_safe(seq, pipe, starts)


@pytest.mark.parametrize("k", STEPS)
def test_a_stop_in_every_step_decompresses_and_never_returns(k):
    state = {"done": False, "returned": False}

    def fault(t, seq, pipe, f):
        if state["done"] and isinstance(seq.step, ReturnStep) and seq.k != k:
            state["returned"] = True
        if seq.k == k and t - seq.t0_step >= 0.05 and not state["done"]:
            state["done"] = True
            pipe.stop_cycle()
        return f
    seq, pipe, starts = _run(fault)
    assert state["done"] and not seq.ok and "stopped" in seq.nok_reason
    _ends_safe(seq, pipe, starts)
    assert not state["returned"]


@pytest.mark.parametrize("k", STEPS)
def test_a_safety_hold_in_every_step_ends_the_cycle_in_position_control(k):
    state = {"done": False}

    def fault(t, seq, pipe, f):
        if seq.k == k and t - seq.t0_step >= 0.05 and not state["done"]:
            state["done"] = True
            pipe.hold()
        return f
    seq, pipe, starts = _run(fault)
    assert not seq.ok and "held" in seq.nok_reason
    _ends_safe(seq, pipe, starts)


@pytest.mark.parametrize("k", [0, 1, 4])
def test_a_stuck_force_sensor_outside_the_decompress_ends_safe(k):
    state = {"v": None}

    def fault(t, seq, pipe, f):
        if seq.k == k and t - seq.t0_step >= 0.05 and state["v"] is None:
            state["v"] = f
        return f if state["v"] is None else state["v"]
    _ends_safe(*_run(fault))


# the defect these tests found (fixed): a decompress step that timed out went on to the return whatever the
# measured force (NaN, stuck at the press force, an offset); the cycle now ends NOK holding the position when F
# is not known to be below RETURN_FORCE_MAX_N


@pytest.mark.parametrize("k", STEPS[:4])
def test_no_return_while_the_measured_force_is_nan(k):
    _ends_safe(*_run(_from_step(k, lambda f: math.nan)))


@pytest.mark.parametrize("k", [2, 3])
def test_no_return_while_the_force_sensor_is_stuck_at_the_press_force(k):
    state = {"v": None}

    def fault(t, seq, pipe, f):
        if seq.k == k and t - seq.t0_step >= 0.05 and state["v"] is None:
            state["v"] = f
        return f if state["v"] is None else state["v"]
    _ends_safe(*_run(fault))


@pytest.mark.parametrize("k", STEPS[:4])
def test_no_return_while_the_measured_force_reads_30_kN_high(k):
    _ends_safe(*_run(_from_step(k, lambda f: f + 30000.0)))


@pytest.mark.parametrize("k,n", [(1, 5), (2, 5), (4, 10**9)])
def test_a_nan_force_measurement_makes_the_part_nok(k, n):
    state = {"n": 0}

    def fault(t, seq, pipe, f):
        if seq.k == k and t - seq.t0_step >= 0.05 and state["n"] < n:
            state["n"] += 1
            return math.nan
        return f
    seq, _, _ = _run(fault)
    assert seq.done and not seq.ok


# cycle/result.py part_result: a cycle cut off mid-dwell was NOK with the first failing evaluation element as its
# reason (fixed: "the cycle did not end" comes first)
def test_a_cycle_cut_off_mid_dwell_says_it_did_not_end():
    from presscontrol.cycle.result import part_result

    seq, _, _ = _run(t_end_s=3.8)  # inside the 1 s dwell
    assert not seq.done
    part = part_result(seq)
    assert part["result"] == "nok" and part["nok_reason"].startswith("the cycle did not end"), part["nok_reason"]


@pytest.mark.parametrize("n,contact", [(1, False), (3, False), (4, True), (10, True)])
def test_approach_contact_needs_the_condition_held_for_contact_confirm_s(n, contact):
    """In the middle of the approach (the reference at 50 mm/s, the free-motion force 4.5 kN), the force reads
    8 kN high and the speed 0 for n cycles: a contact only once the condition has held contact_confirm_s (3 ms: its 4th cycle), recorded at its
    first cycle."""
    t_on = 1.0
    assert RECIPE.steps[0].contact_confirm_s == pytest.approx(0.003)

    def on(t, seq):
        return seq.k == 0 and t_on - 1e-9 <= t < t_on + (n - 0.5) * 1e-3

    seq, _, _ = _run(lambda t, seq, pipe, f: f + 8000.0 if on(t, seq) else f,
                     speed=lambda t, seq, v: 0.0 if on(t, seq) else v)
    t_end = seq.t_end[0]
    if contact:
        assert t_end == pytest.approx(t_on + 3e-3, abs=1e-6) and seq.contact_t == pytest.approx(t_on, abs=1e-6)
    else:
        assert t_end > 2.0 and seq.ok  # it moved on to its target; the cycle is OK


def test_approach_contact_is_not_looked_for_while_the_reference_is_nearly_at_rest():
    """The force 5 kN high and the speed 0 over the first 20 ms of the approach (the reference below
    contact_min_speed_ratio x speed_mps): no contact, the approach moves on to its target."""
    def on(t, seq):
        return seq.k == 0 and t - seq.t0_step < 0.02

    seq, _, _ = _run(lambda t, seq, pipe, f: f + 5000.0 if on(t, seq) else f,
                     speed=lambda t, seq, v: 0.0 if on(t, seq) else v)
    assert seq.t_end[0] > 2.0 and seq.ok


def test_a_decompress_timeout_with_the_force_measured_low_still_returns():
    """The decompress step cannot end because the ram never comes to rest (the speed reads 10 mm/s) but the
    measured force is near 0: NOK on the timeout, and the return runs (the part is unloaded)."""
    k_dec = next(i for i, s in enumerate(RECIPE.steps) if s.TYPE == "decompress")
    seq, pipe, starts = _run(speed=lambda t, seq, v: 0.01 if seq.k == k_dec else v)
    assert not seq.ok and seq.nok_reason.startswith("timeout in step decompress") and "no return" not in seq.nok_reason
    assert [getattr(s, "name", s) for s, _, _ in starts][-2:] == ["return", len(RECIPE.steps)]
    _ends_safe(seq, pipe, starts)


def test_a_decompress_timeout_with_the_force_stuck_high_holds_and_says_so():
    k_dec = next(i for i, s in enumerate(RECIPE.steps) if s.TYPE == "decompress")
    seq, pipe, starts = _run(_from_step(k_dec - 1, lambda f: 40000.0))
    assert not seq.ok and "the position is held, no return" in seq.nok_reason
    assert not any(isinstance(s, ReturnStep) for s, _, _ in starts)
    _ends_safe(seq, pipe, starts)
