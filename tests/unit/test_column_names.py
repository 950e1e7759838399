"""One name, one meaning (issue 8 item 6): ``x1_m``, ``p1_pa``, ``p2_pa`` are the MEASUREMENT in every per-cycle
file (``pressctl sim``, ``pressctl run``, captures); a simulator's truth is ``x1_true_m``, ``x2_true_mps``,
``p1_true_pa``, ``p2_true_pa`` everywhere; a file of an older ``pressctl sim`` (whose ``x1_m`` was the truth) is
refused by the readers, naming its column."""

from __future__ import annotations

import numpy as np
import pytest

from presscontrol.cli import main
from presscontrol.record import write_csv

TRUTH = ("x1_true_m", "x2_true_mps", "p1_true_pa", "p2_true_pa")
MEASURED = ("x1_m", "p1_pa", "p2_pa")


def test_the_simulators_truth_has_one_name_in_sim_files_rt_files_and_the_can_plant():
    from presscontrol.sim.can_device import TELEMETRY_COLUMNS
    from presscontrol.sim.inprocess import InProcessIO
    from presscontrol.sim.runner import BASE_COLUMNS

    assert set(TRUTH) <= set(BASE_COLUMNS) and set(MEASURED) <= set(BASE_COLUMNS)
    assert set(TRUTH) <= set(TELEMETRY_COLUMNS) and not set(MEASURED) & set(TELEMETRY_COLUMNS)
    assert set(InProcessIO.extra_columns) <= set(BASE_COLUMNS)   # the same names as pressctl sim's
    assert not {"x2_mps", "x1_meas_m", "p1_meas_pa", "p2_meas_pa"} & set(BASE_COLUMNS)


def _old_sim_file(path, n=2500):
    t = np.arange(n) * 1e-3
    cols = ("t_s", "x1_m", "x2_mps", "p1_pa", "p2_pa", "u_v", "x1_meas_m", "p1_meas_pa", "p2_meas_pa")
    x = 0.1 + 0.001 * np.sin(t)
    data = np.column_stack([t, x, 0 * t, 0 * t + 8e6, 0 * t + 12e6, 0 * t, x, 0 * t + 8e6, 0 * t + 12e6])
    write_csv(path, cols, data)
    return path


@pytest.mark.parametrize("argv", [
    ["plot", "{f}", "--out", "{d}/o.png"],
    ["identify", "--csv", "{f}", "--out", "{d}/ident.yaml"],
    ["sim", "--scenario", "{root}/config/scenarios/paper-II.yaml", "--valve-file", "{f}", "--out", "{d}/o.csv"],
])
def test_a_file_of_an_older_pressctl_sim_is_refused_naming_the_column(tmp_path, capsys, argv):
    from pathlib import Path

    pytest.importorskip("matplotlib") if argv[0] == "plot" else None
    root = Path(__file__).resolve().parents[2]
    f = _old_sim_file(tmp_path / "old.csv")
    rc = main([a.format(f=f, d=tmp_path, root=root) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "x1_meas_m" in err and "x1_true_m" in err, err
    assert not (tmp_path / "o.png").exists() and not (tmp_path / "o.csv").exists()


def test_the_hydraulic_force_is_a_column_of_sim_and_run_files_from_the_measured_pressures(tmp_path, capsys):
    from pathlib import Path

    from presscontrol.config import load_press_config
    from presscontrol.record import read_csv

    root = Path(__file__).resolve().parents[2]
    press = load_press_config(root / "config" / "press.yaml").press
    scn = str(root / "config" / "scenarios" / "paper-II.yaml")
    runs = {"sim": ["sim", "--scenario", scn, "--duration", "0.3", "--out", str(tmp_path / "sim.csv")],
            "run": ["run", "--config", str(root / "config" / "press.yaml"), "--backend", "inprocess", "--scenario",
                    scn, "--duration", "0.3", "--clock", "fake", "--out", str(tmp_path / "run.csv")]}
    for name, argv in runs.items():
        assert main(argv) == 0, capsys.readouterr()
        cols, data = read_csv(tmp_path / f"{name}.csv")
        assert cols.count("force_n") == 1, (name, cols)
        f, p1, p2 = (data[:, cols.index(c)] for c in ("force_n", "p1_pa", "p2_pa"))
        want = press.area_cap_m2 * p1 - press.area_rod_m2 * p2
        assert np.allclose(f, want, rtol=1e-9, atol=1e-3), name
        assert np.ptp(f) > 100.0, name   # a live signal, not a constant


def test_a_frame_map_with_the_old_holding_valve_signal_name_is_told_the_new_one():
    import yaml

    from presscontrol import frames as F
    from presscontrol.errors import ConfigError

    data = yaml.safe_load(F.DEFAULT_FRAME_MAP.read_text())
    renamed = 0
    for f in data["frames"]:
        for s in f.get("signals", []):
            if s["name"] == "holding_valve_open":
                s["name"] = "hold_open"
                renamed += 1
    assert renamed == 1
    with pytest.raises(ConfigError) as exc:
        F.parse_frame_map(data, source="old.yaml")
    msg = [e for p, v, e in exc.value.problems if v == "holding_valve_open"]
    assert msg and "'hold_open'" in msg[0] and "did you mean" in msg[0], exc.value.problems


def test_the_old_reaction_name_hold_is_refused_naming_controlled_stop(tmp_path):
    from pathlib import Path

    import yaml

    from presscontrol.config import load_press_config
    from presscontrol.errors import ConfigError

    root = Path(__file__).resolve().parents[2]
    data = yaml.safe_load((root / "config" / "press.yaml").read_text())
    data["safety"]["following_error_reaction"] = "hold"
    p = tmp_path / "press.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as exc:
        load_press_config(p)
    msg = str(exc.value)
    assert "safety.following_error_reaction" in msg and "did you mean 'controlled_stop'" in msg, msg
    data["safety"]["following_error_reaction"] = "controlled_stop"
    p.write_text(yaml.safe_dump(data))
    assert load_press_config(p).safety.following_error_reaction == "controlled_stop"


def test_each_controller_diagnostic_quantity_has_one_column():
    from presscontrol.control import registry
    from presscontrol.control.pipeline import BASE_COLUMNS

    cols = BASE_COLUMNS + registry.diagnostic_columns(exclude=BASE_COLUMNS)
    assert [c for c in cols if c.startswith("alpha2_dot")] == ["alpha2_dot_nps"]   # EDO and ARC alike


def test_the_daemons_own_fault_is_named_supervisor_lost_not_monitor_0():
    from presscontrol.rt import loop as rtloop
    from presscontrol.safety.table import FaultTable
    from presscontrol.service import rtchild

    assert rtchild.SUPERVISOR_LOST == rtloop.MONITOR_BASE
    assert rtloop.fault_names(rtchild.SUPERVISOR_LOST) == ["SUPERVISOR_LOST"]
    assert FaultTable().forcing(rtchild.SUPERVISOR_LOST) == rtchild.SUPERVISOR_LOST    # it always reacts safe
