"""pressd's status velocity outside closed loop: after a fault the estimator is no longer stepped and its ring
column kept the last value (a ram standing still shown at 37.54 mm/s, seen on the simulated press after
FOLLOWING_ERROR); the status gives the measured position's slope then."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from presscontrol.service.supervisor import _status_extras

COLS = ("t_s", "x1_m", "enabled", "x2_est_mps")


class _View:
    def __init__(self, rows):
        self.rows = np.asarray(rows, dtype=float)
        self.index = {c: i for i, c in enumerate(COLS)}

    def newest(self, name):
        return float(self.rows[-1, self.index[name]])

    def snapshot(self, last=None):
        return 0, self.rows[-(last or len(self.rows)):].copy()


def _ring(rows):
    return SimpleNamespace(view=_View(rows), name="r", path="/r", columns=COLS, rate_hz=1000.0)


CFG = SimpleNamespace(press=SimpleNamespace(area_cap_m2=5e-3, area_rod_m2=3e-3))


def test_a_faulted_axis_at_rest_reports_zero_velocity_not_the_frozen_estimate():
    rows = [(k * 1e-3, 0.108937, 0.0, 0.03754) for k in range(50)]
    rep = {"p1_pa": 1e7, "p2_pa": 1.7e7}
    _status_extras(rep, CFG, _ring(rows))
    assert rep["x2_est_mps"] == 0.0


def test_a_disabled_axis_drifting_reports_the_drift():
    rows = [(k * 1e-3, 0.1 + 2e-3 * k * 1e-3, 0.0, 0.0) for k in range(50)]  # 2 mm/s down
    rep = {}
    _status_extras(rep, CFG, _ring(rows))
    assert abs(rep["x2_est_mps"] - 2e-3) < 1e-9


def test_in_closed_loop_the_estimate_is_reported():
    rows = [(k * 1e-3, 0.1, 1.0, 0.01) for k in range(50)]
    rep = {}
    _status_extras(rep, CFG, _ring(rows))
    assert rep["x2_est_mps"] == 0.01
