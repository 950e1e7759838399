"""The part's evaluation against degenerate curves (the attack on this wave's evaluation): non-finite points,
a NaN just before a threshold crossing, and the vectorised window and envelope checks agreeing with the
point-by-point definition on random curves."""

import math
import random

import pytest

from presscontrol.cycle.evaluate import check_envelope, check_window, evaluate
from presscontrol.cycle.recipe import Envelope, Evaluation, Window


def test_a_non_finite_point_makes_the_part_nok_naming_the_curve():
    xs = [0.1, 0.11, 0.12, 0.121, 0.122]
    fs = [0.0, 0.0, math.nan, 2e4, 5e4]
    ok, why, details = evaluate(Evaluation(), xs, fs, [True] * 5, {})
    assert not ok and why.startswith("curve: 1 of 5 points") and details[0]["element"] == "curve"
    ok, why, _ = evaluate(Evaluation(), [0.1, math.inf], [0.0, 1.0], [True] * 2, {})
    assert not ok and why.startswith("curve")
    assert evaluate(Evaluation(), xs[:2], fs[:2], [True] * 2, {})[0]


def test_a_nan_before_a_threshold_crossing_gives_the_crossing_point_not_nan():
    w = Window(name="c", kind="threshold", x_min_m=0.1, x_max_m=0.2, f_min_n=3000.0)
    ok, _, info = check_window(w, [0.11, 0.12, 0.13], [0.0, math.nan, 5000.0])
    assert ok and info["position_m"] == 0.13


def _reference_window(w, xs, fs):
    """The point-by-point definition (what the vectorised check must agree with): inside flags, the first
    inside point, the first outside point after it, any inside point after that."""
    inside = [w.x_min_m <= x <= w.x_max_m and w.f_min_n <= f <= w.f_max_n for x, f in zip(xs, fs)]
    first = next((i for i, v in enumerate(inside) if v), None)
    if w.kind == "block":
        return first is None
    if first is None:
        return False
    last = next((i for i in range(first, len(xs)) if not inside[i]), None)
    again = last is not None and any(inside[last:])
    return first, last, again


@pytest.mark.parametrize("seed", range(5))
def test_vectorised_windows_and_envelope_agree_with_the_definition(seed):
    rng = random.Random(seed)
    for _ in range(300):
        n = rng.randint(1, 50)
        xs = sorted(rng.uniform(0, 1) for _ in range(n))
        fs = [rng.uniform(0, 1) for _ in range(n)]
        a, b = sorted(rng.uniform(0, 1) for _ in range(2))
        c, d = sorted(rng.uniform(0, 1) for _ in range(2))
        if b <= a or d <= c:
            continue
        blk = Window(name="b", kind="block", x_min_m=a, x_max_m=b, f_min_n=c, f_max_n=d)
        assert check_window(blk, xs, fs)[0] == _reference_window(blk, xs, fs)
        pas = Window(name="p", kind="pass", x_min_m=a, x_max_m=b, f_min_n=c, f_max_n=d)
        ref = _reference_window(pas, xs, fs)
        ok, msg, _ = check_window(pas, xs, fs)
        assert ok == (ref is not False and not ref[2]), (ref, msg)
        xe = sorted({round(rng.uniform(0, 1), 3) for _ in range(4)})
        if len(xe) < 2:
            continue
        lo = [rng.uniform(0, 0.5) for _ in xe]
        hi = [v + rng.uniform(0, 0.6) for v in lo]
        env = Envelope(x_m=tuple(xe), f_min_n=tuple(lo), f_max_n=tuple(hi))
        expect = True
        for x, f in zip(xs, fs):
            if xe[0] <= x <= xe[-1]:
                j = max(i for i in range(len(xe) - 1) if xe[i] <= x) if x > xe[0] else 0
                j = min(j, len(xe) - 2)
                s = (x - xe[j]) / (xe[j + 1] - xe[j])
                if not (lo[j] + s * (lo[j + 1] - lo[j]) - 1e-12 <= f <= hi[j] + s * (hi[j + 1] - hi[j]) + 1e-12):
                    expect = False
                    break
        assert check_envelope(env, xs, fs, [True] * n)[0] == expect
