"""Cost of judging a part at the recipe's limits: a curve of curve_max_points (up to 10^6 points) against 1000
windows and a 1000-point envelope (the most a recipe may declare). Prints the median of 3 runs per case.

    .venv/bin/python benchmarks/bench_evaluate.py [N_POINTS]
"""

import statistics
import sys
import time

from presscontrol.cycle.evaluate import evaluate
from presscontrol.cycle.recipe import Envelope, Evaluation, Window


def main(n=200_000):
    xs = [0.1 + 0.03 * i / n for i in range(n)]
    fs = [max(0.0, 2e7 * (x - 0.12)) for x in xs]
    loading = [True] * n
    env = Envelope(x_m=tuple(0.1 + 0.03 * i / 1000 for i in range(1000)), f_min_n=(-1.0,) * 1000, f_max_n=(1e9,) * 1000)
    wins = tuple(Window(name=f"w{i}", kind="pass", x_min_m=0.121, x_max_m=0.1235, f_min_n=1e4, f_max_n=1e5)
                 for i in range(1000))
    for name, ev in (("envelope of 1000 points", Evaluation(envelope=env)),
                     ("1000 pass windows", Evaluation(windows=wins))):
        times = []
        for _ in range(3):
            t = time.perf_counter()
            evaluate(ev, xs, fs, loading, {})
            times.append(time.perf_counter() - t)
        print(f"{name:26s} {n:>8d} curve points: median {statistics.median(times):.3f} s")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200_000)
