"""Press-cycle recipes (``config/recipes/*.yaml``): named steps with their limits, and how a part is judged.

Declared with :func:`~presscontrol.params.param` like every configuration, so a recipe is validated at load
(unknown keys, types, ranges) and errors name the key path (``steps[1].force_n``). On top of the records'
own checks, :func:`check_recipe_against_press` refuses what the press cannot do: a force above what it can
make (A1 x min(supply pressure, relief setting)) or at/above the over-force trip, a pull beyond A2 x supply,
a position outside the soft limits, a return after pressing without a decompress step before it.

Steps (``type``): ``approach`` (position move, fast, with a force limit and contact detection), ``press``
(``mode: force``: to a force with a speed limit and a position limit; ``mode: position``: to a position with a
force limit), ``hold`` (force or position, for a dwell), ``decompress`` (the force ramps down at a declared
rate), ``return`` (position move). docs/cycle.md explains each and the sequencer's rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from presscontrol.errors import ConfigError
from presscontrol.params import from_mapping, param, section

PROFILES = ("sin2", "linear")
#: a position move (approach, return) after a press step starts only once the force is below this: the
#: decompress step before it must end there (to_force_n + tolerance_n at most this). The sequencer's own
#: abort decompresses to 0 N +- 500 N.
RETURN_FORCE_MAX_N = 2000.0


def _text_problems(key: str, value) -> list:
    """A name or description that would garble a terminal, a table or a CSV row: control characters (ESC
    sequences, newlines, tabs) are refused."""
    if isinstance(value, str):
        bad = next((c for c in value if ord(c) < 32 or 127 <= ord(c) < 160), None)
        if bad is not None:
            return [(key, value, f"printable text (no control character such as U+{ord(bad):04X})")]
    return []


def _ramp_s(df: float, rate: float, profile: str) -> float:
    """Duration of a force ramp over |df| at peak rate ``rate`` (the sequencer's ForceRamp)."""
    d = abs(df)
    return 0.5 * math.pi * d / rate if profile == "sin2" else d / rate


@dataclass(frozen=True)
class ApproachStep:
    """Position move (jerk-limited) to ``to_m`` with a force limit; ends at the target, or early on contact."""

    TYPE = "approach"
    name: str = param("approach", "-", "step name (results, progress display)")
    to_m: float = param(0.1, "m", "target position (above the part)", 0.0, 10.0)
    speed_mps: float = param(0.05, "m/s", "velocity limit of the move", 1e-5, 10.0)
    accel_mps2: float = param(0.5, "m/s^2", "acceleration limit of the move", 1e-3, 1000.0)
    jerk_mps3: float = param(10.0, "m/s^3", "jerk limit of the move", 1e-2, 1e6)
    force_limit_n: float = param(1e4, "N", "pressing-force limit during the move (override, not a trip)", 0.0, 1e8)
    pull_limit_n: float = param(-3e4, "N", "pulling-force limit (negative A1 p1 - A2 p2) during the move", -1e8, 0.0)
    contact_force_n: float | None = param(2000.0, "N", "contact: the force exceeds the free-motion model force by this while the speed drops below contact_speed_ratio of the reference's (null: no detection)", 1.0, 1e7)
    contact_speed_ratio: float = param(0.5, "-", "contact: measured speed below this fraction of the reference speed", 0.0, 1.0)
    contact_min_speed_ratio: float = param(0.2, "-", "contact is looked for only while the reference speed is at least this fraction of speed_mps (at the start and the end of the move a force offset or the acceleration force is no contact)", 0.01, 1.0)
    contact_confirm_s: float = param(0.003, "s", "contact: the condition must hold this long without a break (3 cycles at 1 kHz) before the approach ends", 0.0, 0.1)
    position_tolerance_m: float = param(2e-4, "m", "the move has arrived when the reference has and |x1 - to_m| is below this", 1e-7, 0.1)
    timeout_s: float = param(10.0, "s", "longest step time; then the cycle is NOK and ends safe (decompress, return)", 0.01, 1e5)

    def check(self):
        out = _text_problems("name", self.name)
        if self.contact_force_n is not None and self.contact_force_n >= self.force_limit_n:
            out.append(("contact_force_n", self.contact_force_n, f"below force_limit_n ({self.force_limit_n:g} N): "
                        "the force limit would hold the ram before contact is detected"))
        return out


@dataclass(frozen=True)
class PressStep:
    """``mode: force``: press to ``force_n`` (force ramp at ``ramp_nps``) with the speed limit ``speed_mps`` and
    the position limit ``to_m``; contact is found at ``speed_mps`` first. ``mode: position``: move to ``to_m``
    at ``speed_mps`` with ``force_n`` as the force limit."""

    TYPE = "press"
    name: str = param("press", "-", "step name")
    mode: str = param("force", "-", "force: to a force; position: to a position", choices=("force", "position"))
    force_n: float = param(5e4, "N", "force: the setpoint; position: the force limit", 0.0, 1e8)
    to_m: float = param(0.15, "m", "force: the position limit; position: the target", 0.0, 10.0)
    speed_mps: float = param(0.01, "m/s", "force: the speed limit (and contact search speed); position: the move's velocity limit", 1e-5, 1.0)
    accel_mps2: float = param(0.5, "m/s^2", "acceleration of the move / of the speed limit's ramp", 1e-3, 1000.0)
    jerk_mps3: float = param(10.0, "m/s^3", "jerk limit of the move / of the speed limit's ramp", 1e-2, 1e6)
    ramp_nps: float = param(1e5, "N/s", "force mode: peak rate of the force ramp from contact to the setpoint", 1.0, 1e9)
    profile: str = param("sin2", "-", "force ramp shape (sin2: rate-continuous, peak rate ramp_nps; linear)", choices=PROFILES)
    contact_force_n: float = param(2000.0, "N", "contact: the force rises this far above the free-motion model force with the speed below contact_speed_ratio x speed_mps", 1.0, 1e7)
    contact_speed_ratio: float = param(0.5, "-", "contact: speed drop, as a fraction of the search speed", 0.0, 1.0)
    contact_confirm_s: float = param(0.003, "s", "force mode: the contact condition must hold this long without a break (3 cycles at 1 kHz) before the force ramp starts", 0.0, 0.1)
    force_tolerance_n: float = param(250.0, "N", "force mode: the step ends once the ramp is done and |F - force_n| is below this", 1.0, 1e6)
    position_tolerance_m: float = param(2e-4, "m", "position mode: arrival tolerance", 1e-7, 0.1)
    pull_limit_n: float = param(-3e4, "N", "pulling-force limit (negative) in position mode", -1e8, 0.0)
    timeout_s: float = param(10.0, "s", "longest step time (NOK, then decompress and return)", 0.01, 1e5)

    def check(self):
        out = _text_problems("name", self.name)
        if self.mode == "force":
            if self.force_n <= self.contact_force_n:
                out.append(("force_n", self.force_n, f"above contact_force_n ({self.contact_force_n:g} N): the force "
                            "ramp starts at the contact level"))
            elif self.force_tolerance_n >= self.force_n - self.contact_force_n:
                out.append(("force_tolerance_n", self.force_tolerance_n, "below force_n - contact_force_n "
                            f"({self.force_n - self.contact_force_n:g} N): 'force reached' must mean pressing"))
            ramp = _ramp_s(self.force_n - self.contact_force_n, self.ramp_nps, self.profile)
            if ramp >= self.timeout_s:
                out.append(("ramp_nps", self.ramp_nps, f"a force ramp that ends within timeout_s ({self.timeout_s:g} s): "
                            f"at this rate it takes {ramp:.3g} s, the step could never finish"))
        elif self.force_n <= 0.0:
            out.append(("force_n", self.force_n, "a force limit above 0 N (position mode: the ram could not press)"))
        return out


@dataclass(frozen=True)
class HoldStep:
    """Hold the force (or the position) for ``dwell_s``."""

    TYPE = "hold"
    name: str = param("hold", "-", "step name")
    mode: str = param("force", "-", "force: hold force_n; position: hold the present position", choices=("force", "position"))
    force_n: float | None = param(None, "N", "force mode: the force held (null: the press step's force)", 0.0, 1e8)
    dwell_s: float = param(1.0, "s", "dwell", 0.0, 1e5)
    force_limit_n: float | None = param(None, "N", "position mode: force limit (null: the press step's force)", 0.0, 1e8)

    def check(self):
        return _text_problems("name", self.name)


@dataclass(frozen=True)
class DecompressStep:
    """Ramp the force down to ``to_force_n`` at ``rate_nps`` (force mode), before any return."""

    TYPE = "decompress"
    name: str = param("decompress", "-", "step name")
    rate_nps: float = param(2e5, "N/s", "peak rate of the force ramp down", 1.0, 1e9)
    profile: str = param("sin2", "-", "ramp shape", choices=PROFILES)
    to_force_n: float = param(0.0, "N", "force at the end of the step (not below 0: a pull in force mode lifts the ram off the part with no speed limit upwards)", 0.0, 1e8)
    tolerance_n: float = param(500.0, "N", "the step ends once the ramp is done and F is below to_force_n + this", 1.0, 1e6)
    settle_speed_mps: float = param(5e-4, "m/s", "... and the ram (springing back with the part) has come to rest within this speed, so that the hand-back to position control is bumpless", 1e-6, 1.0)
    timeout_s: float = param(5.0, "s", "longest step time (NOK; the cycle then returns only if the measured force is at most 2 kN, else it holds the position)", 0.01, 1e5)

    def check(self):
        return _text_problems("name", self.name)


@dataclass(frozen=True)
class ReturnStep:
    """Position move back (jerk-limited), with a pulling-force limit."""

    TYPE = "return"
    name: str = param("return", "-", "step name")
    to_m: float = param(0.02, "m", "target position", 0.0, 10.0)
    speed_mps: float = param(0.05, "m/s", "velocity limit", 1e-5, 10.0)
    accel_mps2: float = param(0.5, "m/s^2", "acceleration limit", 1e-3, 1000.0)
    jerk_mps3: float = param(10.0, "m/s^3", "jerk limit", 1e-2, 1e6)
    force_limit_n: float = param(1e4, "N", "pressing-force limit during the move", 0.0, 1e8)
    pull_limit_n: float = param(-3e4, "N", "pulling-force limit (negative) during the move", -1e8, 0.0)
    position_tolerance_m: float = param(5e-4, "m", "arrival tolerance", 1e-7, 0.1)
    timeout_s: float = param(10.0, "s", "longest step time", 0.01, 1e5)

    def check(self):
        return _text_problems("name", self.name)


Step = ApproachStep | PressStep | HoldStep | DecompressStep | ReturnStep
SIDES = ("left", "right", "bottom", "top", "any")


@dataclass(frozen=True)
class Window:
    """An evaluation window on the F-x plane (x: position, F: force), as press-fit monitors use them.
    ``pass``: the curve must enter through ``entry`` and leave through ``exit`` (left = smaller x, bottom =
    smaller F; ``any``: any side; ``exit: none`` = must end inside); ``block``: the curve must not touch it;
    ``threshold``: records where the force first reaches ``f_min_n`` while x is within [x_min_m, x_max_m]
    (the contact point; NOK if it never does there)."""

    name: str = param("window", "-", "name (a NOK names it)")
    kind: str = param("pass", "-", "window kind", choices=("pass", "block", "threshold"))
    x_min_m: float = param(0.0, "m", "left edge", -10.0, 10.0)
    x_max_m: float = param(0.21, "m", "right edge", -10.0, 10.0)
    f_min_n: float = param(0.0, "N", "bottom edge (threshold: the level)", -1e8, 1e8)
    f_max_n: float = param(1e5, "N", "top edge", -1e8, 1e8)
    entry: str = param("any", "-", "pass: side the curve must enter through", choices=SIDES)
    exit: str = param("any", "-", "pass: side the curve must leave through (none: it must end inside)", choices=SIDES + ("none",))

    def check(self):
        out = _text_problems("name", self.name)
        if self.x_max_m <= self.x_min_m:
            out.append(("x_max_m", self.x_max_m, f"greater than x_min_m ({self.x_min_m:g} m)"))
        if self.kind != "threshold" and self.f_max_n <= self.f_min_n:
            out.append(("f_max_n", self.f_max_n, f"greater than f_min_n ({self.f_min_n:g} N)"))
        return out


VALUE_KEYS = ("peak_force_n", "peak_position_m", "contact_position_m", "final_position_m", "hold_force_mean_n",
              "hold_force_min_n", "hold_force_max_n", "dwell_s", "cycle_time_s")


@dataclass(frozen=True)
class ValueLimit:
    """A key value of the part with its limits (a null bound is open)."""

    value: str = param("peak_force_n", "-", "which key value", choices=VALUE_KEYS)
    min: float | None = param(None, "-", "lowest allowed (the key value's unit)", -1e9, 1e9)
    max: float | None = param(None, "-", "highest allowed (the key value's unit)", -1e9, 1e9)

    def check(self):
        if self.min is not None and self.max is not None and self.max <= self.min:
            return [("max", self.max, f"greater than min ({self.min:g}): no part could pass")]
        return []


@dataclass(frozen=True)
class Envelope:
    """A tolerance band on the loading curve: at each x in [x_m[0], x_m[-1]] that the curve reaches while
    loading (press and hold steps), F must lie between the linearly interpolated bounds."""

    x_m: tuple[float, ...] = param([], "m", "positions of the band's points, increasing")
    f_min_n: tuple[float, ...] = param([], "N", "lower bound at each x_m")
    f_max_n: tuple[float, ...] = param([], "N", "upper bound at each x_m")

    def check(self):
        out = []
        n = len(self.x_m)
        if n < 2:
            out.append(("x_m", list(self.x_m), "at least two points"))
        if len(self.f_min_n) != n:
            out.append(("f_min_n", list(self.f_min_n), f"{n} values (one per x_m)"))
        if len(self.f_max_n) != n:
            out.append(("f_max_n", list(self.f_max_n), f"{n} values (one per x_m)"))
        if any(b <= a for a, b in zip(self.x_m, self.x_m[1:])):
            out.append(("x_m", list(self.x_m), "strictly increasing positions"))
        if not out and any(hi < lo for lo, hi in zip(self.f_min_n, self.f_max_n)):
            out.append(("f_max_n", list(self.f_max_n), "at least f_min_n at every point"))
        return out


@dataclass(frozen=True)
class Evaluation:
    """How a part is judged: OK only if every window, key value and the envelope pass; a NOK names the first
    failing element. The hold's force band is always checked when ``hold_tolerance_n`` is set."""

    windows: tuple[Window, ...] = param([], "-", "evaluation windows, checked in order")
    values: tuple[ValueLimit, ...] = param([], "-", "key values with limits, checked in order")
    envelope: Envelope | None = param(None, "-", "tolerance band on the loading curve (null: none)")
    hold_tolerance_n: float | None = param(None, "N", "the hold force must stay within +- this of its setpoint from hold_settle_s on (null: not checked)", 0.0, 1e8)
    hold_settle_s: float = param(0.1, "s", "the hold band is checked from this long after the hold starts", 0.0, 1e5)


@dataclass(frozen=True)
class Recipe:
    """A press cycle: named steps with their limits, the part's evaluation, and what is recorded."""

    name: str = param("", "-", "recipe name (stored with every part)")
    version: int = param(1, "-", "recipe version (stored with every part)", 0, 2**31 - 1)
    description: str = param("", "-", "one line")
    press_config: str = param("../press.yaml", "-", "the press configuration the recipe is checked against when loaded on its own (pressctl config check), relative to this file; a scenario or the daemon check it against their own")
    steps: tuple[Step, ...] = param([], "-", "the steps, in order; each item has a 'type'")
    evaluation: Evaluation = section(Evaluation, "how a part is judged ok / nok")
    curve_every_cycles: int = param(1, "cycles", "the force-displacement curve keeps one point every this many cycles", 1, 10000)
    curve_max_points: int = param(20000, "points", "capacity of the curve (preallocated, 25 bytes a point; later points are dropped and the part says so)", 10, 1_000_000)

    def check(self):
        out = _text_problems("name", self.name) + _text_problems("description", self.description)
        if not self.steps:
            out.append(("steps", [], "at least one step"))
        names = [s.name for s in self.steps]
        for i, n in enumerate(names):
            if n in names[:i]:
                out.append((f"steps[{i}].name", n, "a name not used by an earlier step"))
        out += _order_problems(self.steps)
        return out


def _order_problems(steps) -> list:
    """Steps in a dangerous order: a position move (approach, return) while the part may still be loaded (after a
    press step, before a decompress step that ends below RETURN_FORCE_MAX_N), a recipe ending loaded, a force hold
    without a press before it, a decompress step that would raise the force."""
    out = []
    press = None        # the last press step (index, step)
    loaded = None       # (index, why) while the part may be under load
    for i, s in enumerate(steps):
        k = f"steps[{i}]"
        if isinstance(s, PressStep):
            press = (i, s)
            loaded = (i, "press")
        elif isinstance(s, HoldStep):
            if s.mode == "force" and press is None:
                out.append((f"{k}.mode", s.mode, "a force hold after a press step"))
            elif s.mode == "force" and loaded is None:
                loaded = (i, "press")  # a force hold after a decompress presses the part again
        elif isinstance(s, DecompressStep):
            if press is not None and s.to_force_n >= press[1].force_n:
                out.append((f"{k}.to_force_n", s.to_force_n, f"below the press force of steps[{press[0]}] "
                            f"({press[1].force_n:g} N): a decompress step lowers the force"))
            elif press is not None:
                ramp = _ramp_s(press[1].force_n - s.to_force_n, s.rate_nps, s.profile)
                if ramp >= s.timeout_s:
                    out.append((f"{k}.rate_nps", s.rate_nps, f"a ramp down from {press[1].force_n:g} N that ends within "
                                f"timeout_s ({s.timeout_s:g} s): at this rate it takes {ramp:.3g} s, the step could never finish"))
            residual = s.to_force_n + s.tolerance_n
            loaded = (i, "decompress") if (loaded is not None and residual > RETURN_FORCE_MAX_N) else None
        elif isinstance(s, (ApproachStep, ReturnStep)):
            if loaded is not None:
                j, why = loaded
                if why == "press":
                    out.append((k, s.TYPE, f"a decompress step between the {steps[j].TYPE} and the {s.TYPE}"))
                else:
                    d = steps[j]
                    out.append((f"steps[{j}].to_force_n", d.to_force_n, f"a decompress step ending at most "
                                f"{RETURN_FORCE_MAX_N:g} N (to_force_n + tolerance_n, now {d.to_force_n + d.tolerance_n:g} N) "
                                f"before the {s.TYPE} at {k}"))
                loaded = None
    if loaded is not None:
        j, why = loaded
        if why == "press":
            out.append(("steps", f"{len(steps)} steps", f"a decompress step after the {steps[j].TYPE} at steps[{j}] "
                        "(the cycle would end with the part under load)"))
        else:
            d = steps[j]
            out.append((f"steps[{j}].to_force_n", d.to_force_n, f"a last decompress step ending at most "
                        f"{RETURN_FORCE_MAX_N:g} N (to_force_n + tolerance_n, now {d.to_force_n + d.tolerance_n:g} N)"))
    return out


def _position_order_problems(steps, refused=frozenset()) -> list:
    """Positions in a dangerous order (x grows downwards): a press step's position limit at or above the approach's
    target (the press would pull the ram back up), a return that ends deeper than the approach's target (or, without
    an approach, at or below the press step's position). A position already in ``refused`` (outside the soft
    limits) is not compared: the problem is that position, not the order."""
    out = []
    approach_to = None
    press_to = None
    for i, s in enumerate(steps):
        k = f"steps[{i}].to_m"
        if k in refused:
            continue
        if isinstance(s, ApproachStep):
            approach_to = s.to_m
        elif isinstance(s, PressStep):
            if approach_to is not None and s.to_m <= approach_to:
                out.append((k, s.to_m, f"below the approach's target ({approach_to:g} m; positions grow downwards): "
                            "the press would pull the ram back up"))
            press_to = s.to_m
        elif isinstance(s, ReturnStep) and press_to is not None:
            if approach_to is not None and s.to_m > approach_to:
                out.append((k, s.to_m, f"above the part: at most the approach's target ({approach_to:g} m)"))
            elif approach_to is None and s.to_m >= press_to:
                out.append((k, s.to_m, f"above the part: less than the press step's position ({press_to:g} m)"))
    return out


def force_capacity_n(press, relief_pa: float | None) -> float:
    """The largest pressing force the press can make: A1 x min(ps, relief) - A2 pt (N)."""
    p = press.supply_pressure_pa
    r = relief_pa if relief_pa is not None else getattr(press, "relief_pressure_pa", None)
    if r is not None:
        p = min(p, r)
    return press.area_cap_m2 * p - press.area_rod_m2 * press.tank_pressure_pa


def check_recipe_against_press(recipe: Recipe, config, relief_pa: float | None = None) -> list:
    """What the press cannot do, as (key, value, expected) problems. ``config`` is a PressConfig;
    ``relief_pa`` a relief setting known besides the press configuration's (the simulated plant's)."""
    press = config.press
    out = []
    cap = force_capacity_n(press, relief_pa)
    trip = config.safety.force_max_n
    pull = -press.area_rod_m2 * press.supply_pressure_pa
    margin = config.service.soft_limit_margin_m
    lo, hi = margin, press.stroke_m - margin
    why = f"at most {cap:.0f} N, what the press can make (A1 x min(supply, relief))"
    for i, s in enumerate(recipe.steps):
        k = f"steps[{i}]"
        for key in ("force_n", "force_limit_n"):
            f = getattr(s, key, None)
            if f is None:
                continue
            if f > cap:
                out.append((f"{k}.{key}", f, why))
            elif f >= trip:
                out.append((f"{k}.{key}", f, f"below the over-force trip safety.force_max_n ({trip:g} N)"))
        pl = getattr(s, "pull_limit_n", None)
        if pl is not None and pl < pull:
            out.append((f"{k}.pull_limit_n", pl, f"at least {pull:.0f} N, the largest pull (-A2 x supply)"))
        x = getattr(s, "to_m", None)
        if x is not None and not (lo <= x <= hi):
            out.append((f"{k}.to_m", x, f"within the soft limits [{lo:g}, {hi:g}] m"))
        if isinstance(s, DecompressStep) and s.to_force_n > cap:
            out.append((f"{k}.to_force_n", s.to_force_n, why))
    soft = {p[0] for p in out}  # a position already outside the soft limits is not also reported out of order
    out += _position_order_problems(recipe.steps, soft)
    return out


def read_recipe(path) -> Recipe:
    """Read and validate a recipe file on its own (not yet against a press); ConfigError naming the file and key."""
    from presscontrol.yamlio import read_yaml

    data = read_yaml(path)
    try:
        return from_mapping(Recipe, data)
    except ConfigError as exc:
        raise ConfigError(exc.problems, source=str(path)) from None


def load_recipe(path, config, relief_pa: float | None = None) -> Recipe:
    """Read, validate and check a recipe file against a PressConfig; every problem in one ConfigError naming the
    file and the key path. (:func:`presscontrol.config.load_recipe` also finds the recipe's own press_config.)"""
    recipe = read_recipe(path)
    problems = check_recipe_against_press(recipe, config, relief_pa)
    if problems:
        raise ConfigError(problems, source=str(path))
    return recipe


__all__ = ["Recipe", "ApproachStep", "PressStep", "HoldStep", "DecompressStep", "ReturnStep", "Window",
           "ValueLimit", "Envelope", "Evaluation", "RETURN_FORCE_MAX_N", "load_recipe", "read_recipe", "check_recipe_against_press", "force_capacity_n",
           "VALUE_KEYS"]
