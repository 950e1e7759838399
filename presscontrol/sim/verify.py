"""Checking the plant's fixed-step integrator against a reference integrator (scipy's Radau).

Used by ``tests/sim/test_plant_integrator.py`` and ``benchmarks/bench_accuracy.py``; scipy is a development
dependency and is imported only here, inside the functions.

The reference integrates the same right-hand side (:meth:`Plant.rhs`: the hydraulic model plus valve spool,
leakage, relief, friction extras, loads) sample by sample with the command held over each sample (ZOH), so
the comparison measures the integration error only.
"""

from __future__ import annotations

import math

import numpy as np


def reversal_command(n: int, dt_s: float = 1e-3) -> list[float]:
    """A closed-loop-like command sequence [V] with velocity reversals: a slow sine (the trajectory), a faster
    one (the controller's corrections) and a few steps (load-step reactions)."""
    out = []
    for k in range(n):
        t = k * dt_s
        u = 1.2 * math.sin(2.0 * math.pi * 0.8 * t) + 0.15 * math.sin(2.0 * math.pi * 7.0 * t)
        if 0.9 <= t < 1.0:
            u += 0.5
        out.append(u)
    return out


def rk4_states(plant, u_seq, holding_valve_open: bool = True) -> np.ndarray:
    """Step ``plant`` through ``u_seq``; rows [t, x1, x2, p1, p2, spool] after each sample (first row: start)."""
    rows = [(plant.t_s, plant.x1_m, plant.x2_mps, plant.p1_pa, plant.p2_pa, plant.spool_v)]
    for u in u_seq:
        plant.step(u, holding_valve_open)
        rows.append((plant.t_s, plant.x1_m, plant.x2_mps, plant.p1_pa, plant.p2_pa, plant.spool_v))
    return np.asarray(rows)


def radau_states(plant, u_seq, holding_valve_open: bool = True, rtol: float = 1e-10) -> np.ndarray:
    """The reference solution from the plant's present state, one ``solve_ivp(Radau)`` per sample."""
    from scipy.integrate import solve_ivp

    dt = plant.dt_s
    y = np.array([plant.x1_m, plant.x2_mps, plant.p1_pa, plant.p2_pa, plant.spool_v, plant.spool_vps])
    # absolute tolerances scaled to each state's size: 1e-13 m, 1e-11 m/s, 1e-5 Pa, 1e-12 V
    atol = np.array([1e-13, 1e-11, 1e-5, 1e-5, 1e-12, 1e-9])
    t = plant.t_s
    rows = [(t, *y[:5])]
    for u in u_seq:
        if u > plant._u_max:
            u = plant._u_max
        elif u < -plant._u_max:
            u = -plant._u_max
        # the sample is the open interval (t, t + dt): a load step at a sample instant acts from it on (the
        # collocation point at the interval's end must not see the next sample's load)
        lo, hi = t + 1e-9, t + dt - 1e-9
        sol = solve_ivp(lambda tt, yy, lo=lo, hi=hi, u=u: plant.rhs(min(max(tt, lo), hi), yy, u, holding_valve_open), (t, t + dt), y,
                        method="Radau", rtol=rtol, atol=atol)
        if not sol.success:  # pragma: no cover
            raise RuntimeError(f"Radau failed at t = {t:g} s: {sol.message}")
        y = sol.y[:, -1]
        t += dt
        rows.append((t, *y[:5]))
    return np.asarray(rows)


def compare(rk4: np.ndarray, ref: np.ndarray) -> dict:
    """Max absolute differences: position [m], velocity [m/s], pressures [Pa], spool [V]."""
    d = np.abs(rk4 - ref)
    return {"x1_m": float(d[:, 1].max()), "x2_mps": float(d[:, 2].max()),
            "p_pa": float(max(d[:, 3].max(), d[:, 4].max())), "spool_v": float(d[:, 5].max())}


def step_command(n: int, dt_s: float = 1e-3, amplitude_v: float = 2.0, half_period_s: float = 0.15) -> list[float]:
    """+-``amplitude_v`` steps [V], switching every ``half_period_s`` (starting positive): the sharpest command
    a controller gives (a load-step reaction, a jog), with flow and pressure transients at every switch."""
    out = []
    for k in range(n):
        t = k * dt_s
        out.append(amplitude_v if int(t / half_period_s) % 2 == 0 else -amplitude_v)
    return out
