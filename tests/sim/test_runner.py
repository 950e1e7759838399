"""The offline runner: result columns and rows, the summary metrics, CSV output, open-loop replay and its
input validation, and the P stand-in."""

import json
from pathlib import Path

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.config import load_scenario
from presscontrol.errors import ConfigError
from presscontrol.record import read_csv
from presscontrol.sim import runner

SCN = Path(__file__).parents[2] / "config" / "scenarios"


@pytest.fixture(scope="module")
def paper2():
    return load_scenario(SCN / "paper-II.yaml")


@pytest.fixture(scope="module")
def p_run(paper2):
    return runner.simulate(paper2, runner.PController(paper2.scenario.trajectory), duration_s=2.0, controller="p")


def test_columns_rows_and_true_state(p_run):
    r = p_run
    assert r.columns[:len(runner.BASE_COLUMNS)] == runner.BASE_COLUMNS
    assert len(set(r.columns)) == len(r.columns)
    for c in ("x1d_m", "v1d_mps", "x2_est_mps", "e_m"):
        assert c in r.columns
    assert r.data.shape == (2000, len(r.columns))
    t = r.column("t_s")
    assert t[0] == 0.0 and np.allclose(np.diff(t), 1e-3)
    # measured minus true is the sensor error: small, and not identical (noise)
    dx = r.column("x1_m") - r.column("x1_true_m")
    assert np.abs(dx).max() < 5e-6 and np.abs(dx).max() > 0
    assert np.isfinite(r.data).all()


def test_summary_matches_the_data(p_run):
    s = p_run.summary()
    t = p_run.column("t_s")
    e = p_run.column("x1_true_m") - p_run.column("x1d_m")
    m = t >= 0.5
    assert s["max_abs_error_true_m"] == pytest.approx(np.abs(e[m]).max())
    assert s["rms_error_true_m"] == pytest.approx(np.sqrt(np.mean(e[m] ** 2)))
    assert s["peak_abs_u_v"] == pytest.approx(np.abs(p_run.column("u_v")[m]).max())
    assert s["duration_s"] == pytest.approx(2.0)
    assert s["max_abs_error_outside_steps_true_m"] == s["max_abs_error_true_m"]  # no load steps here
    for k in ("rms_du_v", "wall_s", "realtime_factor"):
        assert s[k] is not None and s[k] >= 0
    # a P controller's following error on this trajectory: about 1 mm, and it tracks (not diverging)
    assert 2e-4 < s["max_abs_error_true_m"] < 3e-3


def test_outside_steps_excludes_the_window():
    ls = load_scenario(SCN / "mismatch-II.yaml")
    r = runner.simulate(ls, runner.PController(ls.scenario.trajectory), duration_s=3.0)
    assert r.step_edges == (2.0,)
    s = r.summary()
    t = r.column("t_s")
    e = np.abs(r.column("x1_true_m") - r.column("x1d_m"))
    keep = (t >= 0.5) & ~((t >= 2.0) & (t < 2.3))
    assert s["max_abs_error_outside_steps_true_m"] == pytest.approx(e[keep].max())
    assert r.column("load_n")[t > 2.01].min() > 4000.0


def test_write_csv_round_trip(p_run, tmp_path):
    f = tmp_path / "run.csv"
    p_run.write_csv(f)
    cols, data = read_csv(f)
    assert cols == p_run.columns
    assert np.allclose(data, p_run.data, rtol=1e-9, atol=1e-12, equal_nan=True)


def test_open_loop_replays_a_recorded_run(p_run, paper2, tmp_path):
    # replaying the closed loop's own command against the same plant reproduces the recorded position
    f = tmp_path / "rec.csv"
    p_run.write_csv(f)
    r = runner.open_loop(paper2, f)
    s = r.summary()
    assert r.data.shape[0] == 2000
    assert "x1_rec_m" in r.columns
    assert s["max_abs_error_true_m"] < 2e-6  # only the rounding of the recorded file's start state and command


def test_open_loop_plain_command_file(paper2, tmp_path):
    f = tmp_path / "u.csv"
    f.write_text("t_s,u_v\n0.0,0.5\n0.1,-0.5\n0.2,0.0\n")
    r = runner.open_loop(paper2, f)
    assert r.data.shape[0] == 201
    u = r.column("u_v")
    assert u[0] == 0.5 and u[100] == -0.5 and u[150] == -0.5 and u[200] == 0.0
    assert r.summary()["max_abs_error_true_m"] is None


@pytest.mark.parametrize("text,where", [
    ("t_s,volts\n0,1\n", "u_v"),
    ("t_s,u_v\n0,1\n0.002,2\n0.001,0\n", "line 4, column t_s"),
    ("t_s,u_v\n0,1\n0.001,nan\n", "line 3, column u_v"),
    ("t_s,u_v\n0,1\n0.001,12.5\n", "line 3, column u_v"),
    ("t_s,u_v\n0,1\n0.001,abc\n", "line 3, column u_v"),
])
def test_valve_file_validation(paper2, tmp_path, text, where):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        runner.open_loop(paper2, f)
    msg = str(ei.value)
    assert where in msg and "bad.csv" in msg


def test_p_controller_interface():
    from presscontrol.params import TrajectoryParams

    c = runner.PController(TrajectoryParams(kind="hold", start_m=0.1), kp_vpm=500.0)
    c.reset(0.0, 0.1, 5e6, 6e6)
    assert c.step(0.0, 1e-3, 0.101, 5e6, 6e6) == pytest.approx(-0.5)
    assert c.values[c.columns.index("e_m")] == pytest.approx(0.001)
    assert c.step(0.001, 1e-3, float("nan"), 5e6, 6e6) == 0.0
    assert c.step(0.002, 1e-3, 1.0, 5e6, 6e6) == -10.0  # saturated


def test_pressctl_sim_writes_csv_and_json(tmp_path, capsys):
    out = tmp_path / "o.csv"
    rc = main(["sim", "--scenario", str(SCN / "paper-II.yaml"), "--controller", "p", "--duration", "1",
               "--out", str(out), "--json"])
    assert rc == 0
    s = json.loads(capsys.readouterr().out)
    for k in ("max_abs_error_true_m", "rms_error_true_m", "peak_abs_u_v", "max_abs_error_outside_steps_true_m", "rms_du_v",
              "duration_s", "wall_s", "realtime_factor"):
        assert k in s
    assert s["scenario"] == "paper-II"
    cols, data = read_csv(out)
    assert cols[:6] == ("t_s", "x1_true_m", "x2_true_mps", "p1_true_pa", "p2_true_pa", "u_v") and data.shape[0] == 1000
    rc = main(["sim", "--scenario", str(SCN / "paper-II.yaml"), "--controller", "p", "--duration", "0.8",
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "paper-II" in text and "um" in text and "peak |u|" in text


def test_pressctl_sim_default_controller_runs(tmp_path, capsys):
    rc = main(["sim", "--scenario", str(SCN / "paper-II.yaml"), "--duration", "0.3", "--out", str(tmp_path / "o.csv"), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["controller"] == runner.default_controller()


def test_pressctl_sim_open_loop(p_run, tmp_path, capsys):
    rec = tmp_path / "rec.csv"
    p_run.write_csv(rec)
    rc = main(["sim", "--scenario", str(SCN / "paper-II.yaml"), "--valve-file", str(rec), "--out", str(tmp_path / "o.csv"), "--json"])
    assert rc == 0
    assert json.loads(capsys.readouterr().out)["max_abs_error_true_m"] < 2e-6


@pytest.mark.parametrize("args,needle", [
    (["--scenario", "nonexistent.yaml"], "--scenario"),
    (["--controller", "nosuch"], "nosuch"),
    (["--duration", "-1"], "-1"),
    (["--duration", "abc"], "abc"),
])
def test_pressctl_sim_bad_cli_input_exits_2(tmp_path, capsys, args, needle):
    out = tmp_path / "o.csv"
    base = {"--scenario": str(SCN / "paper-II.yaml")}
    argv = ["sim"]
    if "--scenario" not in args:
        argv += ["--scenario", base["--scenario"]]
    argv += args + ["--out", str(out)]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own type errors
        rc = exc.code
    assert rc == 2
    assert needle in capsys.readouterr().err
    assert not out.exists()
