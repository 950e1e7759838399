"""Equal-effort tuning and robustness checks of the controllers on the simulated press.

* :mod:`~presscontrol.tuning.spread`: the declared spread of real presses (flow gain per edge, bulk modulus,
  mass, friction, valve bandwidth, null leakage, a one-sample delay) and a seeded sampler of plants over it;
  the perturbation reaches the simulated plant only, the controllers keep the nominal model.
* :mod:`~presscontrol.tuning.evaluate`: one closed-loop run as a picklable case (scenario, controller, gain
  overrides, perturbed plant, duration) and its figures; runs in parallel on at most two processes.
* :mod:`~presscontrol.tuning.space`: per tunable controller, the gains the tuner moves and their search
  ranges (log scale), inside the ranges the gain records declare.
* :mod:`~presscontrol.tuning.tuner`: the objective and the optimiser, the same for every controller.

The commands are ``pressctl tune`` and ``pressctl robustness`` (docs/tuning.md).
"""
