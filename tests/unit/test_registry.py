"""The controller registry (presscontrol/control/registry.py): a controller defined in this module and
registered by one line runs through ``pressctl sim`` and the RT loop with its diagnostics recorded as
columns; a misspelt controller name on the command line or in a configuration fails naming the field and
listing the registered names."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from presscontrol.cli import main
from presscontrol.control import make_controller, registry
from presscontrol.control.base import BASE_DIAG, NO_TERMS, Controller
from presscontrol.control.gains import ControlParams
from presscontrol.errors import ConfigError
from presscontrol.params import param
from presscontrol.record import read_csv

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "press.yaml"
PAPER_II = ROOT / "config" / "scenarios" / "paper-II.yaml"


# ------------------------------------------------------------------------ a controller of this test module
@dataclass(frozen=True)
class PdTestGains:
    kp_v_per_m: float = param(2300.0, "V/m", "proportional gain", 0.0, 1e6)
    kd_v_s_per_m: float = param(10.0, "V s/m", "gain on the velocity error", 0.0, 1e4)


class PdTestController(Controller):
    """u = kp (x1d - x1) + kd (v1d - x2): a PD law with two diagnostics of its own."""

    NAME = "test_pd"
    diag_names = ("tst_e_um", "tst_u_p_v") + BASE_DIAG
    __slots__ = ("kp", "kd")

    def __init__(self, model, gains=None, name=None, terms=NO_TERMS):
        super().__init__(model, name)
        g = PdTestGains() if gains is None else gains
        self.kp = g.kp_v_per_m
        self.kd = g.kd_v_s_per_m

    def _reset(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d):
        pass

    def _law(self, x1, x2, p1, p2, x1d, v1d, a1d, j1d, dt):
        up = self.kp * (x1d - x1)
        self.diag[0] = (x1 - x1d) * 1e6
        self.diag[1] = up
        return up + self.kd * (v1d - x2)


@pytest.fixture
def test_pd():
    registry.register("test_pd", PdTestController, PdTestGains(), "a PD law defined in tests/unit/test_registry.py")
    yield "test_pd"
    registry.unregister("test_pd")  # the shipped configuration reference must not see it


# ------------------------------------------------------------------------ through pressctl sim
def test_a_registered_controller_runs_through_pressctl_sim_with_its_diagnostics_recorded(test_pd, tmp_path, capsys):
    out = tmp_path / "sim.csv"
    rc = main(["sim", "--scenario", str(PAPER_II), "--controller", test_pd, "--duration", "1.0", "--out", str(out), "--json"])
    text = capsys.readouterr().out
    assert rc == 0, text
    s = json.loads(text)
    assert s["controller"] == test_pd and s["finite"] is True
    assert s["max_abs_error_m"] < 5e-3  # a plain PD follows trajectory II, loosely
    header, data = read_csv(out)
    for c in ("tst_e_um", "tst_u_p_v", "sat", "input_fault"):
        assert c in header, c
    col = {c: data[:, header.index(c)] for c in header}
    # the recorded columns are the law's own values: its error is the measurement minus the reference
    assert np.all(np.isfinite(col["tst_e_um"]))
    np.testing.assert_allclose(col["tst_e_um"], (col["x1_m"] - col["x1d_m"]) * 1e6, atol=1e-3)
    assert np.max(np.abs(col["tst_u_p_v"])) > 0.1  # it did act
    assert np.all(col["controller"] == registry.names().index(test_pd))
    # another controller's diagnostics are NaN in this run (same columns for every controller)
    assert np.all(np.isnan(col["d_hat_n"]))


def test_pressctl_config_controllers_lists_the_registration(test_pd, capsys):
    assert main(["config", "controllers", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert list(rows)[:7] == ["edo", "edo_paper", "arc", "arc_soft", "pid", "pid_e", "pid_ff"]
    assert rows[test_pd]["diagnostics"] == list(PdTestController.diag_names)
    assert rows[test_pd]["force_control"] is False and rows["edo"]["force_control"] is True
    assert rows["edo"]["gains_section"] == "control.edo"


# ------------------------------------------------------------------------ through the RT loop
def test_a_registered_controller_runs_through_the_rt_loop_with_its_diagnostics_recorded(test_pd):
    from presscontrol.config import load_scenario
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.rt.clock import FakeClock
    from presscontrol.rt.loop import RtLoop
    from presscontrol.sim.inprocess import InProcessIO
    from presscontrol.sim.plant import Plant

    loaded = load_scenario(PAPER_II)
    io = InProcessIO(Plant.from_scenario(loaded))
    io.open()
    pipe = make_pipeline(loaded.config, test_pd, loaded.scenario.trajectory)
    assert pipe.controller.name == test_pd and isinstance(pipe.controller, PdTestController)
    loop = RtLoop(io, pipe, loaded.config.loop, clock=FakeClock(), auto_enable=True, ring_capacity=2000)
    res = loop.run(duration_s=1.0)
    assert res["faults"] == [] and res["error"] is None
    rows, cols = loop.ring.rows(), loop.columns
    en = rows[:, cols.index("enabled")] > 0
    assert int(en.sum()) == 1000
    e_um = rows[en, cols.index("tst_e_um")]
    assert np.all(np.isfinite(e_um))
    np.testing.assert_allclose(e_um, (rows[en, cols.index("x1_m")] - rows[en, cols.index("x1d_m")]) * 1e6, atol=1e-3)
    assert np.max(np.abs(rows[en, cols.index("tst_u_p_v")])) > 0.1
    assert np.max(np.abs(e_um)) < 5e3


# ------------------------------------------------------------------------ misspelt names
def _run_cli(argv, capsys):
    rc = main(argv)
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("argv", [
    ["sim", "--scenario", str(PAPER_II), "--controller", "test_pdd", "--duration", "0.1", "--out", "{out}"],
    ["run", "--config", str(CONFIG), "--scenario", str(PAPER_II), "--controller", "test_pdd", "--clock", "fake",
     "--duration", "0.1", "--out", "{out}"],
    ["compare", "--scenario", str(PAPER_II), "--controller", "edo", "test_pdd", "--duration", "0.1"],
    ["robustness", "--controller", "test_pdd", "--plants", "1", "--duration", "0.1"],
    ["tune", "--controller", "test_pdd", "--scenario", str(PAPER_II), "--out", "{out}"],
    ["latency", "--controller", "test_pdd", "--seconds", "0.1"],
], ids=["sim", "run", "compare", "robustness", "tune", "latency"])
def test_a_misspelt_controller_on_the_command_line_names_the_option_and_lists_the_registered_names(test_pd, argv, tmp_path, capsys):
    out = tmp_path / "out.csv"
    rc, err = _run_cli([a.replace("{out}", str(out)) for a in argv], capsys)
    assert rc == 2, err
    assert "--controller" in err and "test_pdd" in err, err
    for name in ("edo", "pid_ff", test_pd):  # the registered names, the test's own included
        assert name in err, err
    assert "did you mean 'test_pd'" in err, err
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["sim", "run"])
def test_a_press_cycle_with_a_controller_without_force_control_names_the_option(test_pd, cmd, tmp_path, capsys):
    out = tmp_path / "o.csv"
    scn = str(ROOT / "config" / "scenarios" / "press-cycle.yaml")
    argv = (["sim", "--scenario", scn] if cmd == "sim" else
            ["run", "--config", str(CONFIG), "--scenario", scn, "--clock", "fake"])
    rc, err = _run_cli(argv + ["--controller", test_pd, "--duration", "0.1", "--out", str(out)], capsys)
    assert rc == 2 and "--controller" in err and "force control" in err and "pid_ff" in err, err
    assert "arc" not in err.split("force control")[1], err  # only the force-capable names
    assert not out.exists()


def _config_with(tmp_path, control: dict) -> Path:
    data = yaml.safe_load(CONFIG.read_text())
    data["control"].update(control)
    p = tmp_path / "press.yaml"
    p.write_text(yaml.safe_dump(data))
    (tmp_path / "frames").mkdir(exist_ok=True)
    return p


def test_a_misspelt_default_controller_in_a_config_names_the_key_and_lists_the_registered_names(tmp_path):
    from presscontrol.config import load_press_config

    with pytest.raises(ConfigError) as ei:
        load_press_config(_config_with(tmp_path, {"default_controller": "edo_papr"}))
    text = str(ei.value)
    assert "control.default_controller" in text and "edo_papr" in text
    for name in registry.names():
        assert repr(name) in text, text


def test_pressd_refuses_a_misspelt_controller_at_start_up_naming_the_key(tmp_path, capfd):
    """pressd runs the configured controller: a misspelt one stops it at start-up (the setup exit status,
    nothing started), naming control.default_controller and the registered names."""
    from presscontrol.service.daemon import main as pressd
    from presscontrol.service.supervisor import EXIT_SETUP

    cfg = _config_with(tmp_path, {"default_controller": "pid_f"})
    rc = pressd(["--config", str(cfg), "--backend", "inprocess", "--scenario", str(PAPER_II),
                 "--socket", str(tmp_path / "s.sock"), "--no-rt"])
    err = capfd.readouterr().err
    assert rc == EXIT_SETUP, err
    assert "control.default_controller" in err and "pid_f" in err and "'pid_ff'" in err, err
    assert not (tmp_path / "s.sock").exists()


def test_a_misspelt_gain_section_in_a_config_names_the_key_and_suggests_the_registered_one(tmp_path):
    from presscontrol.config import load_press_config

    with pytest.raises(ConfigError) as ei:
        load_press_config(_config_with(tmp_path, {"edo_papr": {"lam_ps": 60.0}}))
    text = str(ei.value)
    assert "control.edo_papr" in text and "did you mean 'edo_paper'" in text, text


def test_default_controller_follows_the_registry(test_pd, tmp_path):
    """A registered controller is a valid control.default_controller (pressd runs the configured one);
    once unregistered it is refused again."""
    from presscontrol.config import load_press_config

    path = _config_with(tmp_path, {"default_controller": test_pd})
    assert load_press_config(path).control.default_controller == test_pd
    registry.unregister(test_pd)
    with pytest.raises(ConfigError, match="control.default_controller"):
        load_press_config(path)


def test_make_controller_with_an_unknown_name_names_the_field():
    with pytest.raises(ConfigError) as ei:
        make_controller("pidff", None)
    (field, value, expected), = ei.value.problems
    assert (field, value) == ("controller", "pidff")
    assert "one of edo, edo_paper, arc, arc_soft, pid, pid_e, pid_ff" in expected and "did you mean 'pid_ff'" in expected


def test_a_controller_without_force_control_is_refused_for_press_cycles(test_pd):
    from presscontrol.control.force import FORCE_CONTROLLERS, make_force_controller
    from presscontrol.hydraulics import HydraulicModel
    from presscontrol.params import PressParams

    assert test_pd not in FORCE_CONTROLLERS and "edo" in FORCE_CONTROLLERS
    with pytest.raises(ConfigError) as ei:
        make_force_controller(test_pd, HydraulicModel(PressParams()))
    (field, value, expected), = ei.value.problems
    assert field == "controller" and value == test_pd and "force control" in expected and "pid_ff" in expected


# ------------------------------------------------------------------------ one place
def test_every_registered_controller_has_its_gain_section_and_its_diagnostics_as_columns():
    from presscontrol.config import load_press_config
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.cycle.pipeline import make_cycle_pipeline
    from presscontrol.params import TrajectoryParams

    cfg = load_press_config(CONFIG)
    fields = ControlParams.__dataclass_fields__
    pipe = make_pipeline(cfg, "edo", TrajectoryParams(kind="hold"))
    assert pipe.controller_names == registry.names()
    for spec in registry.specs():
        assert spec.name in fields and isinstance(getattr(cfg.control, spec.name), type(spec.gains))
        for d in spec.diag_names:
            assert d in pipe.columns, (spec.name, d)
    cyc = make_cycle_pipeline(cfg, "edo", None, 0.1)
    for spec in registry.specs():
        for d in spec.force_diag_names:
            assert d in cyc.columns, (spec.name, d)


def test_registration_is_checked():
    with pytest.raises(ValueError, match="already registered"):
        registry.register("edo", PdTestController)
    with pytest.raises(TypeError, match="Controller subclass"):
        registry.register("not_a_controller", dict)
    with pytest.raises(ValueError, match="lower-case identifier"):
        registry.register("Bad-Name", PdTestController)

    class NoBaseDiag(PdTestController):
        diag_names = ("tst_e_um",)

    with pytest.raises(ValueError, match="must be distinct and end with"):
        registry.register("no_base_diag", NoBaseDiag)
    assert "no_base_diag" not in registry.NAMES
    assert "not_a_controller" not in registry.NAMES


def test_a_late_registration_runs_with_its_declared_default_gains(test_pd):
    from presscontrol.hydraulics import HydraulicModel
    from presscontrol.params import PressParams

    c = make_controller(test_pd, HydraulicModel(PressParams()), ControlParams())
    assert (c.kp, c.kd) == (2300.0, 10.0) and c.name == test_pd


# ------------------------------------------------------------------------ a reference carries its controlled variable
def test_the_setpoint_carries_the_controlled_variable_and_its_limits():
    from presscontrol.control.force import MODE_FORCE, MODE_POSITION, make_force_controller
    from presscontrol.control.reference import Setpoint, Variable
    from presscontrol.hydraulics import HydraulicModel
    from presscontrol.params import PressParams

    c = make_force_controller("edo", HydraulicModel(PressParams()), ControlParams())
    sp = c.sp
    assert isinstance(sp, Setpoint) and sp.variable is Variable.POSITION and (MODE_POSITION, MODE_FORCE) == (0, 1)
    c.set_force(MODE_POSITION, fmax=2e4, fmin=-1e4)
    assert (sp.variable, sp.force_max_n, sp.force_min_n) == (Variable.POSITION, 2e4, -1e4) and (c.fmax, c.fmin) == (2e4, -1e4)
    c.set_limits(True)
    c.set_force(MODE_FORCE, 5e4, 1e5)
    assert (sp.variable, sp.force_n, sp.force_rate_nps, sp.position_limited) == (Variable.FORCE, 5e4, 1e5, True)
    assert c.fmode is Variable.FORCE and "force 50000 N" in repr(sp)
    c.set_force(MODE_POSITION)  # back to position control: no force limits, no position limit of force mode
    assert (sp.variable, sp.force_max_n, sp.position_limited) == (Variable.POSITION, float("inf"), False)


def test_the_pipeline_reads_the_controlled_variable_and_records_it():
    """A position pipeline controls position; through a press cycle the recorded ref_variable is the
    setpoint's: position in the approach and the return, force while pressing and holding."""
    from presscontrol.config import load_scenario
    from presscontrol.control.pipeline import make_pipeline
    from presscontrol.control.reference import VARIABLE_NAMES, Variable
    from presscontrol.cycle.sequencer import PHASE_NAMES
    from presscontrol.params import TrajectoryParams
    from presscontrol.sim import runner

    pos = make_pipeline(load_scenario(PAPER_II).config, "pid_ff", TrajectoryParams(kind="hold"))
    assert pos.controlled_variable is Variable.POSITION
    ld = load_scenario(ROOT / "config" / "scenarios" / "press-cycle.yaml")
    pipe = runner.make_controller(ld, "edo")
    res = runner.simulate(ld, pipe, controller="edo", duration_s=5.0)
    var = res.column("ref_variable")
    step = res.column("cycle_step")
    phase = res.column("cycle_phase")
    names = [s.name for s in pipe.seq.steps]
    approach = step == names.index("approach")
    pressing = (step == names.index("press")) & (phase == PHASE_NAMES.index("ramp"))
    holding = step == names.index("hold")
    back = step == names.index("return")
    assert approach.any() and pressing.any() and holding.any() and back.any()
    assert np.all(var[approach] == Variable.POSITION) and np.all(var[back] == Variable.POSITION)
    assert np.all(var[pressing] == Variable.FORCE) and np.all(var[holding] == Variable.FORCE)
    assert VARIABLE_NAMES == ("position", "force")
    # the recorded value is the setpoint's, not the selection's (force_sel may be a limit loop)
    assert float(pipe.setpoint.variable) == var[-1] and pipe.setpoint is pipe.controller.sp


def test_the_tuner_knows_only_registered_controllers_and_each_built_in_is_tunable_or_says_why_not():
    from presscontrol.tuning import space

    assert set(space.SPACES).isdisjoint(space.NOT_TUNABLE)
    assert set(space.SPACES) | set(space.NOT_TUNABLE) == set(registry.names())
    for name in space.SPACES:  # every knob is a key of that controller's gain record
        fields = registry.get(name).gains.__dataclass_fields__
        assert all(k.key in fields for k in space.knobs(name)), name
