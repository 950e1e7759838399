"""Judge a part from its force-displacement curve and key values, as press-fit monitors do.

:func:`evaluate` takes the recipe's :class:`~presscontrol.cycle.recipe.Evaluation`, the curve (positions and
forces in time order, and the step of each point) and the key values, and returns ``(ok, first_failure,
details)``: every window, key value, the envelope and the hold band are checked in that order, the part is
OK only if all pass, and ``first_failure`` names the first failing element (``window final-force: entered
through left, expected bottom``). Runs once per cycle, after it: not in the 1 kHz path.

Window sides: ``left`` = x below x_min, ``right`` = x above x_max, ``bottom`` = F below f_min, ``top`` = F above
f_max. A curve point outside the window is classified by the side it lies beyond (the first of left, right,
bottom, top that holds, after a crossing is interpolated to the edge it passed).
"""

from __future__ import annotations

import math


def _inside(w, x, f):
    return w.x_min_m <= x <= w.x_max_m and w.f_min_n <= f <= w.f_max_n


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


def check_window(w, xs, fs):
    """(passed, message, info) of one window on the curve."""
    n = len(xs)
    if w.kind == "threshold":
        prev = None
        for i in range(n):
            if not (w.x_min_m <= xs[i] <= w.x_max_m):
                prev = None
                continue
            if fs[i] >= w.f_min_n:
                x = xs[i]
                if prev is not None and fs[i] != fs[prev]:
                    s = (w.f_min_n - fs[prev]) / (fs[i] - fs[prev])
                    x = xs[prev] + s * (xs[i] - xs[prev])
                return True, "", {"position_m": x}
            prev = i
        return False, f"never reached {w.f_min_n:g} N within [{w.x_min_m * 1e3:g}, {w.x_max_m * 1e3:g}] mm", {}
    first = None
    for i in range(n):
        if _inside(w, xs[i], fs[i]):
            first = i
            break
    if w.kind == "block":
        if first is None:
            return True, "", {}
        return False, f"touched at {xs[first] * 1e3:.3f} mm, {fs[first]:.0f} N", {}
    if first is None:
        return False, "never entered", {}
    entry = "start" if first == 0 else _side(w, xs[first - 1], fs[first - 1], xs[first], fs[first])
    last = None
    for i in range(first, n):
        if not _inside(w, xs[i], fs[i]):
            last = i
            break
    exit_ = "none" if last is None else _side(w, xs[last], fs[last], xs[last - 1], fs[last - 1])
    info = {"entry": entry, "exit": exit_}
    if w.entry != "any" and entry != w.entry:
        return False, f"entered through {entry}, expected {w.entry}", info
    if w.exit != "any" and exit_ != w.exit:
        return False, f"left through {exit_}, expected {w.exit}", info
    if last is not None:
        for i in range(last, n):  # re-entering after the exit is a second pass: not allowed
            if _inside(w, xs[i], fs[i]):
                return False, f"re-entered at {xs[i] * 1e3:.3f} mm, {fs[i]:.0f} N", info
    return True, "", info


def check_envelope(env, xs, fs, loading):
    """Every loading point within [x_m[0], x_m[-1]] between the interpolated bounds."""
    xe = env.x_m
    for x, f, ld in zip(xs, fs, loading):
        if not ld or x < xe[0] or x > xe[-1]:
            continue
        j = 0
        while j < len(xe) - 2 and x > xe[j + 1]:
            j += 1
        s = (x - xe[j]) / (xe[j + 1] - xe[j])
        lo = env.f_min_n[j] + s * (env.f_min_n[j + 1] - env.f_min_n[j])
        hi = env.f_max_n[j] + s * (env.f_max_n[j + 1] - env.f_max_n[j])
        if not lo <= f <= hi:
            return False, f"{f:.0f} N at {x * 1e3:.3f} mm outside [{lo:.0f}, {hi:.0f}] N"
    return True, ""


def evaluate(ev, xs, fs, loading, values: dict, hold_error_max_n=None):
    """(ok, first_failure or '', details list) for an Evaluation ``ev``. ``loading`` flags the curve points of
    the press and hold steps; ``values`` are the key values (None = not measured)."""
    details = []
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
