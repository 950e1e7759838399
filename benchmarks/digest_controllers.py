"""A SHA-256 over every output of the controllers and their estimators, to show that a speed change to the
hot paths (edo.py, estimators.py, the pipelines) left the numbers bit-identical.

    .venv/bin/python benchmarks/digest_controllers.py            # this tree
    (cd OTHER_TREE && PYTHONPATH=. python /path/to/benchmarks/digest_controllers.py)   # e.g. main

Two parts, each printed with its digest and the number of floats hashed:

1. Replay: every EDO variant (the config's edo and edo_paper; edo with the ramp-tracking disturbance
   observer; edo with the model-based velocity observer; edo without the flow estimate; the force-capable
   EDO in position mode) fed a recorded-like signal (benchmarks/bench_controllers.signals, with stalls: a few
   samples at 50 ms so the pipeline's stall policy and the flow estimate's gap run), u and every diagnostic
   of every sample hashed as IEEE doubles.
2. Closed loop: ``pressctl sim``'s runner on several scenarios (position, moves, valve gain, mismatch, the
   press cycle with force control), every recorded column of every sample hashed.

Prints digests; asserts nothing. Equal digests on two trees = identical outputs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path.cwd()))  # the tree being checked (PYTHONPATH may point elsewhere)

from presscontrol.config import load_press_config, load_scenario  # noqa: E402
from presscontrol.control import make_controller  # noqa: E402
from presscontrol.control.edo import EdoController  # noqa: E402
from presscontrol.control.pipeline import make_pipeline  # noqa: E402
from presscontrol.hydraulics import HydraulicModel  # noqa: E402
from presscontrol.params import TrajectoryParams  # noqa: E402
from presscontrol.sim import runner  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_controllers import signals  # noqa: E402

SCENARIOS = ("paper-II", "moves", "valve-gain-high", "mismatch-II", "press-cycle", "workpiece")


class Digest:
    def __init__(self):
        self.h = hashlib.sha256()
        self.n = 0

    def floats(self, vals):
        vals = [float(v) for v in vals]
        self.h.update(struct.pack(f"<{len(vals)}d", *vals))
        self.n += len(vals)

    def __str__(self):
        return f"{self.h.hexdigest()[:32]} ({self.n} floats)"


def replay(samples: int) -> Digest:
    cfg = load_press_config(ROOT / "config" / "press.yaml")
    model = HydraulicModel(cfg.press)
    rows = signals(samples)
    for k in range(500, samples, 1500):  # stalls: the stall policy and the flow estimate's gap
        r = list(rows[k])
        r[8] = 0.05
        rows[k] = tuple(r)
    cp = cfg.control
    from presscontrol.control.base import model_terms

    terms = model_terms(model, cp, 1e-3)
    variants = [("edo", make_controller("edo", model, cp)), ("edo_paper", make_controller("edo_paper", model, cp)),
                ("edo rate", EdoController(model, dataclasses.replace(cp.edo, disturbance_rate=True), terms=terms)),
                ("edo vobs", EdoController(model, dataclasses.replace(cp.edo, velocity_observer_radps=400.0), terms=terms)),
                ("edo noflow", EdoController(model, dataclasses.replace(cp.edo, flow_window_s=None), terms=terms))]
    try:
        from presscontrol.control.force import make_force_controller

        variants.append(("edo force", make_force_controller("edo", model, cp)))
    except ImportError:  # pragma: no cover
        pass
    d = Digest()
    for name, c in variants:
        one = Digest()
        c.reset(*rows[0][:8])
        for r in rows:
            u = c.update(*r)
            if r[8] > 0.01:
                c.gap()
            one.floats((u,))
            one.floats(c.diag)
        print(f"  replay {name:<12} {one}")
        d.floats((float(int(one.h.hexdigest()[:12], 16)),))
    pipe = make_pipeline(cfg, "edo", TrajectoryParams(kind="paper"))
    pipe.reset(0.0, rows[0][0], rows[0][2], rows[0][3])
    one = Digest()
    for k, r in enumerate(rows):
        one.floats((pipe.step(k * 1e-3, r[8], r[0], r[2], r[3]),))
        one.floats(pipe.values)
    print(f"  replay {'pipeline':<12} {one}")
    d.floats((float(int(one.h.hexdigest()[:12], 16)),))
    return d


def closed_loop(controllers=("edo", "edo_paper")) -> Digest:
    d = Digest()
    for scn in SCENARIOS:
        ld = load_scenario(ROOT / "config" / "scenarios" / f"{scn}.yaml")
        for name in controllers:
            pipe = runner.make_controller(ld, name)
            res = runner.simulate(ld, pipe, duration_s=min(ld.scenario.duration_s, 4.0), controller=name)
            one = Digest()
            for c in res.columns:
                one.floats(res.column(c).tolist())
            print(f"  sim {scn:<16} {name:<10} {one}")
            d.floats((float(int(one.h.hexdigest()[:12], 16)),))
    return d


def main() -> int:
    print("replay:")
    r = replay(20000)
    print("closed loop:")
    c = closed_loop()
    print(f"REPLAY {r}")
    print(f"CLOSED LOOP {c}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
