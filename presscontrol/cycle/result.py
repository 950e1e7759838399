"""A finished cycle's results: the part's record (what the press stores, from the measurement) and the offline
report of ``pressctl sim`` (from the simulated TRUE state). Run once per cycle, after it."""

from __future__ import annotations

import numpy as np

from presscontrol.cycle.evaluate import evaluate
from presscontrol.cycle.recipe import HoldStep, PressStep, ReturnStep
from presscontrol.hydraulics import hydraulic_force_n


def part_result(seq) -> dict:
    """The record of one part from a finished (or ended) :class:`~presscontrol.cycle.sequencer.Sequencer`:
    recipe, key values, ok/nok with the first failing element, evaluation details, step times and the curve."""
    t, x, f, st = seq.curve()
    return part_record(seq.recipe, seq.key_values(), seq.nok_reason, seq.done, seq.step_times(), t, x, f, st,
                       bool(seq.curve_truncated))


def part_record(recipe, kv, nok_reason, done, steps, t, x, f, st, truncated=False) -> dict:
    """A part's record from its pieces: the sequencer's key values ``kv`` and ``nok_reason``, whether the cycle
    ``done``, its ``steps`` (step_times()) and the curve (t, x, F, step index per point). pressd's supervisor
    calls it with the curve read from the RT child's shared ring and the rest from its result datagram."""
    n_steps = len(recipe.steps)
    loading = [0 <= k < n_steps and isinstance(recipe.steps[k], (PressStep, HoldStep)) for k in st]
    ok, why, details = evaluate(recipe.evaluation, x, f, loading, kv, kv.get("hold_force_error_max_n"))
    if nok_reason:  # the cycle itself failed (timeout, limit, stop, held): that comes first
        ok, why = False, nok_reason
    if not done:  # cut off (the run or a daemon stop ended first): the operator reads that first
        ok, why = False, "the cycle did not end" + (f" ({why})" if why else "")
    return {
        "recipe": recipe.name,
        "recipe_version": recipe.version,
        "result": "ok" if ok else "nok",
        "nok_reason": why,
        "values": kv,
        "evaluation": details,
        "steps": steps,
        "curve": {"t_s": list(t), "x_m": list(x), "force_n": list(f), "step": [int(k) for k in st]},
        "curve_truncated": bool(truncated),
    }


def sim_cycle_report(result, seq, loaded) -> dict:
    """The ``cycle`` object of ``pressctl sim --json``: forces from the TRUE chamber pressures of the
    simulated plant (the press's own record, from the transducers, is ``part``)."""
    press = loaded.config.press
    t = result.column("t_s")
    p1 = result.column("p1_true_pa")
    p2 = result.column("p2_true_pa")
    F = hydraulic_force_n(p1, p2, press.area_cap_m2, press.area_rod_m2)
    u = result.column("u_v")
    dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    part = part_result(seq)
    steps = [{"name": s["name"], "t_start_s": s["t_start_s"], "t_end_s": s["t_end_s"]} for s in part["steps"]]
    t0 = part["steps"][0]["t_start_s"] if part["steps"] else 0.0
    t1 = seq.t_cycle1 if seq.t_cycle1 == seq.t_cycle1 else float(t[-1])

    def window(a, b):
        return (t >= a - 1e-9) & (t < b - 1e-9)

    setpoint = None
    press_win = None
    for s, (a, b) in zip(seq.steps, zip(seq.t_start, seq.t_end)):
        if isinstance(s, PressStep) and a == a:
            setpoint = s.force_n if s.mode == "force" else None
            press_win = (a, b if b == b else t1)
    hold = next((i for i, s in enumerate(seq.steps) if isinstance(s, HoldStep) and s.mode == "force"
                 and seq.t_start[i] == seq.t_start[i]), None)
    out = {"recipe": part["recipe"], "force_source": "true chamber pressures (simulated plant)"}
    cyc = window(t0, t1 + dt)
    out["peak_force_n"] = float(F[cyc].max()) if cyc.any() else None
    if setpoint is not None and press_win is not None:
        end = seq.t_end[hold] if hold is not None and seq.t_end[hold] == seq.t_end[hold] else press_win[1]
        m = window(press_win[0], end)
        out["force_overshoot_n"] = max(0.0, float(F[m].max()) - setpoint) if m.any() else None
    else:
        out["force_overshoot_n"] = None
    if hold is not None:
        hs = seq.t_start[hold]
        he = seq.t_end[hold] if seq.t_end[hold] == seq.t_end[hold] else t1
        m = window(hs + float(seq.recipe.evaluation.hold_settle_s), he)
        out["hold_force_error_max_n"] = float(np.abs(F[m] - seq.hold_set).max()) if m.any() else None
        mh = window(hs, he)
        du = np.diff(u[mh])
        out["hold_du_rms_v"] = float(np.sqrt(np.mean(du * du))) if du.size else None
        out["hold_start_s"] = float(hs)
    else:
        out["hold_force_error_max_n"] = out["hold_du_rms_v"] = out["hold_start_s"] = None
    ret = next((i for i, s in enumerate(seq.steps) if isinstance(s, ReturnStep) and seq.t_start[i] == seq.t_start[i]), None)
    if ret is not None:
        k = int(np.searchsorted(t, seq.t_start[ret] - 1e-9))
        out["force_at_return_start_n"] = float(F[min(k, len(F) - 1)])
    else:
        out["force_at_return_start_n"] = None
    relief = loaded.scenario.plant.relief
    opened = np.zeros(len(t), dtype=bool)
    if relief.chamber in ("cap", "both"):
        opened |= p1 > relief.pressure_pa
    if relief.chamber in ("rod", "both"):
        opened |= p2 > relief.pressure_pa
    out["relief_open_s"] = float(opened.sum() * dt)
    out["cycle_time_s"] = part["values"]["cycle_time_s"]
    out["result"] = part["result"]
    out["nok_reason"] = part["nok_reason"]
    out["steps"] = steps
    out["part"] = {k: v for k, v in part.items() if k not in ("curve", "steps")}
    return out


__all__ = ["part_result", "part_record", "sim_cycle_report"]
