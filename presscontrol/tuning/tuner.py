"""The equal-effort tuner: one objective, one optimiser, one budget for every controller.

Objective (lower is better), for gains g of controller C:

    J(g) = mean over training scenarios s of [ ln(1 + E_s / e_ref) + ln(1 + R_s / e_ref)        tracking
                                               + ln(1 + (dU_s / du_ref)^2) ]                      valve
         + mean over K perturbed plants k of ln(1 + max(0, E_k - e_margin) / e_margin_ref)        margin
         + ln(1 + max(0, U_en - u_enable) / u_enable_ref)                                        bumpless enable
         + w_div x (number of diverged runs, training and perturbed) / (number of runs)         instability

* E = max|e| (outside the load-step windows where a scenario has steps), clipped at 1 mm; R = RMS e (the
  whole run after ``metric_start_s``), clipped at 1 mm; dU = rms of the per-cycle command change [V] (valve
  activity: chattering wears the valve and excites the structure); U_en = the largest |u| in the 50 ms after
  the controller is enabled at rest (the nominal press holding at 0.1 m, as tests/sim/test_closed_loop.py);
* e_ref = 1 um (the position sensor's resolution: nothing below it means anything), du_ref = 20 mV (issue
  7's acceptable rms du in a hold), e_margin = 50 um, e_margin_ref = 10 um, u_enable = 50 mV (what an enable
  at rest may move the valve, the test's bound), u_enable_ref = 10 mV, w_div = 10. The logarithms make the
  terms relative: halving the max or the RMS error on any training scenario is worth the same (ln 2 / n),
  whether it goes from 400 to 200 um or from 4 to 2 um, so that the scenario with the largest error does not
  decide alone (the errors of the shipped scenarios span 1 um to 1 mm). The valve term is squared (the power
  of the command's sample-to-sample change): nearly free below 10 mV, where the valve does not care, and
  rising as ln 2 per doubling above du_ref, where chattering starts (Table 2's literal sgn: 90-150 mV).
  A first version had ln(1 + dU / 10 mV) and max|e| only: it paid for 15 -> 3 mV of valve activity (far
  below anything a valve notices) with twice the RMS error, and the direction it drifted along that flat
  ridge depended on the optimiser's path, not on the press (docs/tuning.md, "Gains that follow"). A
  diverged run (max|e| > 1 mm or non-finite) costs its clipped errors plus w_div / (number of runs);
* the runs are short: each training scenario over its first ``window_s`` (default 12 s, one period of
  trajectory I), and K (default 4) plants drawn from :mod:`presscontrol.tuning.spread` with the tuner's
  seed, on the spread scenario (default paper-I) over the same window; the enable run on the spread
  scenario's nominal press. Every evaluation uses the same plants and the same sensor-noise seeds (common
  random numbers), so differences in J are differences in gains.

Optimiser: Nelder-Mead (scipy) in the unit cube of :mod:`presscontrol.tuning.space` (each gain on a log scale
between its search bounds), bounded, started at the press configuration's gains with an initial simplex of
0.15 per axis (a factor 1.5-2.3 in each gain), stopped after exactly ``budget`` evaluations of J (repeated
points are served from a cache and not counted). The result is the best point evaluated.

Held-out report: the start and the best gains on the held-out scenarios (same window) and on K other
plants (seed + 1), with the same figures. Nothing held out enters the optimisation.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

from presscontrol.tuning import space, spread
from presscontrol.tuning.evaluate import DIVERGED_M, Case, Runner

E_REF_M = 1e-6
DU_REF_V = 20e-3
E_MARGIN_M = 50e-6
E_MARGIN_REF_M = 10e-6
U_ENABLE_V = 0.05
U_ENABLE_REF_V = 0.01
W_DIV = 10.0
SIMPLEX_STEP = 0.15


class _Budget(Exception):
    pass


@dataclass
class Settings:
    controller: str
    train: tuple
    held_out: tuple = ()
    spread_scenario: str = ""
    budget: int = 40
    seed: int = 1
    window_s: float = 12.0
    plants: int = 4
    jobs: int | None = None


@dataclass
class Evaluation:
    index: int
    gains: dict
    J: float
    parts: dict
    runs: list = field(default_factory=list)


def _clip(e) -> float:
    return DIVERGED_M if e is None or not math.isfinite(e) else min(e, DIVERGED_M)


def _err(r) -> float:
    e = r.get("max_abs_error_outside_steps_true_m")
    return _clip(r.get("max_abs_error_true_m") if e is None else e)


def _rms(r) -> float:
    return _clip(r.get("rms_error_true_m"))


def _du(r) -> float:
    v = r.get("rms_du_v")
    return v if v is not None and math.isfinite(v) else 10.0


_log = math.log1p


def _kick(r) -> float:
    v = r.get("enable_kick_v")
    return v if v is not None and math.isfinite(v) else 10.0


def objective(train_runs, plant_runs, enable_runs=()) -> tuple[float, dict]:
    """J and its parts from the figures of the training, perturbed-plant and enable runs (module docstring)."""
    n = len(train_runs)
    track = sum(_log(_err(r) / E_REF_M) for r in train_runs) / n if n else 0.0
    rms = sum(_log(_rms(r) / E_REF_M) for r in train_runs) / n if n else 0.0
    valve = sum(_log((_du(r) / DU_REF_V) ** 2) for r in train_runs) / n if n else 0.0
    margin = (sum(_log(max(0.0, _err(r) - E_MARGIN_M) / E_MARGIN_REF_M) for r in plant_runs) / len(plant_runs)
              if plant_runs else 0.0)
    enable = sum(_log(max(0.0, _kick(r) - U_ENABLE_V) / U_ENABLE_REF_V) for r in enable_runs)
    runs = list(train_runs) + list(plant_runs)
    ndiv = sum(1 for r in runs if r["diverged"])
    instab = W_DIV * ndiv / len(runs) if runs else 0.0
    J = track + rms + valve + margin + enable + instab
    return J, {"tracking": track, "rms": rms, "valve": valve, "margin": margin, "enable": enable,
               "instability": instab, "diverged": ndiv}


class Tuner:
    def __init__(self, settings: Settings, base_gains, log=print):
        self.s = settings
        self.base = base_gains
        self.log = log
        self.knobs = space.knobs(settings.controller)
        self.plants = spread.sample(settings.plants, settings.seed)
        self.held_plants = spread.sample(settings.plants, settings.seed + 1)
        self.evals: list[Evaluation] = []
        self._cache: dict = {}

    # ---------------------------------------------------------------------------------------- runs
    def cases(self, gains: dict, scenarios, plants, tag: str, enable: bool = True):
        g = tuple(sorted(gains.items()))
        c = self.s.controller
        out = [Case(p, c, g, None, self.s.window_s, f"{tag}:scenario") for p in scenarios]
        out += [Case(self.s.spread_scenario, c, g, ps, self.s.window_s, f"{tag}:plant{i}") for i, ps in enumerate(plants)]
        if enable:
            out.append(Case(self.s.spread_scenario, c, g, None, None, f"{tag}:enable", kind="enable"))
        return out

    def measure(self, runner, gains: dict, scenarios, plants, tag: str, enable: bool = True):
        """The runs of ``gains``: (training scenarios, perturbed plants, enable checks)."""
        res = runner.map(self.cases(gains, scenarios, plants, tag, enable))
        n, k = len(scenarios), len(scenarios) + len(plants)
        return res[:n], res[n:k], res[k:]

    # ---------------------------------------------------------------------------------------- search
    def run(self):
        from scipy.optimize import minimize

        s = self.s
        z0 = space.encode(s.controller, self.base)
        n = len(z0)
        simplex = [list(z0)]
        for i in range(n):
            z = list(z0)
            z[i] = z[i] + SIMPLEX_STEP if z[i] + SIMPLEX_STEP <= 1.0 else z[i] - SIMPLEX_STEP
            simplex.append(z)
        t0 = time.perf_counter()
        with Runner(s.jobs) as runner:
            def f(z):
                gains = space.decode(s.controller, z)
                key = tuple(sorted(gains.items()))
                if key in self._cache:
                    return self._cache[key]
                if len(self.evals) >= s.budget:
                    raise _Budget
                tr, pl, en = self.measure(runner, gains, s.train, self.plants, "train")
                J, parts = objective(tr, pl, en)
                ev = Evaluation(len(self.evals) + 1, gains, J, parts, tr + pl + en)
                self.evals.append(ev)
                self._cache[key] = J
                self._log_eval(ev, time.perf_counter() - t0)
                return J

            try:
                minimize(f, z0, method="Nelder-Mead", bounds=[(0.0, 1.0)] * n,
                         options={"initial_simplex": simplex, "maxfev": 10 * s.budget + 10, "xatol": 1e-3,
                                  "fatol": 1e-4})
            except _Budget:
                pass
            start, best = self.evals[0], min(self.evals, key=lambda e: e.J)
            held = {}
            if s.held_out or self.held_plants:
                for label, ev in (("start", start), ("tuned", best)):
                    tr, pl, _ = self.measure(runner, ev.gains, s.held_out, self.held_plants, "held-out", enable=False)
                    J, parts = objective(tr, pl)
                    held[label] = {"J": J, "parts": parts, "runs": tr + pl}
        return start, best, held

    def _log_eval(self, ev: Evaluation, elapsed: float) -> None:
        p = ev.parts
        figs = " ".join(f"{r['scenario']} {_err(r) * 1e6:.1f}/{_rms(r) * 1e6:.2f}um/{_du(r) * 1e3:.1f}mV"
                        for r in ev.runs if r["tag"].endswith(":scenario"))
        pl = [r for r in ev.runs if ":plant" in r["tag"]]
        worst = max((_err(r) for r in pl), default=0.0)
        kick = max((_kick(r) for r in ev.runs if r["tag"].endswith(":enable")), default=0.0)
        gains = " ".join(f"{k}={v:.4g}" for k, v in ev.gains.items())
        self.log(f"eval {ev.index:3d}/{self.s.budget}  J {ev.J:8.3f} (max {p['tracking']:.2f} rms {p['rms']:.2f} "
                 f"valve {p['valve']:.2f} margin {p['margin']:.2f} enable {p['enable']:.2f} instab {p['instability']:.2f})"
                 f"  {figs}  plants worst {worst * 1e6:.1f}um div {p['diverged']}  enable {kick * 1e3:.0f}mV"
                 f"  [{gains}]  {elapsed:.0f}s")


def describe_settings(s: Settings) -> dict:
    d = dataclasses.asdict(s)
    d.update({"e_ref_m": E_REF_M, "du_ref_v": DU_REF_V, "e_margin_m": E_MARGIN_M, "e_margin_ref_m": E_MARGIN_REF_M,
              "u_enable_v": U_ENABLE_V, "u_enable_ref_v": U_ENABLE_REF_V, "w_div": W_DIV,
              "simplex_step": SIMPLEX_STEP, "optimiser": "scipy Nelder-Mead, bounded unit cube, log-scaled gains",
              "space": [dataclasses.asdict(k) for k in space.knobs(s.controller)]})
    return d
