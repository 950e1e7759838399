"""Judge a part from its force-displacement curve and key values, as press-fit monitors do.

:func:`evaluate` takes the recipe's :class:`~presscontrol.cycle.recipe.Evaluation`, the curve (positions and
forces in time order, and the step of each point) and the key values, and returns ``(ok, first_failure,
details)``: the curve's points must all be finite numbers (a NaN from a failed sensor makes the part NOK, named
``curve``); every window, key value, the envelope and the hold band are checked in that order, the part is
OK only if all pass, and ``first_failure`` names the first failing element (``window final-force: entered
through left, expected bottom``). Runs once per cycle, after it: not in the 1 kHz path.

Window sides: ``left`` = x below x_min, ``right`` = x above x_max, ``bottom`` = F below f_min, ``top`` = F above
f_max. A curve point outside the window is classified by the side it lies beyond (the first of left, right,
bottom, top that holds, after a crossing is interpolated to the edge it passed).
"""

from __future__ import annotations

import math


def _side(w, x0, f0, x1, f1):
    """The side through which the segment (x0, f0) -> (x1, f1) crosses the window's border (x0, f0 outside,
    x1, f1 inside, or the reverse with the roles swapped by the caller)."""
    best = None
    for side, a, b, edge in (("left", x0, x1, w.x_min_m), ("right", x0, x1, w.x_max_m),
                             ("bottom", f0, f1, w.f_min_n), ("top", f0, f1, w.f_max_n)):
        if (a - edge) * (b - edge) < 0.0 or (a != b and b == edge):
            s = (edge - a) / (b - a)
            xi = x0 + s * (x1 - x0)
            fi = f0 + s * (f1 - f0)
            on = (side in ("left", "right") and w.f_min_n - 1e-9 <= fi <= w.f_max_n + 1e-9) or \
                 (side in ("bottom", "top") and w.x_min_m - 1e-12 <= xi <= w.x_max_m + 1e-12)
            if on and (best is None or s < best[0]):
                best = (s, side)
    if best is not None:
        return best[1]
    if x0 < w.x_min_m:
        return "left"
    if x0 > w.x_max_m:
        return "right"
    return "bottom" if f0 < w.f_min_n else "top"


def _arrays(xs, fs):
    import numpy as np

    return np.asarray(xs, dtype=float), np.asarray(fs, dtype=float)


def _inside_mask(w, xa, fa):
    return (xa >= w.x_min_m) & (xa <= w.x_max_m) & (fa >= w.f_min_n) & (fa <= w.f_max_n)


def _first(mask, start=0):
    """The first index >= start where ``mask`` holds, else None (vectorised: a curve has up to 10^6 points and a
    recipe up to 1000 windows)."""
    import numpy as np

    hits = np.flatnonzero(mask[start:])
    return int(hits[0]) + start if hits.size else None


def check_window(w, xs, fs):
    """(passed, message, info) of one window on the curve (positions and forces: sequences or arrays)."""
    xa, fa = _arrays(xs, fs)
    if w.kind == "threshold":
        inx = (xa >= w.x_min_m) & (xa <= w.x_max_m)
        i = _first(inx & (fa >= w.f_min_n))
        if i is not None:
            x = float(xa[i])
            prev = i - 1 if i > 0 and inx[i - 1] else None  # the point before, if it was within the x range
            if prev is not None and math.isfinite(fa[prev]) and math.isfinite(xa[prev]) and fa[i] != fa[prev]:
                s = (w.f_min_n - fa[prev]) / (fa[i] - fa[prev])
                x = float(xa[prev] + s * (xa[i] - xa[prev]))
            return True, "", {"position_m": x}
        return False, f"never reached {w.f_min_n:g} N within [{w.x_min_m * 1e3:g}, {w.x_max_m * 1e3:g}] mm", {}
    inside = _inside_mask(w, xa, fa)
    first = _first(inside)
    if w.kind == "block":
        if first is None:
            return True, "", {}
        return False, f"touched at {xa[first] * 1e3:.3f} mm, {fa[first]:.0f} N", {}
    if first is None:
        return False, "never entered", {}
    entry = "start" if first == 0 else _side(w, float(xa[first - 1]), float(fa[first - 1]), float(xa[first]), float(fa[first]))
    last = _first(~inside, first)
    exit_ = "none" if last is None else _side(w, float(xa[last]), float(fa[last]), float(xa[last - 1]), float(fa[last - 1]))
    info = {"entry": entry, "exit": exit_}
    if w.entry != "any" and entry != w.entry:
        return False, f"entered through {entry}, expected {w.entry}", info
    if w.exit != "any" and exit_ != w.exit:
        return False, f"left through {exit_}, expected {w.exit}", info
    if last is not None:
        again = _first(inside, last)  # re-entering after the exit is a second pass: not allowed
        if again is not None:
            return False, f"re-entered at {xa[again] * 1e3:.3f} mm, {fa[again]:.0f} N", info
    return True, "", info


def check_envelope(env, xs, fs, loading):
    """Every loading point within [x_m[0], x_m[-1]] between the interpolated bounds (vectorised)."""
    import numpy as np

    xa, fa = _arrays(xs, fs)
    xe = np.asarray(env.x_m, dtype=float)
    lo_e = np.asarray(env.f_min_n, dtype=float)
    hi_e = np.asarray(env.f_max_n, dtype=float)
    m = np.asarray(loading, dtype=bool) & (xa >= xe[0]) & (xa <= xe[-1])
    idx = np.flatnonzero(m)
    if not idx.size:
        return True, ""
    x, f = xa[idx], fa[idx]
    j = np.clip(np.searchsorted(xe, x, side="left") - 1, 0, len(xe) - 2)  # x in [xe[j], xe[j+1]]
    s = (x - xe[j]) / (xe[j + 1] - xe[j])
    lo = lo_e[j] + s * (lo_e[j + 1] - lo_e[j])
    hi = hi_e[j] + s * (hi_e[j + 1] - hi_e[j])
    bad = np.flatnonzero(~((lo <= f) & (f <= hi)))  # a NaN force is outside
    if bad.size:
        b = int(bad[0])
        return False, f"{f[b]:.0f} N at {x[b] * 1e3:.3f} mm outside [{lo[b]:.0f}, {hi[b]:.0f}] N"
    return True, ""


def evaluate(ev, xs, fs, loading, values: dict, hold_error_max_n=None):
    """(ok, first_failure or '', details list) for an Evaluation ``ev``. ``loading`` flags the curve points of
    the press and hold steps; ``values`` are the key values (None = not measured)."""
    import numpy as np

    details = []
    xs, fs = _arrays(xs, fs)  # once, for every window
    n_bad = int(np.count_nonzero(~(np.isfinite(xs) & np.isfinite(fs))))
    if n_bad:  # a measurement that is not a number: the curve cannot show the part is good
        details.append({"element": "curve", "ok": False,
                        "message": f"{n_bad} of {len(xs)} points with a non-finite position or force (a sensor fault)"})
    for w in ev.windows:
        ok, msg, info = check_window(w, xs, fs)
        details.append({"element": f"window {w.name}", "ok": ok, "message": msg, "kind": w.kind,
                        "box": [w.x_min_m, w.x_max_m, w.f_min_n, w.f_max_n], **info})
    for lim in ev.values:
        v = values.get(lim.value)
        if v is None or (isinstance(v, float) and math.isnan(v)):
            ok, msg = False, "not measured"
        elif lim.min is not None and v < lim.min:
            ok, msg = False, f"{v:g} below {lim.min:g}"
        elif lim.max is not None and v > lim.max:
            ok, msg = False, f"{v:g} above {lim.max:g}"
        else:
            ok, msg = True, ""
        details.append({"element": f"value {lim.value}", "ok": ok, "message": msg, "value": v, "min": lim.min,
                        "max": lim.max})
    if ev.envelope is not None:
        ok, msg = check_envelope(ev.envelope, xs, fs, loading)
        details.append({"element": "envelope", "ok": ok, "message": msg})
    if ev.hold_tolerance_n is not None:
        if hold_error_max_n is None:
            ok, msg = False, "no force hold"
        else:
            ok = hold_error_max_n <= ev.hold_tolerance_n
            msg = "" if ok else f"hold force error {hold_error_max_n:.0f} N above {ev.hold_tolerance_n:g} N"
        details.append({"element": "hold band", "ok": ok, "message": msg, "value": hold_error_max_n})
    for d in details:
        if not d["ok"]:
            return False, f"{d['element']}: {d['message']}", details
    return True, "", details


__all__ = ["evaluate", "check_window", "check_envelope"]
