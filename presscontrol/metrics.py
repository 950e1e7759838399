"""pressd's OpenMetrics/Prometheus endpoint (``pressd --metrics LISTEN``; off by default).

The supervisor feeds :class:`PressMetrics` from what it already has: every status record of the RT child
(:meth:`PressMetrics.on_status`), every reply to an operator (:meth:`PressMetrics.on_reply`) and, every
supervisor tick, the rows of the per-cycle ring written since the last tick (:meth:`PressMetrics.tick`): the
loop-timing histograms count EVERY cycle, not a sample. Nothing here runs in the RT process; the HTTP server
is one thread of the supervisor, and a scrape only formats what is stored (under a lock).

LISTEN is ``127.0.0.1:PORT``, ``[::1]:PORT``, ``localhost:PORT`` or ``unix:/PATH`` (a UNIX stream socket,
mode 0660): only loopback or a local socket. A fleet's central Prometheus reaches it through an agent on the
press PC (``prometheus --enable-feature=agent`` with ``remote_write``, or grafana-agent / alloy), never by
opening the press PC's controller to the plant network. docs/metrics.md has the metric names, a scrape
configuration and the Grafana dashboard (``docs/grafana-presscontrol.json``).
"""

from __future__ import annotations

import ipaddress
import os
import socket
import socketserver
import threading
import time
from http.server import BaseHTTPRequestHandler

from presscontrol import __version__
from presscontrol.hydraulics import hydraulic_force_n

#: bucket upper bounds [s] of the loop-timing histograms
PERIOD_BUCKETS = (0.0005, 0.0009, 0.00095, 0.001, 0.00105, 0.0011, 0.0015, 0.002, 0.005, 0.01, 0.05)
LATENESS_BUCKETS = (0.000005, 0.00001, 0.00002, 0.00005, 0.0001, 0.0002, 0.0005, 0.001, 0.005, 0.02)
COMPUTE_BUCKETS = (0.00001, 0.00002, 0.00005, 0.0001, 0.0002, 0.0005, 0.001, 0.005)
#: ring column [us] -> (metric, buckets)
TIMING = (("period_us", "presscontrol_loop_period_seconds", PERIOD_BUCKETS),
          ("lateness_us", "presscontrol_loop_lateness_seconds", LATENESS_BUCKETS),
          ("compute_us", "presscontrol_loop_compute_seconds", COMPUTE_BUCKETS))
STATES = ("STARTING", "DISABLED", "ENABLING", "HOLDING", "MOVING", "JOGGING", "STOPPING", "FAULT", "CYCLE", "IDENTIFY")
COMMANDS = ("status", "enable", "disable", "start", "stop", "jog", "jog_end", "reset", "capture", "sim_fault", "cycle",
            "identify", "sim_param")


class ListenError(ValueError):
    pass


def parse_listen(text: str):
    """('tcp', host, port) or ('unix', path); ListenError naming the value for anything else."""
    if text.startswith("unix:"):
        path = text[5:]
        if not path.startswith("/"):
            raise ListenError(f"got {text!r}, expected unix:/ABSOLUTE/PATH")
        return ("unix", path)
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ListenError(f"got {text!r}, expected HOST:PORT (loopback) or unix:/PATH")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise ListenError(f"got {text!r}: {host!r} is not an IP address (use 127.0.0.1, [::1] or unix:/PATH)") from None
    if not ip.is_loopback:
        raise ListenError(f"got {text!r}: {host} is not a loopback address; the metrics endpoint listens on "
                          "127.0.0.1, [::1] or a UNIX socket only (a fleet scrapes through a local agent)")
    return ("tcp", host, int(port))


class _Hist:
    __slots__ = ("bounds", "counts", "sum", "n")

    def __init__(self, bounds):
        import numpy as np

        self.bounds = np.asarray(bounds, dtype=float)
        self.counts = np.zeros(len(bounds) + 1, dtype=np.int64)  # last: above the largest bound (+Inf only)
        self.sum = 0.0
        self.n = 0

    def observe_many(self, values) -> None:
        import numpy as np

        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return
        idx = np.searchsorted(self.bounds, v, side="left")  # le-buckets: value <= bound
        self.counts += np.bincount(idx, minlength=self.counts.size)
        self.sum += float(v.sum())
        self.n += int(v.size)

    def buckets(self):
        import numpy as np

        cum = np.cumsum(self.counts)
        out = [(repr(float(b)), int(c)) for b, c in zip(self.bounds, cum[:-1])]
        out.append(("+Inf", int(cum[-1])))
        return out


class PressMetrics:
    """The metric state and a prometheus_client collector over it."""

    def __init__(self, backend: str = "", stall_timeout_s: float = 0.5, areas_m2=None):
        self.lock = threading.Lock()
        self.backend = backend
        self.stall_timeout_s = float(stall_timeout_s)
        self.areas = areas_m2
        self.status: dict | None = None
        self.status_mono = -1.0
        self.prev_bits = 0
        self.faults_total: dict[str, int] = {}
        self.commands_total: dict[tuple[str, str], int] = {}
        self.hists = {col: _Hist(b) for col, _, b in TIMING}
        self.next_gen = None          # the ring generation the next tick starts from
        self.unobserved = 0           # cycles the ring lapped before a tick read them
        self.estimates: dict[str, float] = {}
        self.condition: dict | None = None  # the supervisor's condition status (presscontrol.ident.condition)
        self.server = None
        self.thread = None
        self.listen = None

    # ------------------------------------------------------------------ feeding (supervisor thread)
    def on_status(self, st: dict) -> None:
        """One RT status record (presscontrol.service.protocol.decode_status), as the supervisor gets it."""
        from presscontrol.rt.loop import fault_names

        with self.lock:
            self.status = st
            self.status_mono = time.monotonic()
            bits = int(st.get("fault_bits") or 0)
            for name in fault_names(bits & ~self.prev_bits):
                self.faults_total[name] = self.faults_total.get(name, 0) + 1
            self.prev_bits = bits

    def on_condition(self, status: dict) -> None:
        """The condition tracker's status after each of its rows (ConditionTracker.status())."""
        with self.lock:
            self.condition = status

    def on_reply(self, req, rep: dict) -> None:
        cmd = (rep.get("cmd") or (req.get("cmd") if isinstance(req, dict) else None)) or "invalid"
        if cmd not in COMMANDS:
            cmd = "invalid"
        key = (cmd, "ok" if rep.get("ok") else "refused")
        with self.lock:
            self.commands_total[key] = self.commands_total.get(key, 0) + 1

    def tick(self, ring) -> None:
        """Every cycle the ring got since the last tick into the timing histograms; newest estimates."""
        if ring is None:
            return
        view = ring.view
        count = view.count
        if self.next_gen is None or count < self.next_gen:
            self.next_gen = max(0, count - 1)  # a new ring: start at its newest row
        want = count - self.next_gen
        if want <= 0:
            return
        lo, rows = view.snapshot(last=want)
        if rows.shape[0] == 0:
            return
        with self.lock:
            if lo > self.next_gen:
                self.unobserved += lo - self.next_gen
            for col, _, _ in TIMING:
                if col in view.index:
                    self.hists[col].observe_many(rows[:, view.index[col]] * 1e-6)
            for col in ("d_hat_n", "b_hat_nspm", "x2_est_mps"):
                if col in view.index:
                    self.estimates[col] = float(rows[-1, view.index[col]])
            self.next_gen = lo + rows.shape[0]

    # ------------------------------------------------------------------ collecting (HTTP thread)
    def collect(self):
        from prometheus_client.core import (CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily,
                                            InfoMetricFamily, StateSetMetricFamily)

        from presscontrol.rt.loop import FAULT_NAMES, fault_names

        with self.lock:
            st = dict(self.status or {})
            age = time.monotonic() - self.status_mono if self.status else None
            faults_total = dict(self.faults_total)
            commands = dict(self.commands_total)
            hists = {c: (h.buckets(), h.sum) for c, h in self.hists.items()}
            unobserved = self.unobserved
            est = dict(self.estimates)
            cond = self.condition
        yield InfoMetricFamily("presscontrol", "presscontrol version and backend",
                               value={"version": __version__, "backend": self.backend})
        state = st.get("state", "STARTING")
        yield StateSetMetricFamily("presscontrol_state", "the axis state (pressd state machine)",
                                   value={s: s == state for s in STATES})
        g = GaugeMetricFamily("presscontrol_rt_alive", "1 while the RT loop's status records arrive")
        g.add_metric([], 1.0 if age is not None and age < self.stall_timeout_s else 0.0)
        yield g
        if age is not None:
            st["status_age_s"] = age
        if self.areas and st.get("p1_pa") is not None and st.get("p2_pa") is not None:
            st["force_n"] = hydraulic_force_n(st["p1_pa"], st["p2_pa"], self.areas[0], self.areas[1])
        for key, name, doc in (("cycle", "presscontrol_loop_cycles", "cycles run by the RT loop"),
                               ("overruns", "presscontrol_loop_overruns", "cycles that overran their period"),
                               ("missed_slots", "presscontrol_loop_missed_slots", "cycle slots skipped")):
            c = CounterMetricFamily(name, doc)
            c.add_metric([], float(st.get(key) or 0))
            yield c
        c = CounterMetricFamily("presscontrol_loop_cycles_unobserved", "cycles the supervisor could not read into the histograms")
        c.add_metric([], float(unobserved))
        yield c
        for col, name, _ in TIMING:
            buckets, total = hists[col]
            h = HistogramMetricFamily(name, f"every cycle's {col[:-3]} (from the per-cycle ring)", unit="")
            h.add_metric([], buckets, total)
            yield h
        c = CounterMetricFamily("presscontrol_faults", "faults latched, by name", labels=["fault"])
        for name in sorted(set(FAULT_NAMES.values()) | set(faults_total)):
            c.add_metric([name], float(faults_total.get(name, 0)))
        yield c
        g = GaugeMetricFamily("presscontrol_fault_latched", "1 while the fault is latched", labels=["fault"])
        latched = set(fault_names(int(st.get("fault_bits") or 0)))
        for name in sorted(set(FAULT_NAMES.values()) | latched):
            g.add_metric([name], 1.0 if name in latched else 0.0)
        yield g
        c = CounterMetricFamily("presscontrol_commands", "operator requests answered, by command and result",
                                labels=["command", "result"])
        for (cmd, res), n in sorted(commands.items()):
            c.add_metric([cmd, res], float(n))
        yield c
        for key, name, doc in (("x1_m", "presscontrol_position_meters", "ram position x1 (measured)"),
                               ("x1d_m", "presscontrol_reference_meters", "position reference x1d"),
                               ("u_v", "presscontrol_valve_command_volts", "valve command u"),
                               ("force_n", "presscontrol_force_newtons", "hydraulic force A1 p1 - A2 p2"),
                               ("status_age_s", "presscontrol_status_age_seconds", "age of the newest RT status record")):
            if st.get(key) is not None:
                g = GaugeMetricFamily(name, doc)
                g.add_metric([], float(st[key]))
                yield g
        g = GaugeMetricFamily("presscontrol_pressure_pascals", "chamber pressure (measured)", labels=["chamber"])
        for ch, key in (("cap", "p1_pa"), ("rod", "p2_pa")):
            if st.get(key) is not None:
                g.add_metric([ch], float(st[key]))
        yield g
        yield from _condition_metrics(cond)
        for key, name, doc in (("d_hat_n", "presscontrol_observer_disturbance_newtons", "the observer's d-hat"),
                               ("b_hat_nspm", "presscontrol_observer_damping_newton_seconds_per_meter", "the observer's b-hat"),
                               ("x2_est_mps", "presscontrol_velocity_meters_per_second", "velocity estimate")):
            if key in est and est[key] == est[key]:
                g = GaugeMetricFamily(name, doc)
                g.add_metric([], est[key])
                yield g

    # ------------------------------------------------------------------ serving
    def start(self, listen: str) -> str:
        """Serve /metrics on ``listen`` (see :func:`parse_listen`) in a daemon thread; returns the address."""
        from prometheus_client import CollectorRegistry

        spec = parse_listen(listen)
        registry = CollectorRegistry(auto_describe=False)
        registry.register(self)
        handler = _handler(registry)
        if spec[0] == "unix":
            path = spec[1]
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass
            server = _UnixHTTPServer(path, handler)
            os.chmod(path, 0o660)
            where = f"unix:{path}"
        else:
            _, host, port = spec
            cls = _TCPHTTPServer6 if ":" in host else _TCPHTTPServer
            server = cls((host, port), handler)
            where = f"http://{'[' + host + ']' if ':' in host else host}:{server.server_address[1]}/metrics"
        self.server = server
        self.listen = where
        self.thread = threading.Thread(target=server.serve_forever, name="metrics", daemon=True)
        self.thread.start()
        return where

    def stop(self) -> None:
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()
            if self.listen and self.listen.startswith("unix:"):
                try:
                    os.unlink(self.listen[5:])
                except OSError:
                    pass
            self.server = None


def _condition_metrics(cond):
    """Condition monitoring (docs/condition-monitoring.md): trends, commissioning values, the warnings (1 while
    in force; warnings, never faults) and the last row's estimates."""
    from prometheus_client.core import GaugeMetricFamily

    from presscontrol.ident.condition import WARNINGS

    active = {w["name"] for w in (cond or {}).get("warnings", ())}
    g = GaugeMetricFamily("presscontrol_condition_warning", "1 while the condition warning is in force (not a fault)",
                          labels=["warning"])
    for name in WARNINGS:
        g.add_metric([name], 1.0 if name in active else 0.0)
    yield g
    if not cond:
        return
    last = cond.get("last") or {}
    for key, unit, doc in (("leakage", "cubic_meters_per_second_pascal", "null leakage per valve edge"),
                           ("friction_n", "newtons", "lumped friction at the working speed")):
        for what, value in (("trend", (cond.get("trend") or {}).get(key)),
                            ("commissioning", (cond.get("commissioning") or {}).get(key)),
                            ("estimate", last.get(key))):
            if value is not None:
                g = GaugeMetricFamily(f"presscontrol_condition_{key.removesuffix('_n')}_{what}_{unit}",
                                      f"condition monitoring: {doc}, {what}")
                g.add_metric([], float(value))
                yield g
    for key, name, doc in (("d_hat_rest_n", "presscontrol_condition_d_hat_rest_newtons", "the observer's d-hat at rest (last interval)"),
                           ("b_hat_nspm", "presscontrol_condition_b_hat_newton_seconds_per_meter", "the observer's b-hat in steady motion (last interval)"),
                           ("u_hold_v", "presscontrol_condition_hold_command_volts", "the command that holds the ram still (last interval)")):
        if last.get(key) is not None:
            g = GaugeMetricFamily(name, doc)
            g.add_metric([], float(last[key]))
            yield g


def _handler(registry):
    from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
    from prometheus_client.openmetrics.exposition import CONTENT_TYPE_LATEST as OM_TYPE
    from prometheus_client.openmetrics.exposition import generate_latest as om_latest

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            if self.path.split("?")[0] not in ("/metrics", "/"):
                self.send_error(404, "only /metrics")
                return
            openmetrics = "application/openmetrics-text" in (self.headers.get("Accept") or "")
            body = om_latest(registry) if openmetrics else generate_latest(registry)
            self.send_response(200)
            self.send_header("Content-Type", OM_TYPE if openmetrics else CONTENT_TYPE_LATEST)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, fmt, *args):  # no per-scrape lines in the journal
            pass

        def address_string(self):
            return "local"

    return Handler


class _TCPHTTPServer(socketserver.ThreadingMixIn, socketserver.TCPServer):
    daemon_threads = True
    allow_reuse_address = True


class _TCPHTTPServer6(_TCPHTTPServer):
    address_family = socket.AF_INET6


class _UnixHTTPServer(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
    daemon_threads = True

    def get_request(self):
        conn, _ = super().get_request()
        return conn, ("local", 0)
