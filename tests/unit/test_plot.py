"""pressctl plot: the figure's panels carry units, the force is A1 p1 - A2 p2, faults are shaded and named;
compare's plots keep the chattering paper-gain EDO from hiding the other controllers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from presscontrol.commands import plot as PL
from presscontrol.record import write_csv
from presscontrol.rt.loop import FAULT_NAMES

pytest.importorskip("matplotlib")

A1, A2 = 5.0265e-3, 3.0361e-3
BIT = sorted(FAULT_NAMES)[0]


def capture_like(n=3000):
    t = np.arange(n) * 1e-3
    x1d = 0.1 + 0.01 * np.sin(t)
    x1 = x1d + 20e-6 * np.sin(40 * t)
    p1 = np.full(n, 8e6)
    p2 = np.full(n, 15e6)
    u = 0.5 * np.sin(3 * t)
    fb = np.zeros(n)
    fb[2000:2400] = BIT
    cols = ("t_s", "x1_m", "p1_pa", "p2_pa", "u_v", "x1d_m", "e_m", "fault_bits")
    return cols, np.column_stack([t, x1, p1, p2, u, x1d, x1 - x1d, fb])


def test_figure_has_the_panels_with_units_force_and_shaded_faults():
    cols, data = capture_like()
    fig = PL.make_figure(cols, data, areas=(A1, A2), title="x")
    axes = fig.axes
    labels = [a.get_ylabel() for a in axes]
    assert labels == ["position [mm]", "position error x1 - x1d [um]", "force [kN]", "pressure [bar]",
                      "valve command [V]"]
    assert axes[-1].get_xlabel() == "t [s]"
    pos = axes[0].get_lines()
    assert np.allclose(pos[0].get_ydata(), data[:, 1] * 1e3)                       # mm
    assert np.allclose(axes[1].get_lines()[0].get_ydata(), data[:, 6] * 1e6)        # um
    force = axes[2].get_lines()[0].get_ydata()
    assert np.allclose(force, (A1 * 8e6 - A2 * 15e6) * 1e-3)                         # kN
    bars = [ln.get_ydata()[0] for ln in axes[3].get_lines()]
    assert bars == pytest.approx([80.0, 150.0])                                      # bar
    for ax in axes:  # the fault span shaded on every panel, from the latch to the clear
        (span,) = ax.patches
        x0, x1 = span.get_x(), span.get_x() + span.get_width()
        assert x0 == pytest.approx(2.0) and x1 == pytest.approx(2.4)
    legend = " ".join(t.get_text() for t in axes[0].get_legend().get_texts())
    assert FAULT_NAMES[BIT] in legend


def test_signals_group_by_unit_and_derive_force():
    cols, data = capture_like()
    fig = PL.make_figure(cols, data, signals=["x1_m", "x1d_m", "u_v", "force_n"], areas=(A1, A2))
    assert [a.get_ylabel() for a in fig.axes] == ["x1_m, x1d_m [mm]", "u_v [V]", "force_n [kN]"]
    assert len(fig.axes[0].get_lines()) == 2


def test_cli_writes_a_png_and_names_bad_input(tmp_path, capsys):
    from presscontrol.cli import main

    cols, data = capture_like()
    f = tmp_path / "capture-x.csv"
    write_csv(f, cols, data)
    assert main(["plot", str(f)]) == 0
    png = tmp_path / "capture-x.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20000
    assert main(["plot", str(f), "--signals", "x1_m", "nosuch_v"]) == 2
    assert "'nosuch_v'" in capsys.readouterr().err
    assert main(["plot", str(f), "--from", "10", "--to", "11"]) == 2
    assert "--from/--to" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,x\n")
    assert main(["plot", str(bad)]) == 2
    assert main(["plot", str(f), "--out", str(tmp_path / "nodir" / "x.png")]) == 2


def test_compare_plots_keep_edo_paper_from_hiding_the_others(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from presscontrol.commands import compare as CMP

    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    t = np.arange(0, 2, 0.005)
    runs = []
    for name, amp in (("edo", 0.5), ("arc", 0.6), ("edo_paper", 9.0)):
        d = {"t_s": t, "x1_true_m": t * 0, "x1d_m": t * 0, "e_true_m": amp * 1e-6 * np.sin(50 * t),
             "u_v": amp * np.sign(np.sin(300 * t)), "p1_true_pa": t * 0 + 8e6, "p2_true_pa": t * 0 + 15e6,
             "b_hat_nspm": t * 0 + 1e3, "d_hat_n": t * 0, "step_edges": (), "metric_start_s": 0.5}
        runs.append(({"scenario": "s", "controller": name}, d))
    CMP.write_plots(Path(tmp_path), runs)
    by_title = {f.axes[0].get_title(): f for f in figs}
    cmd = next(f for k, f in by_title.items() if "valve command" in k)
    assert len(cmd.axes) == 2                                   # the paper's gains on an axis of their own
    top, bottom = ([ln.get_label() for ln in a.get_lines()] for a in cmd.axes)
    assert top == ["edo", "arc"] and bottom == ["edo_paper"]
    err = next(f for k, f in by_title.items() if "tracking error" in k)
    lines = {ln.get_label(): ln for ln in err.axes[0].get_lines()}
    paper = lines["edo_paper"]
    assert all(paper.get_zorder() < lines[n].get_zorder() and paper.get_linewidth() < lines[n].get_linewidth()
               for n in ("edo", "arc"))
