"""Timing statistics for the cycle without allocation in the hot path.

:class:`TimingStat` keeps, for one quantity in microseconds (a stage's compute time, the wake-up lateness,
the measured period): the last value, the maximum, the minimum, the count, the sum and a fixed-bin histogram
(preallocated list of counters). Quantiles (p50/p99/p99.9) are computed from the histogram off the hot path,
with the resolution of the bins: 0.1 us up to 100 us, 10 us up to 10 ms, then one overflow bin (its values
are reported as the exact maximum).

``add`` is one Python method call with a few float operations: the only objects it creates are the
transient floats/ints of the arithmetic (nothing is kept, nothing grows).
"""

from __future__ import annotations

FINE_US = 0.1          # bin width below FINE_LIMIT_US
FINE_LIMIT_US = 100.0
COARSE_US = 10.0       # bin width from FINE_LIMIT_US to COARSE_LIMIT_US
COARSE_LIMIT_US = 10_000.0
_N_FINE = int(round(FINE_LIMIT_US / FINE_US))                               # 1000
_N_COARSE = int(round((COARSE_LIMIT_US - FINE_LIMIT_US) / COARSE_US))       # 990
N_BINS = _N_FINE + _N_COARSE + 1                                            # + overflow
_INV_FINE = 1.0 / FINE_US
_INV_COARSE = 1.0 / COARSE_US


def bin_index(v_us: float) -> int:
    if v_us < FINE_LIMIT_US:
        return int(v_us * _INV_FINE) if v_us > 0.0 else 0
    if v_us < COARSE_LIMIT_US:
        return _N_FINE + int((v_us - FINE_LIMIT_US) * _INV_COARSE)
    return N_BINS - 1


def bin_upper_us(i: int) -> float:
    """Upper edge of bin ``i`` [us] (inf for the overflow bin)."""
    if i < _N_FINE:
        return (i + 1) * FINE_US
    if i < N_BINS - 1:
        return FINE_LIMIT_US + (i - _N_FINE + 1) * COARSE_US
    return float("inf")


def bin_lower_us(i: int) -> float:
    if i < _N_FINE:
        return i * FINE_US
    if i < N_BINS - 1:
        return FINE_LIMIT_US + (i - _N_FINE) * COARSE_US
    return COARSE_LIMIT_US


class TimingStat:
    """last / max / min / count / mean and a histogram of one timing in microseconds."""

    __slots__ = ("name", "last", "max", "min", "count", "sum", "bins")

    def __init__(self, name: str):
        self.name = name
        self.bins = [0] * N_BINS
        self.reset()

    def reset(self) -> None:
        self.last = 0.0
        self.max = 0.0
        self.min = float("inf")
        self.count = 0
        self.sum = 0.0
        bins = self.bins
        for i in range(N_BINS):
            bins[i] = 0

    def add(self, v_us: float) -> None:
        """Hot path: record one value [us]."""
        self.last = v_us
        if v_us > self.max:
            self.max = v_us
        if v_us < self.min:
            self.min = v_us
        self.count += 1
        self.sum += v_us
        if v_us < FINE_LIMIT_US:
            self.bins[int(v_us * _INV_FINE) if v_us > 0.0 else 0] += 1
        elif v_us < COARSE_LIMIT_US:
            self.bins[_N_FINE + int((v_us - FINE_LIMIT_US) * _INV_COARSE)] += 1
        else:
            self.bins[N_BINS - 1] += 1

    # ---- off the hot path
    def quantile(self, q: float) -> float:
        """The q-quantile [us] (0 <= q <= 1) from the histogram: the upper edge of the bin holding it,
        never above the exact maximum (NaN when empty)."""
        if self.count == 0:
            return float("nan")
        rank = q * self.count
        acc = 0
        for i, c in enumerate(self.bins):
            if c:
                acc += c
                if acc >= rank:
                    return min(bin_upper_us(i), self.max)
        return self.max

    @property
    def mean(self) -> float:
        return self.sum / self.count if self.count else float("nan")

    def summary(self) -> dict[str, float]:
        """``p50``, ``p99``, ``p999``, ``max`` (plus ``mean``, ``min``, ``count``) [us]."""
        return {
            "p50": _r(self.quantile(0.50)),
            "p99": _r(self.quantile(0.99)),
            "p999": _r(self.quantile(0.999)),
            "max": _r(self.max if self.count else float("nan")),
            "mean": _r(self.mean),
            "min": _r(self.min if self.count else float("nan")),
            "count": self.count,
        }

    def histogram(self, edges_us=(1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)) -> list[tuple[str, int]]:
        """Counts in coarse, human-sized buckets (label, count): ``< 1``, ``1-2``, ..., ``>= 10000``."""
        out = []
        lo = 0.0
        labels = []
        for e in edges_us:
            labels.append((lo, float(e)))
            lo = float(e)
        labels.append((lo, float("inf")))
        counts = [0] * len(labels)
        for i, c in enumerate(self.bins):
            if not c:
                continue
            mid = bin_lower_us(i)
            for k, (a, b) in enumerate(labels):
                if a <= mid < b:
                    counts[k] += c
                    break
        for (a, b), c in zip(labels, counts):
            if b == float("inf"):
                label = f">= {a:g}"
            elif a == 0.0:
                label = f"< {b:g}"
            else:
                label = f"{a:g}-{b:g}"
            out.append((label, c))
        return out


def add_source(stat: str, bins: str, v: str) -> str:
    """Python source that does what ``stat.add(v)`` does, for a record stage compiled once from its column
    specification (:mod:`presscontrol.rt.loop`): ``stat``, ``bins`` and ``v`` are the names the compiled
    function binds to a TimingStat, its ``bins`` list and the value [us]. Saves a method call per value."""
    return (
        f"{stat}.last = {v}\n"
        f"if {v} > {stat}.max:\n    {stat}.max = {v}\n"
        f"if {v} < {stat}.min:\n    {stat}.min = {v}\n"
        f"{stat}.count += 1\n"
        f"{stat}.sum += {v}\n"
        f"if {v} < {FINE_LIMIT_US!r}:\n    {bins}[int({v} * {_INV_FINE!r}) if {v} > 0.0 else 0] += 1\n"
        f"elif {v} < {COARSE_LIMIT_US!r}:\n    {bins}[{_N_FINE} + int(({v} - {FINE_LIMIT_US!r}) * {_INV_COARSE!r})] += 1\n"
        f"else:\n    {bins}[{N_BINS - 1}] += 1\n"
    )


def _r(v: float) -> float:
    return round(v, 2) if v == v and v not in (float("inf"), float("-inf")) else v


__all__ = ["TimingStat", "N_BINS", "bin_index", "bin_upper_us", "add_source"]
