"""The supervisor process of pressd: operator socket, structured log, event log, sd_notify, the RT child.

One thread, one ``selectors`` loop (the supervisor is not real-time; it only must never make the RT child
wait: it reads the child's records as they come, and the child never blocks on it).

* Operator socket: a UNIX stream socket, mode ``socket_mode`` (0660), JSON lines
  (:mod:`presscontrol.service.protocol`). Each request is validated here (unknown command, missing/extra
  field, wrong type, out-of-range value -> ``{"ok": false, "error": ...}`` naming the field and value, and
  nothing reaches the loop); a valid one goes to the RT child, whose ACK decides the reply. Who asked
  (SO_PEERCRED pid/uid/gid) is logged with every command.
* Jog deadman: a client that disconnects with a continuous jog running gets a ``jog_end`` sent for it (the
  lease in the RT child would stop it anyway).
* sd_notify: READY=1 once the RT child has reported ``ready_after_cycles`` cycles; WATCHDOG=1 every half
  ``WATCHDOG_USEC`` ONLY while the child's status records keep arriving (none for ``stall_timeout_s`` = a
  stalled loop: the pings stop and systemd restarts the service); STATUS=<state> on every change;
  STOPPING=1 on SIGTERM/SIGINT.
* Per-cycle captures (:mod:`presscontrol.service.capture`): the RT child's ring in shared memory, mapped
  read-only; a CSV around every latched fault and on request (``capture``), written by one worker thread.
* The RT child exiting by itself is logged and ends the supervisor with a non-zero status: it is never
  restarted here (systemd's Restart= brings the whole service back, disabled).
"""

from __future__ import annotations

import errno
import grp
import json
import os
import queue
import selectors
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

from pathlib import Path

import structlog

from presscontrol.journal import JournalLoggerFactory
from presscontrol.rt.loop import fault_names
from presscontrol.service import capture as CAP
from presscontrol.service import protocol as P
from presscontrol.service.eventlog import EventLog
from presscontrol.service.sdnotify import Notifier, watchdog_interval_s

EXIT_OK, EXIT_CHILD_DIED, EXIT_SETUP = 0, 1, 2


def make_logger():
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.JSONRenderer(),
        ],
        logger_factory=JournalLoggerFactory(file=sys.stderr),  # native journal fields + PRIORITY under systemd
        cache_logger_on_first_use=True,
    )
    return structlog.get_logger("pressd")


def _status_extras(rep: dict, cfg, ring) -> None:
    """What operators read besides the RT status record: the hydraulic force A1 p1 - A2 p2 [N], the
    velocity estimate of the newest cycle [m/s] and the per-cycle ring (name, columns, rate) that
    ``pressctl watch`` maps read-only."""
    p1, p2 = rep.get("p1_pa"), rep.get("p2_pa")
    rep["force_n"] = None if p1 is None or p2 is None else cfg.press.area_cap_m2 * p1 - cfg.press.area_rod_m2 * p2
    rep["x2_mps"] = None
    if ring is not None:
        if "x2_est_mps" in ring.view.index:
            v = ring.view.newest("x2_est_mps")
            rep["x2_mps"] = v if v == v else None
        rep["ring"] = {"name": ring.name, "path": ring.path, "columns": list(ring.columns), "rate_hz": ring.rate_hz,
                       "areas_m2": [cfg.press.area_cap_m2, cfg.press.area_rod_m2]}


class Client:
    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.buf = b""
        self.out = b""
        self.jogging = False
        self.jog_renewals = 0  # accepted lease renewals not logged one by one
        try:
            cred = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
            self.pid, self.uid, self.gid = struct.unpack("3i", cred)
        except OSError:
            self.pid = self.uid = self.gid = -1

    @property
    def peer(self) -> dict:
        return {"peer_pid": self.pid, "peer_uid": self.uid, "peer_gid": self.gid}


class Supervisor:
    def __init__(self, args, cfg, sp, limits, log=None):
        self.args = args
        self.cfg = cfg
        self.sp = sp
        self.lim = limits
        self.log = log or make_logger()
        self.events = EventLog(args.record_dir)
        self.notifier = Notifier()
        self.wd_interval = watchdog_interval_s()
        self.sel = selectors.DefaultSelector()
        self.status: dict | None = None
        self.status_mono = -1.0
        self.statuses = 0
        self.ready = False
        self.stopping = False
        self.exit_code = EXIT_OK
        self.pending: dict[int, tuple] = {}
        self.next_id = 1
        self.clients: dict[int, Client] = {}
        self.last_state = None
        self.last_faults = 0
        self.last_wd = 0.0
        self.wd_sent = 0
        self.stalled = False
        self.child = None
        self.link = None
        self.listener = None
        self.bye = None
        self.rt_report = None
        self._sig = False
        self.ring: CAP.RingReader | None = None
        self.fault_captures: list[dict] = []   # latched faults waiting for their post-trigger rows
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = None
        self._wake_r = self._wake_w = None
        self.metrics = None  # presscontrol.metrics.PressMetrics with --metrics

    # ------------------------------------------------------------------ set-up
    def start(self) -> None:
        removed = CAP.sweep_stale()
        if removed:
            self.log.warning("capture_stale_rings_removed", names=removed)
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        cmd = [sys.executable, "-m", "presscontrol.service.rtchild", "--fd", str(child.fileno()),
               "--config", str(self.args.config), "--backend", self.args.backend]
        if self.args.scenario:
            cmd += ["--scenario", str(self.args.scenario)]
        if self.args.no_rt:
            cmd.append("--no-rt")
        self.child = subprocess.Popen(cmd, pass_fds=(child.fileno(),), close_fds=True)
        child.close()
        parent.setblocking(False)
        self.link = parent
        self.sel.register(parent, selectors.EVENT_READ, ("link", None))
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.sel.register(self._wake_r, selectors.EVENT_READ, ("wake", None))
        self._worker = threading.Thread(target=self._capture_worker, name="capture", daemon=True)
        self._worker.start()
        self._listen()
        self._start_metrics()
        self.events.write("start", pid=os.getpid(), rt_pid=self.child.pid, backend=self.args.backend,
                          config=str(self.args.config), socket=str(self.args.socket))
        self.log.info("started", rt_pid=self.child.pid, socket=str(self.args.socket), backend=self.args.backend,
                      notify=self.notifier.address, watchdog_interval_s=self.wd_interval)

    def _start_metrics(self) -> None:
        listen = getattr(self.args, "metrics", None)
        if not listen:
            return
        from presscontrol.metrics import PressMetrics

        self.metrics = PressMetrics(backend=self.args.backend, stall_timeout_s=self.sp.stall_timeout_s,
                                    areas_m2=(self.cfg.press.area_cap_m2, self.cfg.press.area_rod_m2))
        self.log.info("metrics", listen=self.metrics.start(listen))

    def _listen(self) -> None:
        path = str(self.args.socket)
        d = os.path.dirname(path)
        if d:
            os.makedirs(d, exist_ok=True)
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        old = os.umask(0o177)
        try:
            ls.bind(path)
        finally:
            os.umask(old)
        os.chmod(path, int(self.sp.socket_mode))
        if self.sp.socket_group:
            os.chown(path, -1, grp.getgrnam(self.sp.socket_group).gr_gid)
        ls.listen(16)
        ls.setblocking(False)
        self.listener = ls
        self.sel.register(ls, selectors.EVENT_READ, ("listen", None))

    # ------------------------------------------------------------------ main loop
    def _on_signal(self, signum, frame):  # noqa: ARG002
        self._sig = True

    def run(self) -> int:
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        self.start()
        try:
            while True:
                if self._sig and not self.stopping:
                    self._begin_stop("signal")
                timeout = 0.05
                for key, mask in self.sel.select(timeout):
                    kind, obj = key.data
                    if kind == "link":
                        self._on_link()
                    elif kind == "listen":
                        self._accept()
                    elif kind == "client":
                        self._on_client(obj, mask)
                    elif kind == "wake":
                        self._on_capture_done()
                    if self.link is None:
                        break
                if self.link is None:
                    break
                self._tick()
        finally:
            self._shutdown()
        return self.exit_code

    def _tick(self) -> None:
        now = time.monotonic()
        # commands the RT child did not answer in time
        for rid, (cl, cmd, deadline, _req) in list(self.pending.items()):
            if now > deadline:
                del self.pending[rid]
                self._reply(cl, {"ok": False, "cmd": cmd, "error": "the RT loop did not answer in time (stalled?)"}, _req)
        alive = self.status_mono > 0 and now - self.status_mono < self.sp.stall_timeout_s
        if self.status_mono > 0 and not alive and not self.stalled:
            self.stalled = True
            self.log.error("rt_stalled", no_status_for_s=round(now - self.status_mono, 3))
            self.events.write("rt_stalled", no_status_for_s=round(now - self.status_mono, 3))
            self.notifier.notify("STATUS=RT loop stalled: no status for %.2f s" % (now - self.status_mono))
        elif alive and self.stalled:
            self.stalled = False
            self.log.warning("rt_resumed")
            self.events.write("rt_resumed")
        if self.fault_captures:
            self._due_fault_captures(now)
        if self.metrics is not None:
            self.metrics.tick(self.ring)
        if self.wd_interval and alive and self.ready and not self.stopping and now - self.last_wd >= self.wd_interval:
            self.last_wd = now
            if self.notifier.notify("WATCHDOG=1"):
                self.wd_sent += 1

    # ------------------------------------------------------------------ the RT link
    def _on_link(self) -> None:
        buf = bytearray(65536)
        while self.link is not None:
            try:
                n = self.link.recv_into(buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                n = 0
            if n == 0:
                self._child_gone()
                return
            kind = buf[0]
            if kind == P.M_STATUS and n == P.STATUS.size:
                self._on_status(P.decode_status(buf))
            elif kind == P.M_ACK and n == P.ACK.size:
                _, rid, code, extra = P.ACK.unpack_from(buf)
                self._on_ack(rid, code, extra)
            elif kind == P.M_HELLO:
                try:
                    self.rt_report = json.loads(bytes(buf[1:n]))
                except ValueError:
                    self.rt_report = None
                ring = (self.rt_report or {}).pop("ring", None)
                self.log.info("rt_setup", **(self.rt_report or {}))
                self.events.write("rt_setup", **(self.rt_report or {}))
                self._attach_ring(ring, (self.rt_report or {}).get("rate_hz"))
            elif kind == P.M_BYE:
                try:
                    self.bye = json.loads(bytes(buf[1:n]))
                except ValueError:
                    self.bye = {"raw": bytes(buf[1:n]).decode(errors="replace")}

    def _on_status(self, st: dict) -> None:
        self.status = st
        self.status_mono = time.monotonic()
        self.statuses += 1
        if self.metrics is not None:
            self.metrics.on_status(st)
        if not self.ready and st["cycle"] >= self.sp.ready_after_cycles:
            self.ready = True
            self.notifier.notify("READY=1", f"STATUS={st['state']}", f"MAINPID={os.getpid()}")
            self.log.info("ready", cycle=st["cycle"], state=st["state"])
            self.events.write("ready", cycle=st["cycle"], state=st["state"])
        if st["fault_bits"] != self.last_faults:
            new = st["fault_bits"] & ~self.last_faults
            if new:
                names = fault_names(new)
                self.log.error("fault_latched", faults=names, fault_bits=st["fault_bits"], t_s=st["first_fault_t_s"],
                               x1_m=st["x1_m"], p1_pa=st["p1_pa"], p2_pa=st["p2_pa"])
                self.events.write("fault_latched", faults=names, all_faults=fault_names(st["fault_bits"]),
                                  loop_t_s=st["t_s"], first_fault_t_s=st["first_fault_t_s"], x1_m=st["x1_m"],
                                  p1_pa=st["p1_pa"], p2_pa=st["p2_pa"])
                self._schedule_fault_capture(new, names, st)
            else:
                self.events.write("faults_cleared", remaining=fault_names(st["fault_bits"]))
            self.last_faults = st["fault_bits"]
        if st["state"] != self.last_state:
            self.log.info("state", state=st["state"], previous=self.last_state, x1_m=st["x1_m"])
            self.events.write("state", state=st["state"], previous=self.last_state, x1_m=st["x1_m"], loop_t_s=st["t_s"])
            if self.ready:
                self.notifier.notify(f"STATUS={st['state']}" + (" faults=" + ",".join(fault_names(st["fault_bits"])) if st["fault_bits"] else ""))
            self.last_state = st["state"]

    def _on_ack(self, rid: int, code: int, extra: int) -> None:
        item = self.pending.pop(rid, None)
        if item is None:
            return
        cl, cmd, _deadline, req = item
        if code == P.R_OK:
            rep = {"ok": True, "cmd": cmd}
        else:
            reason = P.REFUSALS.get(code, f"refused (code {code})")
            if code in (P.R_CAUSE_PRESENT, P.R_FAULT) and extra:
                reason += ": " + ", ".join(fault_names(extra))
            elif code == P.R_FEEDBACK and extra:
                reason += ": " + ", ".join(fault_names(extra))
            rep = {"ok": False, "cmd": cmd, "error": reason}
            if code == P.R_CAUSE_PRESENT:
                rep["faults"] = fault_names(extra)
        # a continuous jog renews its lease every lease/3: the first jog and the jog_end are logged (with the
        # number of renewals), the accepted renewals in between are counted, not logged one by one
        renewal = cl is not None and cmd == "jog" and rep["ok"] and "distance_m" not in req and cl.jogging
        if renewal:
            cl.jog_renewals += 1
        else:
            extra = {"jog_renewals": cl.jog_renewals} if cl is not None and cl.jog_renewals else {}
            if cl is not None and cmd != "jog":
                cl.jog_renewals = 0
            self.log.info("command", cmd=cmd, ok=rep["ok"], error=rep.get("error"), **extra, **(cl.peer if cl else {}))
            self.events.write("command", cmd=cmd, ok=rep["ok"], error=rep.get("error"), request=req, **extra,
                              **(cl.peer if cl else {}))
        if cl is not None:
            if cmd == "jog" and rep["ok"] and "distance_m" not in req:
                cl.jogging = True
            if cmd in ("jog_end", "stop", "disable"):
                cl.jogging = False
            self._reply(cl, rep, req)

    def _send_child(self, code: int, cmd: str, fields: dict, client, req) -> None:
        rid = self.next_id
        self.next_id = (self.next_id + 1) & 0x7FFFFFFF or 1
        rec = P.encode_command(code, rid, cmd, fields, self.lim)
        try:
            self.link.send(rec)
        except (BlockingIOError, OSError) as exc:
            self._reply(client, {"ok": False, "cmd": cmd, "error": f"the RT loop is not reachable ({exc})"}, req)
            return
        self.pending[rid] = (client, cmd, time.monotonic() + self.sp.command_timeout_s, req)

    def _child_gone(self) -> None:
        try:
            self.sel.unregister(self.link)
        except (KeyError, ValueError):
            pass
        self.link.close()
        self.link = None
        rc = None
        self._due_fault_captures(time.monotonic(), force=True)  # the ring is still mapped: its last rows
        try:
            rc = self.child.wait(timeout=self.sp.stop_timeout_s)
        except subprocess.TimeoutExpired:
            self.child.kill()
            rc = self.child.wait()
        if self.stopping or self._sig:  # (systemd's KillMode=control-group signals the child at the same time)
            self.stopping = True
            self.log.info("rt_exited", returncode=rc, **(self.bye or {}))
            self.events.write("rt_exited", returncode=rc, bye=self.bye)
            self.exit_code = EXIT_OK
        else:
            self.log.error("rt_died", returncode=rc, bye=self.bye,
                           note="not restarted here: systemd restarts the service, which comes up disabled")
            self.events.write("rt_died", returncode=rc, bye=self.bye)
            self.exit_code = EXIT_SETUP if (self.bye or {}).get("setup_error") else EXIT_CHILD_DIED

    # ------------------------------------------------------------------ operator clients
    def _accept(self) -> None:
        while True:
            try:
                s, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            s.setblocking(False)
            cl = Client(s)
            self.clients[s.fileno()] = cl
            self.sel.register(s, selectors.EVENT_READ, ("client", cl))

    def _close_client(self, cl: Client) -> None:
        if cl.jogging and self.link is not None:
            self.log.info("jog_end_on_disconnect", **cl.peer)
            self._send_child(P.C_JOG_END, "jog_end", {}, None, {"cmd": "jog_end", "why": "client disconnected"})
        self.clients.pop(cl.sock.fileno(), None)
        for rid, item in list(self.pending.items()):
            if item[0] is cl:
                self.pending[rid] = (None,) + item[1:]
        try:
            self.sel.unregister(cl.sock)
        except (KeyError, ValueError):
            pass
        cl.sock.close()

    def _on_client(self, cl: Client, mask) -> None:
        if mask & selectors.EVENT_WRITE:
            self._flush(cl)
        if not mask & selectors.EVENT_READ:
            return
        try:
            data = cl.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close_client(cl)
            return
        cl.buf += data
        if len(cl.buf) > 65536 and b"\n" not in cl.buf:
            self._reply(cl, {"ok": False, "error": "request line longer than 65536 bytes"}, None)
            cl.buf = b""
            return
        while b"\n" in cl.buf:
            line, cl.buf = cl.buf.split(b"\n", 1)
            if line.strip():
                self._request(cl, line)

    def _request(self, cl: Client, line: bytes) -> None:
        req = None
        try:
            req = P.parse_line(line)
            cmd, fields = P.validate(req, self.lim)
        except P.ProtocolError as exc:
            self.log.warning("bad_request", error=str(exc), line=line[:200].decode(errors="replace"), **cl.peer)
            self.events.write("bad_request", error=str(exc), **cl.peer)
            self._reply(cl, {"ok": False, "error": str(exc)}, req)
            return
        if cmd == "status":
            self._reply(cl, self.status_reply(), req)
            return
        if cmd == "capture":
            self._request_capture(cl, fields, req)
            return
        if self.stopping:
            self._reply(cl, {"ok": False, "cmd": cmd, "error": "pressd is stopping"}, req)
            return
        if cmd == "sim_fault" and self.args.backend != "inprocess":
            self._reply(cl, {"ok": False, "cmd": cmd, "error": "field 'cmd': sim_fault is only available with --backend inprocess"}, req)
            return
        self._send_child(P.CMD_CODES[cmd], cmd, fields, cl, req)

    def status_reply(self) -> dict:
        st = self.status
        if st is None:
            return {"ok": True, "cmd": "status", "state": "STARTING", "faults": [], "rt_alive": False}
        rep = {"ok": True, "cmd": "status"}
        rep.update(st)
        rep["faults"] = fault_names(st["fault_bits"])
        rep["active_faults"] = fault_names(st["active_bits"])
        rep["status_age_s"] = round(time.monotonic() - self.status_mono, 4)
        rep["rt_alive"] = not self.stalled
        rep["ready"] = self.ready
        rep["watchdog_pings"] = self.wd_sent
        rep["backend"] = self.args.backend
        rep["rt_pid"] = self.child.pid if self.child else None
        if self.rt_report:
            rt = self.rt_report.get("rt", {})
            rep["rt_setup"] = {k: (v.get("ok") if isinstance(v, dict) else v) for k, v in rt.items() if k != "kernel"}
        _status_extras(rep, self.cfg, self.ring)
        return rep

    def _reply(self, cl: Client | None, rep: dict, req) -> None:
        if self.metrics is not None:
            self.metrics.on_reply(req, rep)
        if cl is None:
            return
        if isinstance(req, dict) and "id" in req and isinstance(req["id"], (str, int)) and not isinstance(req["id"], bool):
            rep["id"] = req["id"]
        cl.out += (json.dumps(rep, default=str) + "\n").encode()
        self._flush(cl)

    def _flush(self, cl: Client) -> None:
        try:
            while cl.out:
                n = cl.sock.send(cl.out)
                cl.out = cl.out[n:]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            cl.out = b""
        try:
            self.sel.modify(cl.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if cl.out else 0), ("client", cl))
        except (KeyError, ValueError, OSError):
            pass

    # ------------------------------------------------------------------ stop
    def _begin_stop(self, why: str) -> None:
        self.stopping = True
        self.notifier.notify("STOPPING=1", "STATUS=stopping")
        self.log.info("stopping", why=why)
        self.events.write("stopping", why=why)
        if self.child and self.child.poll() is None:
            self.child.send_signal(signal.SIGTERM)  # the loop finishes its cycle, writes safe outputs, exits

    def _shutdown(self) -> None:
        if self.child and self.child.poll() is None:
            if not self.stopping:
                self._begin_stop("supervisor exit")
            try:
                self.child.wait(timeout=self.sp.stop_timeout_s)
            except subprocess.TimeoutExpired:
                self.log.error("rt_kill", note="the RT child did not exit in time")
                self.child.kill()
                self.child.wait()
        self._due_fault_captures(time.monotonic(), force=True)
        if self.metrics is not None:
            self.metrics.stop()
        self._jobs.put(None)
        if self._worker is not None:
            self._worker.join(timeout=60.0)
        self._on_capture_done()
        if self.ring is not None:
            if self.child is None or self.child.poll() is not None:
                self.ring.unlink()  # normally gone already (the RT child unlinks it)
            self.ring.close()
            self.ring = None
        for cl in list(self.clients.values()):
            try:
                cl.sock.close()
            except OSError:
                pass
        if self.listener is not None:
            self.listener.close()
            try:
                os.unlink(str(self.args.socket))
            except OSError:
                pass
        self.events.write("exit", code=self.exit_code)
        self.events.close()
        self.log.info("exit", code=self.exit_code)
        self.notifier.close()

    # ------------------------------------------------------------------ captures
    def _attach_ring(self, ring, rate_hz) -> None:
        if not ring:
            self.log.warning("capture_unavailable", note="the RT child has no shared ring: no captures")
            self.events.write("capture_unavailable")
            return
        try:
            self.ring = CAP.RingReader(ring["name"], ring["columns"], float(rate_hz or self.cfg.loop.rate_hz))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            self.log.error("capture_unavailable", error=str(exc))
            self.events.write("capture_unavailable", error=str(exc))
            return
        self.log.info("capture_ring", name=ring["name"], capacity=self.ring.view.capacity,
                      seconds=self.ring.capacity_s, columns=len(self.ring.columns))

    def _schedule_fault_capture(self, new_bits: int, names, st) -> None:
        if self.ring is None or not self.args.record_dir:
            self.events.write("capture_skipped", faults=names,
                              why="no shared ring" if self.ring is None else "no --record-dir")
            return
        now = time.monotonic()
        post = float(self.sp.capture_post_s)
        self.fault_captures.append({"bits": int(new_bits), "faults": names, "wall": time.time(),
                                    "seen_t_s": st["t_s"] or 0.0, "due": now + post,
                                    "deadline": now + post + float(self.sp.stall_timeout_s) + 1.0})

    def _due_fault_captures(self, now: float, force: bool = False) -> None:
        if self.ring is None:
            self.fault_captures.clear()
            return
        keep = []
        for fc in self.fault_captures:
            if force or now >= fc["deadline"] or (
                    now >= fc["due"] and self.ring.newest_t_s() >= fc["seen_t_s"] + float(self.sp.capture_post_s)):
                path = Path(self.args.record_dir) / CAP.capture_name(fc["wall"], "+".join(fc["faults"]))
                self._jobs.put(("fault", fc, path, None, None))
            else:
                keep.append(fc)
        self.fault_captures = keep

    def _request_capture(self, cl, fields, req) -> None:
        try:
            seconds, path = CAP.check_request(fields, self.ring, self.args.record_dir)
        except CAP.CaptureError as exc:
            self.log.warning("bad_request", error=str(exc), **cl.peer)
            self.events.write("bad_request", error=str(exc), **cl.peer)
            self._reply(cl, {"ok": False, "cmd": "capture", "error": str(exc)}, req)
            return
        self._jobs.put(("ondemand", {"seconds": seconds}, path, cl, req))

    def _capture_worker(self) -> None:
        """The one capture thread: snapshot the ring, write the CSV, prune; results back via a queue."""
        while True:
            job = self._jobs.get()
            if job is None:
                return
            kind, info, path, cl, req = job
            res = {"kind": kind, "path": str(path), "cl": cl, "req": req}
            try:
                ring = self.ring
                if ring is None:
                    raise OSError("the shared ring is gone")
                if kind == "fault":
                    t_trig, rows = ring.around_fault(info["bits"], float(self.sp.capture_pre_s), float(self.sp.capture_post_s))
                    res.update(faults=info["faults"], trigger_t_s=t_trig)
                else:
                    rows = ring.last_seconds(info["seconds"])
                    res["seconds"] = info["seconds"]
                res.update(CAP.summary(rows, ring))
                CAP.write_rows(Path(path), ring.columns, rows)
                if self.args.record_dir and Path(path).parent.resolve() == Path(self.args.record_dir).resolve():
                    res["removed"] = CAP.prune(self.args.record_dir, int(self.sp.capture_keep))
            except Exception as exc:  # noqa: BLE001 - reported, never fatal
                res["error"] = f"{type(exc).__name__}: {exc}"
            self._done.put(res)
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _on_capture_done(self) -> None:
        if self._wake_r is not None:
            try:
                while self._wake_r.recv(4096):
                    pass
            except (BlockingIOError, InterruptedError, OSError):
                pass
        while True:
            try:
                res = self._done.get_nowait()
            except queue.Empty:
                return
            cl, req = res.pop("cl"), res.pop("req")
            err = res.get("error")
            if err:
                self.log.error("capture_failed", **res)
                self.events.write("capture_failed", **res)
                rep = {"ok": False, "cmd": "capture", "error": f"field 'out': {res['path']}: {err}"}
            else:
                self.log.info("capture_written", **res)
                self.events.write("capture_written", **res)
                rep = {"ok": True, "cmd": "capture", **{k: v for k, v in res.items() if k != "removed"}}
            if cl is not None and cl.sock.fileno() in self.clients:
                self._reply(cl, rep, req)
