"""The valve's fail-safe position (``valve.fail_safe``) with the holding valve closed.

'vent' (P blocked, A->T and B->T open a little): the cap side vents to tank and the trapped rod side ends up
carrying the ram's weight alone (p2 = G/A2). Getting there is a ONE-TIME settle, not a drift: the rod-side oil,
trapped at p2_0 (12.7 MPa at rest at null, 6.3 MPa moving down, 16.5 MPa moving up at 31 mm/s), decompresses to
G/A2, so the ram moves UP by V2 (p2_0 - G/A2) / (beta A2) -- 0.4 to 3.8 mm over the stroke -- at the pace the
small A->T opening lets the cap-side oil out (about 2 s with the 2 % opening). The stopping distance of the
moving ram is inside that: trapping the rod side stops it within v0 / omega_2 (about 0.1 mm), and the settle
is monotone. After the settle nothing flows any more (no P edge feeds either chamber) and the ram holds to
micrometres. 'center' keeps the old behaviour (test_plant_physics: the creep to the compression bound).
"""

import math

import pytest

from presscontrol.params import PlantParams, PressParams, ValveParams
from presscontrol.sim.plant import Plant

PRESS = PressParams()
SPEED = 0.031                  # m/s, the paper's trajectory speed
SETTLE_S = 2.5                 # the vented settle with the 2 % fail-safe opening (measured: < 2 s)
HOLD_S = 5.0
DRIFT_MAX_M = 0.1e-3           # after the settle, over HOLD_S (measured: below 0.3 um)


def vent_plant(**kw) -> Plant:
    return Plant(PRESS, PlantParams(valve=ValveParams(fail_safe="vent", **kw)))


def bring_to(p: Plant, x0: float, start: str) -> None:
    """At rest at x0, or passing x0 at about 31 mm/s downwards / upwards under the valve (holding valve open)."""
    if start == "rest":
        p.reset(x0)
        return
    down = start == "down"
    p.reset(max(0.0, x0 - 0.01) if down else min(PRESS.stroke_m, x0 + 0.01))
    u = 1.1 if down else -1.5
    for _ in range(5000):
        if (p.x1_m >= x0) if down else (p.x1_m <= x0):
            break
        p.step(u)
    assert abs(abs(p.x2_mps) - SPEED) < 0.003, p.x2_mps


def run_fail_safe(p: Plant, seconds: float) -> list[float]:
    xs = []
    for _ in range(int(round(seconds / p.dt_s))):
        p.step(0.0, holding_valve_open=False, valve_enabled=False)
        xs.append(p.x1_m)
    return xs


@pytest.mark.parametrize("start", ["rest", "down", "up"])
@pytest.mark.parametrize("x0", [0.005, 0.1, 0.2])
def test_vented_fail_safe_settles_once_by_the_rod_side_decompression_then_holds(x0, start):
    p = vent_plant()
    m = p.model
    bring_to(p, x0, start)
    xa, v0, p20 = p.x1_m, p.x2_mps, p.p2_pa
    V2 = m.volumes(xa)[1]
    p2_end = m.G / m.A2                       # the rod side carries the ram alone
    rise = V2 * (p20 - p2_end) / (m.beta * m.A2)       # decompression of the trapped rod-side oil
    omega2 = (m.beta * m.A2 ** 2 / (V2 * m.m)) ** 0.5
    vp = p.params.valve
    spool_lag = 2.0 * vp.damping / (2.0 * 3.141592653589793 * vp.bandwidth_hz)
    # stopping a moving ram on the trapped oil (v0 / omega_2), plus what the cap side is still fed while the
    # spool closes (the mean lag of its 2nd-order step response, 2 zeta / omega_n)
    stop = abs(v0) * (1.0 / omega2 + spool_lag)

    xs = run_fail_safe(p, SETTLE_S)
    settle = xs[-1] - xa
    # the settle: upwards by the decompression (within 2 %: V2 grows a little on the way), never further out
    assert -1.02 * rise <= settle <= -0.98 * rise, (settle, rise)
    assert max(xs) - xa <= stop + 1e-6       # a moving-down ram overshoots downwards by at most its stop
    assert xa - min(xs) <= 1.02 * rise + 1e-6
    # the cap side vented to tank, the rod side at G/A2; the valve is in its fail-safe position
    assert p.p1_pa - m.pt < 5e3
    assert p.p2_pa == pytest.approx(p2_end, rel=0.01)
    assert p.fail_safe_pos == pytest.approx(1.0, abs=1e-9) and abs(p.spool_v) < 1e-9
    assert p.u_applied_v == 0.0

    # then it holds: no flow feeds either chamber
    x_settled = p.x1_m
    xs = run_fail_safe(p, HOLD_S)
    drift = max(abs(x - x_settled) for x in xs)
    assert drift < DRIFT_MAX_M
    assert drift < 5e-6                       # in fact micrometres
    f1, f2 = p.net_flows()
    assert f2 == 0.0 and abs(f1) < 1e-9


def test_vented_fail_safe_ends_the_center_creep():
    # at rest at 5 mm with the holding valve closed: centred (the controller's null) the ram is still creeping
    # down after the vented valve has long come to rest
    c = Plant(PRESS, PlantParams(valve=ValveParams(fail_safe="center")))
    c.reset(0.005)
    v = vent_plant()
    v.reset(0.005)
    for q in (c, v):
        run_fail_safe(q, SETTLE_S)
    xc, xv = c.x1_m, v.x1_m
    run_fail_safe(c, HOLD_S)
    run_fail_safe(v, HOLD_S)
    assert c.x1_m - xc > 0.1e-3               # center: still creeping (towards its ~1 mm bound)
    assert abs(v.x1_m - xv) < 5e-6


def test_center_fail_safe_is_the_null_command():
    # 'center': a disabled valve is a valve at null, sample for sample (same spool dynamics, same leakage)
    a = Plant(PRESS, PlantParams(valve=ValveParams(fail_safe="center")))
    b = Plant(PRESS, PlantParams(valve=ValveParams(fail_safe="center")))
    for q in (a, b):
        q.reset(0.1)
        for _ in range(100):
            q.step(1.0)
    for _ in range(2000):
        a.step(2.0, holding_valve_open=False, valve_enabled=False)   # the command is ignored
        b.step(0.0, holding_valve_open=False)
    assert (a.x1_m, a.p1_pa, a.p2_pa, a.spool_v) == (b.x1_m, b.p1_pa, b.p2_pa, b.spool_v)
    assert a.fail_safe_pos == 0.0


def test_enabled_valve_at_null_is_unchanged_and_re_enable_returns_to_the_operating_range():
    # enabled at null with the holding valve closed: the old creep (test_plant_physics holds its bound)
    v = vent_plant()
    v.reset(0.1)
    run_fail_safe(v, 0.5)
    assert v.fail_safe_pos > 0.99
    # the enable back: the spool leaves the fail-safe position with its dynamics and follows the command
    v.valve_enabled = True
    for _ in range(200):
        v.step(0.5)
    assert v.fail_safe_pos == 0.0 and v.fail_safe_vps == 0.0       # exactly: the fast path again
    assert v.spool_v == pytest.approx(0.5, abs=1e-6) and v.x2_mps > 0.0
    f1, _ = v.fail_safe_flows()
    assert f1 == 0.0


def test_spool_moves_to_the_fail_safe_position_with_its_own_dynamics():
    v = vent_plant()
    v.reset(0.1)
    travel = []
    for _ in range(20):
        v.step(0.0, holding_valve_open=False, valve_enabled=False)
        travel.append(v.fail_safe_pos)
    # 80 Hz, zeta 0.7: not there after 1 ms, there (within its 5 % overshoot) after ~10 ms
    assert 0.0 < travel[0] < 0.2
    assert all(b >= a for a, b in zip(travel[:8], travel[1:8]))
    assert 0.95 < travel[9] < 1.05 and abs(travel[-1] - 1.0) < 0.05


def test_reset_with_the_valve_disabled_starts_vented_at_rest():
    v = vent_plant()
    v.valve_enabled = False
    v.reset(0.1)
    m = v.model
    assert v.p1_pa == m.pt and v.p2_pa == pytest.approx(m.G / m.A2)
    assert v.fail_safe_pos == 1.0
    run_fail_safe(v, 12.0)          # long enough for any decaying travel error to underflow
    assert abs(v.x1_m - 0.1) < 1e-6 and v.fail_safe_pos == 1.0


def test_disabled_with_the_holding_valve_open_lowers_the_ram_slowly():
    # B->T is open too: the ram sinks under its weight through the small fail-safe opening (G/A2 on it)
    v = vent_plant()
    v.valve_enabled = False
    v.reset(0.1)
    for _ in range(3000):
        v.step(0.0, holding_valve_open=True)
    m = v.model
    k = m.kqv * v.params.valve.fail_safe_opening * m.u_max
    # steady sinking: B->T passes A2 v (orifice law at p2), the cap side refills from the tank line (A->T,
    # reverse flow) and the force balance A1 p1 - A2 p2 - b v - Fc tanh(v / v_s) + G = 0 holds
    vel, p1, p2 = v.x2_mps, v.p1_pa, v.p2_pa
    assert 0.0 < vel < k * (m.G / m.A2) ** 0.5 / m.A2          # slower than without friction
    assert -v.fail_safe_flows(True)[1] == pytest.approx(k * (p2 - m.pt) ** 0.5, rel=1e-9)
    assert m.A2 * vel == pytest.approx(-v.net_flows(True)[1], rel=1e-3)   # B->T (+ its T-edge leakage)
    resid = m.A1 * p1 - m.A2 * p2 - m.b * vel - m.Fc * math.tanh(vel / m.vs) + m.G
    assert abs(resid) < 1e-3 * m.G
    assert p1 <= m.pt + 1e3


def test_rhs_with_the_fail_safe_travel_matches_rk4():
    import numpy as np
    from scipy.integrate import solve_ivp

    v = vent_plant()
    v.reset(0.1)
    y0 = [v.x1_m, v.x2_mps, v.p1_pa, v.p2_pa, v.spool_v, v.spool_vps, 0.0, 0.0]
    T = 0.3
    sol = solve_ivp(lambda t, y: v.rhs(t, y, 0.0, holding_valve_open=False, valve_enabled=False), (0.0, T), y0,
                    method="Radau", rtol=1e-10, atol=np.array([1e-12, 1e-10, 1e-2, 1e-2, 1e-12, 1e-9, 1e-12, 1e-9]))
    run_fail_safe(v, T)
    ref = sol.y[:, -1]
    assert abs(v.x1_m - ref[0]) < 1e-8 and abs(v.p1_pa - ref[2]) < 10.0 and abs(v.p2_pa - ref[3]) < 10.0
    assert abs(v.fail_safe_pos - ref[6]) < 1e-9
