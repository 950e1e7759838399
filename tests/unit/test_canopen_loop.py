"""The canopen backend in the RT loop: ``pressctl run --backend canopen`` configured from the press
configuration's ``devices.canopen``, against the simulated CiA 408/404/401 nodes with the simulated press
coupled to them (presscontrol.devices.sim.PressCoupling) on python-can's virtual bus; per-node health in the
recorded columns and in pressd's status lines; a node lost at run time latches a fault naming it."""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import threading
import time
from pathlib import Path

import pytest
import yaml

from presscontrol.config import load_press_config, load_scenario
from presscontrol.devices import sim
from presscontrol.devices.backend import format_nodes, nodes_from_row, open_backend
from presscontrol.devices.network import Network
from presscontrol.errors import ConfigError
from presscontrol.sim.plant import Plant

from canopen_bench import relax_timeouts

REPO = Path(__file__).resolve().parents[2]
PRESS = REPO / "config" / "press.yaml"
SCENARIO = REPO / "config" / "scenarios" / "paper-II.yaml"
_channels = itertools.count()


def press_config(tmp_path: Path, canopen: dict | None = None, **loop) -> Path:
    """config/press.yaml with absolute frame map and devices paths, loop settings changed, and (``canopen``)
    its own CANopen configuration written next to it."""
    doc = yaml.safe_load(PRESS.read_text())
    doc["frame_map"] = str((PRESS.parent / doc["frame_map"]).resolve())
    doc["loop"].update(loop)
    if canopen is not None:
        for n in canopen["nodes"]:
            n["eds"] = str((REPO / "config" / "canopen" / n["eds"]).resolve())
        (tmp_path / "nodes.yaml").write_text(yaml.safe_dump(canopen, sort_keys=False))
        doc["devices"] = {"canopen": "nodes.yaml"}
    path = tmp_path / "press.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def canopen_data(**changes) -> dict:
    data = yaml.safe_load((REPO / "config" / "canopen" / "press-3nodes.yaml").read_text())
    data.update(changes)
    relax_timeouts(data, consumer_s=1.0)    # the test machine stalls 5-100 ms: timeouts it can keep
    return data


def args(**kw):
    base = dict(interface=None, channel=None)
    base.update(kw)
    return argparse.Namespace(**base)


# ----------------------------------------------------------------------------------- configuration
def test_the_press_configuration_names_the_nodes_and_bad_ones_are_named(tmp_path):
    cfg = load_press_config(PRESS)
    io = open_backend(cfg, PRESS, args(interface="virtual", channel="x"))
    assert io.cfg.params.interface == "virtual" and io.cfg.params.channel == "x"
    assert [n.name for n in io.cfg.nodes] == ["valve", "transducers", "io"]
    assert "co_valve_nmt" in io.extra_columns and "co_io_lost" in io.extra_columns

    with pytest.raises(ConfigError) as e:
        open_backend(dataclasses.replace(cfg, devices=dataclasses.replace(cfg.devices, canopen=None)), PRESS)
    assert "devices.canopen" in str(e.value)
    with pytest.raises(ConfigError) as e:
        open_backend(dataclasses.replace(cfg, devices=dataclasses.replace(cfg.devices, canopen="nope.yaml")), PRESS)
    assert "devices.canopen" in str(e.value) and "nope.yaml" in str(e.value)
    path = press_config(tmp_path, canopen_data(sync_period_s=0.002))
    with pytest.raises(ConfigError) as e:
        open_backend(load_press_config(path), path)
    assert "sync_period_s" in str(e.value) and "0.002" in str(e.value)


def test_status_lines_per_node_from_the_recorded_columns():
    cols = ("t_s", "co_valve_nmt", "co_valve_hb_age_s", "co_valve_emcy", "co_valve_lost",
            "co_io_nmt", "co_io_hb_age_s", "co_io_emcy", "co_io_lost")
    row = dict(zip(cols, (1.0, 5.0, 0.04, 0.0, 0.0, 5.0, 1.2, 0x8130, 1.0)))
    nodes = nodes_from_row(row.__getitem__, cols)
    assert nodes == [{"name": "valve", "nmt_state": "OPERATIONAL", "heartbeat_age_s": 0.04, "emcy_code": 0, "lost": False},
                     {"name": "io", "nmt_state": "OPERATIONAL", "heartbeat_age_s": 1.2, "emcy_code": 0x8130, "lost": True}]
    lines = format_nodes(nodes)
    assert "valve" in lines[0] and "40 ms ago" in lines[0] and "LOST" not in lines[0]
    assert "0x8130" in lines[1] and "LOST" in lines[1]
    row["co_valve_nmt"] = -1.0
    assert nodes_from_row(row.__getitem__, cols)[0]["nmt_state"] is None


# ----------------------------------------------------------------------------------- closed loop
class SimPress:
    """The three simulated nodes and the scenario's press behind them on a virtual channel, with a thread
    polling their timeouts (as ``pressctl can simulate --scenario`` runs them)."""

    def __init__(self, data: dict, scenario=SCENARIO):
        self.channel = f"canopen-loop-{next(_channels)}"
        self.net = Network()
        self.net.connect(interface="virtual", channel=self.channel)
        self.plant = Plant.from_scenario(load_scenario(scenario), dt_s=0.001)
        self.coupling = sim.PressCoupling(self.net, self.plant, 6.103515625e-4)
        self.valve = sim.SimValve(self.net, 0x20)
        self.transducers = sim.SimTransducers(self.net, 0x30)
        self.io = sim.SimIo(self.net, 0x40)
        self.io.set_inputs(0x03)
        self.coupling.attach(self.valve, self.transducers, self.io)
        self.nodes = (self.valve, self.transducers, self.io)
        for d in self.nodes:
            d.boot()
        self._stop = False
        self.thread = threading.Thread(target=self._poll, daemon=True)
        self.thread.start()

    def _poll(self):
        while not self._stop:
            for d in self.nodes:
                d.poll()
            time.sleep(0.002)

    def close(self):
        self._stop = True
        self.thread.join(2.0)
        for d in self.nodes:
            d.stop()
        self.net.disconnect()


def run_cmd(tmp_path, cfg_path, backend, *extra):
    from presscontrol.commands import run as run_mod

    out = tmp_path / f"{backend}.csv"
    ns = argparse.Namespace(config=str(cfg_path), backend=backend, scenario=str(SCENARIO), trajectory=None, controller=None,
                            duration=None, channel=None, interface=None, pacing=None, no_rt=True, clock="real",
                            out=str(out), json=True)
    for k, v in zip(extra[::2], extra[1::2]):
        setattr(ns, k, v)
    return run_mod, ns


def test_pressctl_run_backend_canopen_closes_the_loop_over_the_three_nodes(tmp_path, capsys):
    """Trajectory II's first 1.5 s over the nodes, bus pacing (lock-step with the coupled press): the same
    tracking as the in-process run of the same scenario, no fault, one plant sample per cycle."""
    data = canopen_data(interface="virtual")
    rig = SimPress(data)
    try:
        cfg_path = press_config(tmp_path, dict(data, channel=rig.channel), pacing="bus", bus_timeout_s=0.5)
        run_mod, ns = run_cmd(tmp_path, cfg_path, "canopen", "duration", 1.5)
        rc = run_mod.run(ns)
        hil = json.loads(capsys.readouterr().out)
    finally:
        rig.close()
    assert rc == 0, {k: hil[k] for k in ("faults", "error", "device_fault", "nodes", "cycles", "bus_timeouts", "first_fault_t_s")}
    assert hil["faults"] == [] and hil["device_fault"] == ""
    assert {n["name"]: n["nmt_state"] for n in hil["nodes"]} == {"valve": "OPERATIONAL", "transducers": "OPERATIONAL", "io": "OPERATIONAL"}
    run_mod, ns = run_cmd(tmp_path, press_config(tmp_path), "inprocess", "duration", 1.5, "clock", "fake")
    assert run_mod.run(ns) == 0
    ref = json.loads(capsys.readouterr().out)
    print(f"max|e| canopen {hil['max_abs_error_m'] * 1e6:.2f} um vs in-process {ref['max_abs_error_m'] * 1e6:.2f} um; "
          f"RMS {hil['rms_error_m'] * 1e6:.2f} vs {ref['rms_error_m'] * 1e6:.2f} um; bus timeouts {hil['bus_timeouts']}")
    assert hil["max_abs_error_m"] <= 1.5 * ref["max_abs_error_m"]
    assert hil["rms_error_m"] <= 1.5 * ref["rms_error_m"]


def test_a_node_lost_at_run_time_latches_a_fault_naming_it_and_leaves_the_press_safe(tmp_path, capsys):
    """The I/O node falls off the bus (a pulled connector) while the loop runs trajectory II: within its
    consumer time (wall clock) the backend latches a fault naming it, the loop latches DEVICE_FAULT, the valve
    is commanded Disabled (spool null) and the node's own reaction closed the holding valve. (On this fast
    lock-step rig the loop may see FOLLOWING_ERROR first: the holding valve closed under a moving ram.)"""
    from presscontrol.devices import profiles as P

    data = canopen_data(interface="virtual")
    rig = SimPress(data)
    lost_at = []

    def pull():                       # at 1 s of plant time (it moves with the cycles only): in closed loop
        while rig.plant.t_s < 1.0 and not done.is_set():
            time.sleep(0.005)
        if not done.is_set():
            lost_at.append(rig.plant.t_s)
            rig.io.silence()

    done = threading.Event()
    timer = threading.Thread(target=pull, daemon=True)
    try:
        cfg_path = press_config(tmp_path, dict(data, channel=rig.channel), pacing="bus", bus_timeout_s=0.5)
        run_mod, ns = run_cmd(tmp_path, cfg_path, "canopen")       # all of trajectory II: 5 s after the pull
        timer.start()
        rc = run_mod.run(ns)
        summary = json.loads(capsys.readouterr().out)
        time.sleep(0.05)
        valve_state, spool, outputs = rig.valve.state, rig.valve.spool_raw, rig.io.outputs
    finally:
        done.set()
        timer.join(2.0)
        rig.close()
    assert lost_at, "the node was never pulled (the run ended before 1 s)"
    assert summary["enable_cycle"] is not None and summary["first_fault_t_s"] > 0.5, summary   # closed loop, then the loss
    why = {k: summary.get(k) for k in ("faults", "first_fault_t_s", "device_fault", "cycles", "bus_timeouts", "overruns", "nodes")}
    assert rc == 1 and "DEVICE_FAULT" in summary["faults"], (why, lost_at)
    assert summary["device_fault"].startswith("node io (0x40) lost: no heartbeat for"), summary["device_fault"]
    nodes = {n["name"]: n for n in summary["nodes"]}
    assert nodes["io"]["lost"] and not nodes["valve"]["lost"] and not nodes["transducers"]["lost"]
    assert valve_state == P.VALVE_DISABLED and spool == 0 and outputs & 0x01 == 0
    cols = run_mod_columns(tmp_path / "canopen.csv")
    assert cols["co_io_lost"][-1] == 1.0 and cols["co_valve_lost"][-1] == 0.0 and cols["co_valve_nmt"][-1] == 5.0


def run_mod_columns(path: Path) -> dict:
    import numpy as np

    with open(path) as fh:
        header = fh.readline().strip().split(",")
    rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {c: rows[:, i] for i, c in enumerate(header)}


def test_simulate_refuses_bad_arguments_naming_them(tmp_path):
    from presscontrol.commands import can as can_cmd

    cfg = REPO / "config" / "canopen" / "press-3nodes.yaml"

    def ns(**kw):
        base = dict(config=str(cfg), interface="virtual", channel=f"canopen-args-{next(_channels)}", json=False,
                    duration="0.05", scenario=None, lose_node=None, lose_at_s=None)
        base.update(kw)
        return argparse.Namespace(**base)

    with pytest.raises(ConfigError) as e:
        can_cmd.simulate(ns(scenario=str(tmp_path / "missing.yaml")))
    assert "--scenario" in str(e.value) and "missing.yaml" in str(e.value)
    with pytest.raises(ConfigError) as e:
        can_cmd.simulate(ns(lose_node="pump"))
    assert "--lose-node" in str(e.value) and "pump" in str(e.value) and "valve" in str(e.value)
    with pytest.raises(ConfigError) as e:
        can_cmd.simulate(ns(lose_node="io", lose_at_s="soon"))
    assert "--lose-at-s" in str(e.value) and "soon" in str(e.value)
    with pytest.raises(ConfigError) as e:  # no --lose-node: the drill would lose nothing, silently
        can_cmd.simulate(ns(lose_at_s="0.01"))
    assert "--lose-at-s" in str(e.value) and "--lose-node" in str(e.value)
    with pytest.raises(ConfigError) as e:  # after the end of the run: the node would never go
        can_cmd.simulate(ns(lose_node="io", lose_at_s="5"))
    assert "--lose-at-s" in str(e.value) and "--duration" in str(e.value)


def test_pressctl_run_backend_canopen_with_a_node_missing_exits_2_naming_it(tmp_path, capsys):
    """No transducer node on the bus: set-up in ``open()`` fails before any cycle, naming the node."""
    from presscontrol.cli import main

    data = canopen_data(interface="virtual", boot_timeout_s=0.2, sdo_timeout_s=0.05)
    channel = f"canopen-missing-{next(_channels)}"
    net = Network()
    net.connect(interface="virtual", channel=channel)
    nodes = [sim.SimValve(net, 0x20), sim.SimIo(net, 0x40)]
    for d in nodes:
        d.boot()
    try:
        cfg_path = press_config(tmp_path, dict(data, channel=channel))
        rc = main(["run", "--config", str(cfg_path), "--backend", "canopen", "--trajectory", "hold", "--duration", "0.1",
                   "--no-rt", "--out", str(tmp_path / "x.csv")])
    finally:
        for d in nodes:
            d.stop()
        net.disconnect()
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "node transducers (node-id 0x30, transducer_cia404)" in err and "0x1000" in err
    assert not (tmp_path / "x.csv").exists()
