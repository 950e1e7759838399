"""pressd --metrics: scraped over real HTTP (TCP loopback and a UNIX socket) while pressd runs with the
in-process press, parsed with prometheus_client's parser: loop timing histograms from every cycle, state,
commands, faults by name, the observer's estimates."""

from __future__ import annotations

import http.client
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

pytest.importorskip("prometheus_client")
from prometheus_client.parser import text_string_to_metric_families  # noqa: E402

import test_daemon as TD  # noqa: E402 - tests/sim on sys.path


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MetricsDaemon(TD.Daemon):
    def __init__(self, tmp_path, listen):
        self._listen = listen
        real = subprocess.Popen

        def popen(cmd, *a, **kw):  # the fixture's command line plus --metrics
            return real(list(cmd) + ["--metrics", listen], *a, **kw)

        subprocess.Popen = popen
        try:
            super().__init__(tmp_path)
        finally:
            subprocess.Popen = real


def families(text: str) -> dict:
    return {f.name: f for f in text_string_to_metric_families(text)}


def sample(fams, name, labels=None, suffix=""):
    for s in fams[name].samples:
        if s.name == name + suffix and all(s.labels.get(k) == v for k, v in (labels or {}).items()):
            return s.value
    raise AssertionError(f"no sample {name}{suffix} {labels} in {fams[name].samples[:5]}")


@pytest.fixture
def tcp_daemon(tmp_path):
    port = free_port()
    d = MetricsDaemon(tmp_path, f"127.0.0.1:{port}")
    d.url = f"http://127.0.0.1:{port}/metrics"
    try:
        d.wait_up()
        yield d
    finally:
        d.kill()


def scrape(url) -> str:
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200 and r.headers["Content-Type"].startswith("text/plain")
        return r.read().decode()


def test_metrics_over_http_while_pressd_runs(tcp_daemon):
    d = tcp_daemon
    TD.wait_for(lambda: d.status()["cycle"] > 300, 20, "300 cycles")
    time.sleep(0.3)
    fams = families(scrape(d.url))
    assert sample(fams, "presscontrol_state", {"presscontrol_state": "DISABLED"}) == 1.0
    assert sample(fams, "presscontrol_state", {"presscontrol_state": "FAULT"}) == 0.0
    assert sample(fams, "presscontrol_rt_alive") == 1.0
    n = sample(fams, "presscontrol_loop_period_seconds", suffix="_count")
    assert n > 100 and sample(fams, "presscontrol_loop_period_seconds", {"le": "+Inf"}, "_bucket") == n
    # a histogram's shape, not a timing claim (these VMs stall): buckets cumulative, the sum of positive periods
    buckets = [s.value for s in fams["presscontrol_loop_period_seconds"].samples if s.name.endswith("_bucket")]
    assert buckets == sorted(buckets) and sample(fams, "presscontrol_loop_period_seconds", suffix="_sum") > 0
    assert sample(fams, "presscontrol_loop_compute_seconds", suffix="_count") == n
    assert sample(fams, "presscontrol_loop_cycles", suffix="_total") > 300
    assert 0.0 < sample(fams, "presscontrol_position_meters") < 0.21
    assert sample(fams, "presscontrol_pressure_pascals", {"chamber": "cap"}) > 1e5

    assert d.request({"cmd": "enable"})["ok"]
    d.wait_state("HOLDING")
    assert not d.request({"cmd": "start", "to_m": 0.5, "speed_mps": 0.01})["ok"]
    assert d.request({"cmd": "sim_fault", "fault": "p1_wire_break", "on": True})["ok"]
    d.wait_state("FAULT")
    time.sleep(0.3)
    fams = families(scrape(d.url))
    assert sample(fams, "presscontrol_commands", {"command": "enable", "result": "ok"}, "_total") == 1
    assert sample(fams, "presscontrol_commands", {"command": "start", "result": "refused"}, "_total") == 1
    st = d.status()
    for name in st["faults"]:
        assert sample(fams, "presscontrol_faults", {"fault": name}, "_total") == 1
        assert sample(fams, "presscontrol_fault_latched", {"fault": name}) == 1
    assert sample(fams, "presscontrol_state", {"presscontrol_state": "FAULT"}) == 1.0
    assert "presscontrol_observer_disturbance_newtons" in fams and "presscontrol_observer_damping_newton_seconds_per_meter" in fams
    assert sample(fams, "presscontrol_loop_period_seconds", suffix="_count") > n


def test_metrics_on_a_unix_socket(tmp_path):
    path = str(tmp_path / "metrics.sock")
    d = MetricsDaemon(tmp_path, f"unix:{path}")
    try:
        d.wait_up()
        assert oct(os.stat(path).st_mode & 0o777) == "0o660"

        class UnixConn(http.client.HTTPConnection):
            def connect(self):
                self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                self.sock.settimeout(10)
                self.sock.connect(path)

        c = UnixConn("localhost")
        c.request("GET", "/metrics", headers={"Accept": "application/openmetrics-text; version=1.0.0"})
        r = c.getresponse()
        body = r.read().decode()
        assert r.status == 200 and r.headers["Content-Type"].startswith("application/openmetrics-text")
        assert body.rstrip().endswith("# EOF")
        from prometheus_client.openmetrics.parser import text_string_to_metric_families as om

        names = {f.name for f in om(body)}
        assert {"presscontrol_state", "presscontrol_loop_period_seconds", "presscontrol_faults"} <= names
        d.proc.send_signal(signal.SIGTERM)  # an orderly stop removes the socket
        d.proc.wait(timeout=20)
        assert not os.path.exists(path)
    finally:
        d.kill()


@pytest.mark.parametrize("listen", ["0.0.0.0:9641", "192.168.1.5:9641", "unix:rel/path", "9641", "host:x"])
def test_metrics_refuses_a_non_local_or_bad_listen(listen, tmp_path):
    p = subprocess.run([sys.executable, "-m", "presscontrol.service.daemon", "--config", str(TD.CONFIG),
                        "--backend", "inprocess", "--scenario", str(TD.SCENARIO), "--socket", str(tmp_path / "s"),
                        "--metrics", listen], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--metrics" in p.stderr and listen in p.stderr, p.stderr
