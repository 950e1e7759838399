"""The references: exact derivatives (checked against finite differences), limits, exact end positions."""

import math

import pytest

from presscontrol.params import Move, TrajectoryParams
from presscontrol.trajectory import MovesTrajectory, StopTrajectory, make_trajectory, s_curve_times, stop_trajectory


def _fd_check(traj, t0, t1, n=4000, h=1e-6):
    """Central differences of x, v, a against v, a, j at n points; returns the worst relative mismatch."""
    worst = 0.0
    for i in range(n):
        t = t0 + (t1 - t0) * (i + 0.5) / n
        xm, vm, am, _ = traj.eval(t - h)
        xp, vp, ap, _ = traj.eval(t + h)
        _, v, a, j = traj.eval(t)
        for num, ana, scale in (((xp - xm) / (2 * h), v, 1e-3), ((vp - vm) / (2 * h), a, 1e-2), ((ap - am) / (2 * h), j, 1e-1)):
            worst = max(worst, abs(num - ana) / max(scale, abs(ana)))
    return worst


def test_paper_sine_matches_eq37():
    tp = TrajectoryParams(kind="paper", amplitude_m=0.06, period_s=12.0, offset_m=0.005)
    tr = make_trajectory(tp)
    assert tr.duration_s == math.inf
    for t in (0.0, 1.3, 6.0, 11.9, 47.25):
        x, v, a, j = tr.eval(t)
        assert x == pytest.approx(0.06 * math.sin(math.pi / 6 * t + math.pi / 2) + 0.06 + 0.005, abs=1e-12)
    assert tr.eval(6.0)[0] == pytest.approx(0.005, abs=1e-12)  # the bottom of the sine: the offset
    assert tr.eval(0.0)[0] == pytest.approx(0.125, abs=1e-12)
    assert _fd_check(tr, 0.01, 24.0) < 1e-4


def test_paper_sine_speed_is_31mmps():
    tr = make_trajectory(TrajectoryParams(kind="paper"))
    vmax = max(abs(tr.eval(0.001 * i)[1]) for i in range(12000))
    assert vmax == pytest.approx(0.06 * math.pi / 6, rel=1e-6)


def test_hold():
    tr = make_trajectory(TrajectoryParams(kind="hold", start_m=0.042))
    assert tr.eval(0.0) == (0.042, 0.0, 0.0, 0.0)
    assert tr.eval(1e6) == (0.042, 0.0, 0.0, 0.0)


MOVES = (
    Move(to_m=0.15, v_max_mps=0.05, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.5),  # reaches v and a limits
    Move(to_m=0.149, v_max_mps=0.05, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.2),  # short: neither
    Move(to_m=0.13, v_max_mps=0.2, a_max_mps2=0.3, j_max_mps3=50.0, dwell_s=0.0),  # a reached, v not
    Move(to_m=0.13, dwell_s=0.3),  # zero distance
    Move(to_m=0.02, v_max_mps=0.1, a_max_mps2=2.0, j_max_mps3=5.0, dwell_s=1.0),  # jerk-dominated, downward
)


def test_moves_limits_continuity_and_end_positions():
    tp = TrajectoryParams(kind="moves", start_m=0.1, moves=MOVES)
    tr = make_trajectory(tp)
    assert tr.eval(-1.0) == (0.1, 0.0, 0.0, 0.0)
    n = 200000
    prev = tr.eval(0.0)
    dt = tr.duration_s / n
    for i in range(1, n + 1):
        t = i * dt
        x, v, a, j = tr.eval(t)
        mv = _move_at(tr, t)
        assert abs(v) <= mv.v_max_mps * (1 + 1e-9)
        assert abs(a) <= mv.a_max_mps2 * (1 + 1e-9)
        assert abs(j) <= mv.j_max_mps3 * (1 + 1e-9)
        # continuity of x, v, a (jerk may jump)
        assert abs(x - prev[0]) <= 0.2 * dt * 1.001 + 1e-12
        assert abs(v - prev[1]) <= 2.0 * dt * 1.001 + 1e-12
        assert abs(a - prev[2]) <= 50.0 * dt * 1.001 + 1e-12
        prev = (x, v, a, j)
    assert tr.eval(tr.duration_s) == (0.02, 0.0, 0.0, 0.0)
    assert tr.eval(tr.duration_s + 5.0) == (0.02, 0.0, 0.0, 0.0)
    # each move ends exactly at its target, at rest, and dwells there
    t_end = _move_end_times(tp)
    for (t_arrive, mv) in t_end:
        for t in (t_arrive + 1e-9, t_arrive + 0.5 * mv.dwell_s):
            x, v, a, j = tr.eval(t)
            assert x == mv.to_m and v == 0.0 and a == 0.0 and j == 0.0


def test_moves_derivatives_match_finite_differences():
    tr = make_trajectory(TrajectoryParams(kind="moves", start_m=0.1, moves=MOVES))
    # away from the jerk switches, central differences agree with the analytic derivatives
    worst = 0.0
    ts = tr._t
    for k in range(len(ts) - 1):
        a, b = ts[k], ts[k + 1]
        if b - a < 1e-3:
            continue
        worst = max(worst, _fd_check(tr, a + 1e-4, b - 1e-4, n=50))
    assert worst < 1e-4


def test_s_curve_is_time_optimal_shape():
    # long move: v and a limits reached, Ta = v/a + a/j, cruise fills the rest
    tj, ta, tv, vp = s_curve_times(0.1, 0.05, 0.5, 10.0)
    assert (tj, vp) == (pytest.approx(0.05), 0.05)
    assert ta == pytest.approx(0.15)
    assert vp * ta + vp * tv == pytest.approx(0.1)
    # short move: peak velocity lowered so that the distance is exact
    for D in (1e-3, 1e-5, 0.004):
        tj, ta, tv, vp = s_curve_times(D, 0.05, 0.5, 10.0)
        assert tv == 0.0 and vp < 0.05
        assert vp * ta == pytest.approx(D, rel=1e-9)


def test_moves_trajectory_is_monotone_within_a_move():
    tr = MovesTrajectory(0.0, (Move(to_m=0.1, v_max_mps=0.05, a_max_mps2=0.5, j_max_mps3=10.0, dwell_s=0.0),))
    xs = [tr.eval(i * 1e-3)[0] for i in range(int(tr.duration_s * 1000) + 2)]
    assert all(b >= a for a, b in zip(xs, xs[1:]))
    assert xs[-1] == 0.1


def test_time_going_backwards_is_still_correct():
    tr = make_trajectory(TrajectoryParams(kind="moves", start_m=0.1, moves=MOVES))
    fwd = [tr.eval(0.01 * i) for i in range(300)]
    back = [tr.eval(0.01 * i) for i in reversed(range(300))]
    assert fwd == list(reversed(back))


def _move_end_times(tp):
    out = []
    t = 0.0
    x = tp.start_m
    for mv in tp.moves:
        tj, ta, tv, vp = s_curve_times(abs(mv.to_m - x), mv.v_max_mps, mv.a_max_mps2, mv.j_max_mps3)
        t += 2 * ta + tv
        out.append((t, mv))
        t += mv.dwell_s
        x = mv.to_m
    return out


def _move_at(tr, t):
    tp_moves = MOVES
    ends = _move_end_times(TrajectoryParams(kind="moves", start_m=0.1, moves=MOVES))
    for (t_arrive, mv) in ends:
        if t <= t_arrive + mv.dwell_s + 1e-12:
            return mv
    return tp_moves[-1]


@pytest.mark.parametrize("v0,a0", [(0.031, 0.0), (-0.02, 0.3), (0.0, 0.0), (0.05, -0.5)])
def test_stop_trajectory(v0, a0):
    T = 0.08
    tr = StopTrajectory(0.1, v0, a0, T)
    x, v, a, j = tr.eval(0.0)
    assert (x, v, a) == (pytest.approx(0.1), pytest.approx(v0), pytest.approx(a0))
    assert _fd_check(tr, 1e-4, T - 1e-4, n=500) < 1e-4
    # at the end: at rest, continuous in x, v, a and jerk
    xe, ve, ae, je = tr.eval(T - 1e-9)
    assert xe == pytest.approx(tr.end_m, abs=1e-12) and abs(ve) < 1e-12 and abs(ae) < 1e-8 and abs(je) < 1e-5
    assert tr.eval(T + 1.0) == (tr.end_m, 0.0, 0.0, 0.0)
    assert tr.end_m == pytest.approx(0.1 + 0.4 * v0 * T + a0 * T * T / 20.0)


def test_stop_trajectory_respects_the_deceleration():
    tr = stop_trajectory(0.1, 0.031, 1.0)
    peak = max(abs(tr.eval(tr.duration_s * i / 1000)[2]) for i in range(1001))
    assert peak == pytest.approx(1.0, rel=1e-3)
    xs = [tr.eval(tr.duration_s * i / 1000)[0] for i in range(1001)]
    assert all(b >= a for a, b in zip(xs, xs[1:]))  # no reversal
