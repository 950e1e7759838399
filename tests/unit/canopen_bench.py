"""A CANopen test bench: the simulated devices and a master on one unique python-can virtual channel."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import yaml

from presscontrol.devices import setup, sim
from presscontrol.devices.network import Network
from presscontrol.devices.params import parse_canopen_config

CFG_PATH = Path(__file__).resolve().parents[2] / "config" / "canopen" / "press-3nodes.yaml"
_channels = itertools.count()


def cfg_data() -> dict:
    return yaml.safe_load(CFG_PATH.read_text())


def relax_timeouts(data: dict, master_s: float = 1.0, rpdo_ms: int = 500, consumer_s: float | None = None) -> dict:
    """The device-side timeouts a test loop (which VM stalls interrupt for 5-100 ms) can keep: the
    controller-heartbeat consumers ``master_s``, the valve's setpoint timeout 0x2011 ``rpdo_ms``, and (when
    given) the controller's consumer time of every node's heartbeat."""
    for n in data["nodes"]:
        if consumer_s is not None:
            n["heartbeat_consumer_s"] = consumer_s
        if n.get("master_heartbeat_timeout_s"):
            n["master_heartbeat_timeout_s"] = master_s
        for w in n.get("sdo_writes", []):
            if w["index"] == 0x2011:
                w["value"] = rpdo_ms
    return data


def parse(data):
    return parse_canopen_config(data, source="test.yaml", base=CFG_PATH.parent)


def node_index(data, name):
    return next(i for i, n in enumerate(data["nodes"]) if n["name"] == name)


def wait_until(cond, timeout=3.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


class Bench:
    """A master network and a device network on one unique virtual channel, with the simulated nodes."""

    def __init__(self, data=None, devices=("valve", "transducers", "io")):
        self.cfg = parse(data or cfg_data())
        self.channel = f"canopen-test-{next(_channels)}"
        self.simnet = Network()
        self.simnet.connect(interface="virtual", channel=self.channel)
        self.devices = {}
        kinds = {"valve": sim.SimValve, "transducers": sim.SimTransducers, "io": sim.SimIo}
        for name in devices:
            self.devices[name] = kinds[name](self.simnet)
            self.devices[name].boot()
        self.net = setup.open_network(self.cfg, interface="virtual", channel=self.channel)
        self.heartbeat = None

    def up(self):
        reports = setup.set_up(self.net, self.cfg)
        self.heartbeat = setup.start(self.net, self.cfg)
        assert wait_until(lambda: all(d.nmt_state == "OPERATIONAL" for d in self.devices.values()))
        return reports

    def close(self):
        if self.heartbeat is not None:
            self.heartbeat.stop()
        for d in self.devices.values():
            d.stop()
        self.net.disconnect()
        self.simnet.disconnect()
