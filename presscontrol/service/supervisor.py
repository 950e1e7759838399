"""The supervisor process of pressd: operator socket, structured log, event log, sd_notify, the RT child.

One thread, one ``selectors`` loop (the supervisor is not real-time; it only must never make the RT child
wait: it reads the child's records as they come, and the child never blocks on it).

* One daemon per press: an exclusive ``flock`` on ``<socket>.lock`` (beside the socket) is taken before
  anything else; a second pressd on the same socket exits 2 naming the first one's pid. A socket path that
  answers, or that is not a socket at all (a regular file, a link, ...), is never removed.
* Operator socket: a UNIX stream socket, mode ``socket_mode`` (0660), JSON lines
  (:mod:`presscontrol.service.protocol`). Each request is validated here (unknown command, missing/extra
  field, wrong type, out-of-range value -> ``{"ok": false, "error": ...}`` naming the field and value, and
  nothing reaches the loop); a valid one goes to the RT child, whose ACK decides the reply. Who asked
  (SO_PEERCRED pid/uid/gid) is logged with every command.
* Access, checked here with SO_PEERCRED/SO_PEERGROUPS (not only by the socket's file mode): READ (status)
  for root, the daemon's user and members of ``socket_group``; CONTROL (every other command) for root, the
  daemon's user and members of ``control_group``. Anyone else gets one error line and is disconnected.
* Bounded clients: at most ``max_clients`` connections (at the limit the longest-idle one, never a running
  jog's, makes room), lines of at most ``protocol.MAX_LINE`` bytes (one error for a longer line, the rest of
  it discarded), at most ``LINES_PER_TURN`` requests per connection per turn, no more reading from a
  connection whose unsent replies exceed ``client_buffer_bytes``, and a connection whose replies have
  waited unread for ``client_timeout_s`` is closed. ``accept`` failing (EMFILE, ...) pauses accepting
  briefly. Between any two events the periodic work (RT link, timeouts, watchdog) runs when it is due, so
  the watchdog is served whatever the clients do.
* Jog deadman: only the connection that started a continuous jog may renew or end it (``stop`` always
  works); a connection that disconnects with a jog running gets a ``jog_end`` sent for it (the lease in the
  RT child would stop it anyway), and a renewal after the lease ran out is refused in the RT child.
* Commands carry a deadline (half of ``command_timeout_s``) checked by the RT child: what is answered "did
  not answer in time" here is never carried out later.
* sd_notify: READY=1 once the RT child has reported ``ready_after_cycles`` cycles; WATCHDOG=1 every half
  ``WATCHDOG_USEC`` ONLY while the child's status records keep arriving (none for ``stall_timeout_s`` = a
  stalled loop: the pings stop and systemd restarts the service); STATUS=<state> on every change;
  STOPPING=1 on SIGTERM/SIGINT/SIGQUIT. SIGHUP reopens the event log, SIGUSR1 logs a report.
* Logs are bounded: bad requests and refused connections are logged at most ``log_rate_per_s`` per second
  with their values cut (the rest counted), and the event log rotates at ``event_log_max_bytes``.
* Per-cycle captures (:mod:`presscontrol.service.capture`): the RT child's ring in shared memory, mapped
  read-only; a CSV around every latched fault and on request (``capture``), written by one worker thread.
* Press cycles (``cycle``): the recipe file is read and checked here against the daemon's press
  configuration (a ConfigError names the key path; nothing is sent to the loop), pickled into the RT link's
  cycle record and started by the RT child. Its ``M_RESULT`` at the cycle's end, with the curve read from the
  shared ring, is stored by the capture worker thread in ``<record dir>/results.sqlite``
  (:mod:`presscontrol.cycle.store`); a store that fails (locked, full disk, ...) is reported in the status
  (``results.error``) and the event log (``results_store_failed``); the press cycle has ended safe already.
* The RT child exiting by itself is logged and ends the supervisor with a non-zero status: it is never
  restarted here (systemd's Restart= brings the whole service back, disabled). A crash of the supervisor
  itself is logged (``crash``, with the traceback), the RT child is stopped safely, and the exit is 1.
"""

from __future__ import annotations

import errno
import fcntl
import grp
import json
import math
import os
import queue
import selectors
import signal
import socket
import stat
import struct
import subprocess
import sys
import threading
import time
import traceback

from pathlib import Path

import numpy as np
import structlog

from presscontrol.hydraulics import hydraulic_force_n
from presscontrol.journal import JournalLoggerFactory
from presscontrol.rt.loop import fault_names
from presscontrol.service import capture as CAP
from presscontrol.service import protocol as P
from presscontrol.service.eventlog import EventLog
from presscontrol.service.sdnotify import Notifier, watchdog_interval_s

EXIT_OK, EXIT_CHILD_DIED, EXIT_SETUP = 0, 1, 2
EXIT_CRASH = 1  # the supervisor itself failed (a 'crash' event with the traceback); systemd restarts it

SUN_PATH_MAX = 107        # bytes of a UNIX socket path (sun_path is 108 with its NUL)
LINES_PER_TURN = 16       # requests served per connection before the others (and the watchdog) get a turn
TICK_S = 0.02             # the periodic work (RT link, timeouts, watchdog) runs at least this often
SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)
IDENT_PRE_S = 0.2         # s of rows before the identification stroke's start in its record (the state it starts from)
IDENT_MARGIN_S = 2.0      # s on top of the stroke's nominal duration (the guard's pauses, the supervisor's latency)
IDENT_RING_SHARE = 0.9    # the stroke plus that margin must fit in this share of the ring


def ident_record_truncated(first_t_s, t0_s: float, rate_hz: float) -> bool:
    """Whether the stroke's record lost rows it should have: its first row (``first_t_s``, None: no row) is
    later than ``t0_s`` (the stroke's start minus IDENT_PRE_S) by more than one and a half periods. A stroke
    started less than IDENT_PRE_S after the loop's own start (its time 0: the ring holds every row since) has
    nothing before the loop to lose, so the record from the loop's first row is whole."""
    if first_t_s is None:
        return True
    return bool(first_t_s > max(t0_s, 0.0) + 1.5 / rate_hz)


class StartupError(Exception):
    """pressd cannot start (another daemon holds the press, the socket path is taken, ...): one line, exit 2."""


class _SafeStream:
    """stderr for the structured log that never raises: a write that fails (journald gone, a full disk,
    stderr closed) is counted, and the daemon goes on running the axis."""

    def __init__(self, stream=None):
        self.stream = stream
        self.failures = 0
        self.last_error = ""

    def write(self, text):
        st = self.stream if self.stream is not None else sys.stderr
        if st is None:
            self.failures += 1
            self.last_error = "stderr is closed"
            return 0
        try:
            n = st.write(text)
            st.flush()
            return n
        except (OSError, ValueError) as exc:
            self.failures += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return 0

    def flush(self):
        pass


LOG_STREAM = _SafeStream()


def make_logger():
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.JSONRenderer(default=str),
        ],
        logger_factory=JournalLoggerFactory(file=LOG_STREAM),  # native journal fields + PRIORITY under systemd
        cache_logger_on_first_use=True,
    )
    return structlog.get_logger("pressd")


class RateLimit:
    """At most ``rate`` records per second (bursts of ``burst``); :meth:`take` says whether to log this one
    and how many were suppressed since the last one logged."""

    def __init__(self, rate: float, burst: float | None = None):
        self.rate = float(rate)
        self.burst = float(burst if burst is not None else max(1.0, 2.0 * rate))
        self.tokens = self.burst
        self.t = time.monotonic()
        self.suppressed = 0
        self.suppressed_total = 0

    def take(self) -> int | None:
        """None: suppress this record; else the number suppressed before it (log it with the record)."""
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            self.suppressed += 1
            self.suppressed_total += 1
            return None
        self.tokens -= 1.0
        n, self.suppressed = self.suppressed, 0
        return n


def peer_credentials(sock: socket.socket) -> tuple[int, int, int, tuple[int, ...]]:
    """(pid, uid, gid, groups) of the peer: SO_PEERCRED, and SO_PEERGROUPS for its supplementary groups
    (Linux >= 4.13; else its primary group only)."""
    try:
        cred = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
        pid, uid, gid = struct.unpack("3i", cred)
    except OSError:
        return -1, -1, -1, ()
    groups = {gid}
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_PEERGROUPS, 4 * 1024)
        groups.update(struct.unpack(f"{len(raw) // 4}I", raw[: len(raw) // 4 * 4]))
    except OSError:
        pass
    return pid, uid, gid, tuple(sorted(groups))


def access_level(uid: int, groups, daemon_uid: int, read_gid: int | None, control_gid: int | None) -> str | None:
    """P.CONTROL, P.READ or None (no access) for a peer."""
    if uid == 0 or uid == daemon_uid:
        return P.CONTROL
    if control_gid is not None and control_gid in groups:
        return P.CONTROL
    if read_gid is not None and read_gid in groups:
        return P.READ
    return None


def group_id(name: str, key: str) -> int | None:
    """The gid of a configured group name ('' -> None); StartupError naming the setting otherwise."""
    if not name:
        return None
    try:
        return grp.getgrnam(name).gr_gid
    except KeyError:
        raise StartupError(f"service.{key}: {name!r}: no such group on this machine") from None


#: the status's velocity outside closed loop: the position's slope over this many newest cycles
STATUS_SLOPE_ROWS = 21


def _status_extras(rep: dict, cfg, ring) -> None:
    """What operators read besides the RT status record: the hydraulic force A1 p1 - A2 p2 [N], the
    velocity estimate of the newest cycle [m/s] and the per-cycle ring (name, columns, rate) that
    ``pressctl watch`` maps read-only."""
    p1, p2 = rep.get("p1_pa"), rep.get("p2_pa")
    rep["force_n"] = None if p1 is None or p2 is None else hydraulic_force_n(p1, p2, cfg.press.area_cap_m2,
                                                                             cfg.press.area_rod_m2)
    rep["x2_est_mps"] = None
    if ring is not None:
        idx = ring.view.index
        if "enabled" in idx and "x1_m" in idx and "t_s" in idx and ring.view.newest("enabled") < 0.5:
            # not in closed loop (disabled, a fault): the estimator is not stepped and its column keeps the
            # value of the cycle before (a ram at rest shown at 37 mm/s); the measured position's slope instead
            rows = ring.view.snapshot(last=STATUS_SLOPE_ROWS)[1]
            if rows.shape[0] >= 2:
                dt = float(rows[-1, idx["t_s"]] - rows[0, idx["t_s"]])
                v = float(rows[-1, idx["x1_m"]] - rows[0, idx["x1_m"]]) / dt if dt > 0.0 else math.nan
                rep["x2_est_mps"] = v if math.isfinite(v) else None
        elif "x2_est_mps" in idx:
            v = ring.view.newest("x2_est_mps")
            rep["x2_est_mps"] = v if v == v else None
        rep["ring"] = {"name": ring.name, "path": ring.path, "columns": list(ring.columns), "rate_hz": ring.rate_hz,
                       "areas_m2": [cfg.press.area_cap_m2, cfg.press.area_rod_m2]}
        if any(c.startswith("co_") for c in ring.columns):  # the canopen backend: per-node health
            from presscontrol.devices.backend import nodes_from_row

            rep["nodes"] = nodes_from_row(ring.view.newest, ring.columns)


class Client:
    def __init__(self, sock: socket.socket, now: float = 0.0):
        self.sock = sock
        self.fd = sock.fileno()
        self.buf = bytearray()
        self.out = bytearray()
        self.discarding = False   # inside a line that was too long: dropped up to its newline
        self.jog_token = 0        # the continuous jog this connection started (its request id), 0 = none
        self.level = None
        self.last_active = now
        self.out_since = None     # unsent replies waiting (and no progress) since
        self.events = 0           # the selector mask registered
        self.closed = False
        self.pid, self.uid, self.gid, self.groups = peer_credentials(sock)
        self.jog_renewals = 0     # accepted lease renewals, logged with the jog's end instead of one by one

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
        try:
            self.events = EventLog(args.record_dir, max_bytes=sp.event_log_max_bytes, keep=sp.event_log_keep)
        except OSError as exc:
            raise StartupError(f"--record-dir {args.record_dir}: cannot write the event log there "
                               f"({exc.strerror or exc})") from None
        self.events_checked = 0.0        # the last retry of the event log's backlog (monotonic s)
        self.events_failures_logged = 0  # event-log write failures already reported to the journal
        self.notifier = Notifier()
        self.wd_interval = watchdog_interval_s()
        self.sel = selectors.DefaultSelector()
        self.status: dict | None = None
        self.status_mono = -1.0
        self.statuses = 0
        self.ready = False
        self.stopping = False
        self.exit_code = EXIT_OK
        self.crashed = False
        self.pending: dict[int, tuple] = {}
        self.next_id = 1
        self.clients: dict[int, Client] = {}
        self.backlog: set[Client] = set()   # connections with complete request lines not served yet
        self.last_state = None
        self.last_faults = 0
        self.last_wd = 0.0
        self.last_tick = 0.0
        self.last_sweep = 0.0
        self.wd_sent = 0
        self.wd_max_gap_s = 0.0
        self.stalled = False
        self.child = None
        self.link = None
        self.listener = None
        self.sock_ino = None
        self.lock_fd = -1
        self.accept_paused_until = 0.0
        self.bye = None
        self.rt_report = None
        self._sig = 0
        self._hup = False
        self._usr1 = False
        self._linkbuf = bytearray(65536)
        self.rate = {k: RateLimit(sp.log_rate_per_s) for k in ("bad_request", "connection", "late_ack")}
        self.cmd_rate = RateLimit(5.0 * sp.log_rate_per_s)
        self.out_max = int(sp.client_buffer_bytes)
        self.daemon_uid = os.geteuid()
        self.read_gid = self.control_gid = None
        self.ring: CAP.RingReader | None = None
        self.fault_captures: list[dict] = []   # latched faults waiting for their post-trigger rows
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._worker = None
        self._wake_r = self._wake_w = None
        self.metrics = None  # presscontrol.metrics.PressMetrics with --metrics
        self.cycle_req: dict[int, dict] = {}   # cycle commands waiting for their ACK (by request id)
        self.cycle_active: dict | None = None   # the press cycle the RT child runs (or ran last)
        self.results = {"db": None, "stored": 0, "failed": 0, "next_cycle": None, "error": None, "last": None}
        self.ident_req: dict[int, dict] = {}   # identify commands waiting for their ACK (by request id)
        self.ident = {"running": None, "count": 0, "last": None}  # the identification strokes (status 'identify')
        self.condition = None          # presscontrol.ident.condition.ConditionTracker (once the ring is attached)
        self._cond_busy = False        # the axis was not holding under its controller since the last tick
        self._cond_learned: dict = {}  # commissioning values learned earlier (results database meta)
        self.cond_store = {"stored": 0, "failed": 0, "error": None}
        self._cond_snapshot: tuple = ({}, [])  # (trends, warnings in force) for the capture worker's part rows

    # ------------------------------------------------------------------ set-up
    def prepare(self) -> None:
        """What can refuse the start (StartupError, exit 2), before the RT child exists: the groups, the
        press's lock, the socket."""
        self.read_gid = group_id(self.sp.socket_group, "socket_group")
        if self.read_gid is None:
            self.read_gid = os.getegid()
        self.control_gid = group_id(self.sp.control_group, "control_group")
        self._lock()
        self._listen()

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
        if self.args.backend == "inprocess":
            cmd += ["--plant-clock", getattr(self.args, "plant_clock", "wall")]
        self.child = subprocess.Popen(cmd, pass_fds=(child.fileno(),), close_fds=True)
        child.close()
        parent.setblocking(False)
        self.link = parent
        self.sel.register(parent, selectors.EVENT_READ, ("link", None))
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.sel.register(self._wake_r, selectors.EVENT_READ, ("wake", None))
        self._open_results()
        self._worker = threading.Thread(target=self._capture_worker, name="capture", daemon=True)
        self._worker.start()
        self.sel.register(self.listener, selectors.EVENT_READ, ("listen", None))
        self._start_metrics()
        self.events.write("start", pid=os.getpid(), rt_pid=self.child.pid, backend=self.args.backend,
                          config=str(self.args.config), socket=str(self.args.socket))
        self.log.info("started", rt_pid=self.child.pid, socket=str(self.args.socket), backend=self.args.backend,
                      notify=self.notifier.address, watchdog_interval_s=self.wd_interval)

    def _lock(self) -> None:
        """One daemon per press: an exclusive flock on ``<socket>.lock``, held for the daemon's life."""
        path = str(self.args.socket) + ".lock"
        d = os.path.dirname(path)
        try:
            if d:
                os.makedirs(d, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise StartupError(f"--socket {self.args.socket}: cannot open the lock file {path} ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            other = b""
            try:
                other = os.pread(fd, 32, 0).strip()
            except OSError:
                pass
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise StartupError(f"--socket {self.args.socket}: another pressd (pid {other.decode(errors='replace') or '?'}) "
                                   f"runs this press (it holds {path})") from None
            raise StartupError(f"--socket {self.args.socket}: cannot lock {path} ({exc.strerror or exc})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.lock_fd = fd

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
        if len(os.fsencode(path)) > SUN_PATH_MAX:
            raise StartupError(f"--socket {path[:60]}...: {len(os.fsencode(path))} bytes, a UNIX socket path has at most "
                               f"{SUN_PATH_MAX}")
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise StartupError(f"--socket {path}: {exc.strerror or exc}") from None
        if st is not None:
            if not stat.S_ISSOCK(st.st_mode):
                raise StartupError(f"--socket {path}: exists and is not a socket; not removed (choose another path)")
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
            probe.settimeout(0.5)
            try:
                probe.connect(path)
                live = True
            except OSError:
                live = False
            finally:
                probe.close()
            if live:
                raise StartupError(f"--socket {path}: another process answers on this socket; not removed")
            os.unlink(path)  # a stale socket of a pressd that is gone (we hold the press's lock)
        # bound under a temporary name, given its mode and group, listening, and only then linked to its
        # name: a client never finds the socket refusing connections, and an existing name is never replaced
        tmp = f"{path}.{os.getpid()}.tmp"
        if len(os.fsencode(tmp)) > SUN_PATH_MAX:
            tmp = os.path.join(os.path.dirname(path) or ".", f".pressd-{os.getpid()}.tmp")
        ls = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        old = os.umask(0o177)
        try:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            ls.bind(tmp)
            os.chmod(tmp, int(self.sp.socket_mode))
            if self.sp.socket_group:
                os.chown(tmp, -1, self.read_gid)
            ls.listen(max(socket.SOMAXCONN, 128))  # a burst of pressctl calls must not be refused by the kernel
            os.link(tmp, path)
        except OSError as exc:
            ls.close()
            raise StartupError(f"--socket {path}: cannot create the socket ({exc.strerror or exc})") from None
        finally:
            os.umask(old)
            try:
                os.unlink(tmp)
            except OSError:
                pass
        self.sock_ino = os.lstat(path).st_ino
        ls.setblocking(False)
        self.listener = ls

    def _unlink_socket(self) -> None:
        """Remove the socket path only if it still is OUR socket."""
        path = str(self.args.socket)
        try:
            st = os.lstat(path)
            if self.sock_ino is not None and st.st_ino == self.sock_ino and stat.S_ISSOCK(st.st_mode):
                os.unlink(path)
        except OSError:
            pass
        self.sock_ino = None

    # ------------------------------------------------------------------ main loop
    def _on_signal(self, signum, frame):  # noqa: ARG002
        self._sig = signum

    def _on_hup(self, signum, frame):  # noqa: ARG002
        self._hup = True

    def _on_usr1(self, signum, frame):  # noqa: ARG002
        self._usr1 = True

    def run(self) -> int:
        for s in (signal.SIGTERM, signal.SIGINT, signal.SIGQUIT):
            signal.signal(s, self._on_signal)
        signal.signal(signal.SIGHUP, self._on_hup)
        signal.signal(signal.SIGUSR1, self._on_usr1)
        signal.signal(signal.SIGUSR2, signal.SIG_IGN)
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        try:
            try:
                self.prepare()
            except OSError as exc:  # (the lock file's pid cannot be written, ...)
                raise StartupError(f"--socket {self.args.socket}: {exc.strerror or exc}") from None
        except StartupError as exc:
            self.log.error("startup_error", error=str(exc))
            self.events.write("startup_error", error=str(exc))
            self.events.close()
            print(f"pressd: error: {exc}", file=LOG_STREAM)
            self._release()
            return EXIT_SETUP
        try:
            self.start()
            while True:
                if self._sig and not self.stopping:
                    self._begin_stop("signal " + signal.Signals(self._sig).name)
                if self._hup or self._usr1:
                    self._on_user_signals()
                timeout = 0.0 if self.backlog else TICK_S
                for key, mask in self.sel.select(timeout):
                    kind, obj = key.data
                    if kind == "link":
                        self._on_link()
                    elif kind == "listen":
                        self._accept()
                    elif kind == "client":
                        if not obj.closed:
                            self._on_client(obj, mask)
                    elif kind == "wake":
                        self._on_capture_done()
                    if self.link is None:
                        break
                    if time.monotonic() - self.last_tick >= TICK_S:
                        self._tick()  # between events too: many busy clients never delay the watchdog
                if self.link is None:
                    break
                self._serve_backlog()
                self._tick()
        except BaseException as exc:  # noqa: BLE001 - logged, the RT child stopped safely, exit non-zero
            self.exit_code = EXIT_CRASH
            self.crashed = True
            tb = traceback.format_exc()
            try:
                self.log.critical("crash", error=f"{type(exc).__name__}: {exc}"[:500], traceback=tb[-8000:])
                self.events.write("crash", error=f"{type(exc).__name__}: {exc}"[:500], traceback=tb[-8000:])
            except Exception:  # noqa: BLE001
                pass
        finally:
            self._shutdown()
        return self.exit_code

    def _on_user_signals(self) -> None:
        if self._hup:
            self._hup = False
            self.events.reopen()
            self.log.info("sighup", note="event log reopened", path=str(self.events.path))
            self.events.write("sighup", note="event log reopened")
        if self._usr1:
            self._usr1 = False
            rep = self.report()
            self.log.info("report", **rep)
            self.events.write("report", **rep)

    def report(self) -> dict:
        return {"state": (self.status or {}).get("state"), "clients": len(self.clients), "pending": len(self.pending),
                "statuses": self.statuses, "watchdog_pings": self.wd_sent, "watchdog_max_gap_s": round(self.wd_max_gap_s, 3),
                "suppressed_logs": {k: r.suppressed_total for k, r in self.rate.items()},
                "event_log_failures": self.events.failures, "event_log_backlog": len(self.events.backlog),
                "event_log_dropped": self.events.dropped, "log_failures": LOG_STREAM.failures}

    def _tick(self) -> None:
        now = time.monotonic()
        self.last_tick = now
        if self.link is not None:
            self._on_link()  # what the RT child said first: an answer in the socket is not a timeout
            if self.link is None:
                return
        # commands the RT child did not answer in time (their deadline in the child has passed: never run)
        for rid, (cl, cmd, deadline, req, _f) in list(self.pending.items()):
            if now > deadline:
                del self.pending[rid]
                self.ident_req.pop(rid, None)  # (never started: its deadline in the RT child has passed)
                self._reply(cl, {"ok": False, "cmd": cmd, "error": "the RT loop did not answer in time (stalled?); "
                                 "the command was not carried out and will not be (its deadline has passed)"}, req)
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
        if now - self.events_checked >= 1.0:  # the event log: retry what a full disk kept back, say so once a second
            self.events_checked = now
            waiting = self.events.retry()
            if self.events.failures != self.events_failures_logged:
                self.events_failures_logged = self.events.failures
                self.log.error("event_log_write_failed", error=self.events.last_error[:200], failures=self.events.failures,
                               backlog=waiting, dropped=self.events.dropped)
        if self.metrics is not None:
            self.metrics.tick(self.ring)
        if self.condition is not None and self.ring is not None:
            self._condition_tick()
        if self.wd_interval and alive and self.ready and not self.stopping and now - self.last_wd >= self.wd_interval:
            if self.last_wd > 0.0:
                self.wd_max_gap_s = max(self.wd_max_gap_s, now - self.last_wd)
            self.last_wd = now
            if self.notifier.notify("WATCHDOG=1"):
                self.wd_sent += 1
        if self.accept_paused_until and now >= self.accept_paused_until and self.listener is not None:
            self.accept_paused_until = 0.0
            try:
                self.sel.register(self.listener, selectors.EVENT_READ, ("listen", None))
            except (KeyError, ValueError):
                pass
        if now - self.last_sweep >= 0.5:
            self.last_sweep = now
            limit = float(self.sp.client_timeout_s)
            for cl in list(self.clients.values()):
                if cl.out and cl.out_since is not None and now - cl.out_since > limit:
                    self._note("connection", "client_stalled", cl, unsent_bytes=len(cl.out),
                               note=f"replies unread for more than {limit:g} s (client_timeout_s): closed")
                    self._close_client(cl)

    # ------------------------------------------------------------------ the RT link
    def _on_link(self) -> None:
        buf = self._linkbuf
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
            elif kind == P.M_RESULT:
                self._on_result(bytes(buf[1:n]))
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
        if st["state"] not in ("HOLDING", "MOVING", "JOGGING", "STOPPING", "CYCLE"):
            self._cond_busy = True  # (IDENTIFY: open loop; FAULT, DISABLED, ENABLING: no controller)
        if st["state"] != self.last_state:
            self.log.info("state", state=st["state"], previous=self.last_state, x1_m=st["x1_m"])
            self.events.write("state", state=st["state"], previous=self.last_state, x1_m=st["x1_m"], loop_t_s=st["t_s"])
            if self.ready:
                self.notifier.notify(f"STATUS={st['state']}" + (" faults=" + ",".join(fault_names(st["fault_bits"])) if st["fault_bits"] else ""))
            self.last_state = st["state"]

    def _on_ack(self, rid: int, code: int, extra: int) -> None:
        item = self.pending.pop(rid, None)
        if item is None:  # the answer to a command already answered "did not answer in time"
            if code == P.R_OK:  # cannot happen with the deadlines; said loudly if it ever does
                self.log.error("late_ack_ok", rid=rid, note="a command answered as timed out was carried out")
                self.events.write("late_ack_ok", rid=rid)
            else:
                self._note("late_ack", "late_ack", None, rid=rid, code=code, reason=P.REFUSALS.get(code))
            return
        cl, cmd, _deadline, req, fields = item
        cyc = self.cycle_req.pop(rid, None)
        idn = self.ident_req.pop(rid, None)
        if code == P.R_OK:
            rep = {"ok": True, "cmd": cmd}
            if idn is not None:
                self.ident["running"] = idn
                st = idn["stroke"]
                rep.update(recipe=idn["path"], duration_s=round(st.duration_s, 6), window_m=[st.centre_m - st.window_m,
                           st.centre_m + st.window_m], strokes=self.ident["count"])
            if cyc is not None:
                self.cycle_active = cyc
                rep.update(recipe=cyc["recipe"].name, recipe_version=cyc["recipe"].version,
                           steps=[s.name for s in cyc["recipe"].steps], part_id=cyc["part_id"],
                           next_cycle=self.results["next_cycle"])
        else:
            reason = P.REFUSALS.get(code, f"refused (code {code})")
            if code in (P.R_CAUSE_PRESENT, P.R_FAULT) and extra:
                reason += ": " + ", ".join(fault_names(extra))
            elif code == P.R_FEEDBACK and extra:
                reason += ": " + ", ".join(fault_names(extra))
            rep = {"ok": False, "cmd": cmd, "error": reason}
            if code == P.R_CAUSE_PRESENT:
                rep["faults"] = fault_names(extra)
        peer = cl.peer if cl else {}
        # a continuous jog renews its lease every lease/3: the start and the end are logged (with the number of
        # renewals), the accepted renewals in between are counted, not logged one by one
        if cl is not None and cmd == "jog" and rep["ok"] and fields.get("renew"):
            cl.jog_renewals += 1
        else:
            extra = {"jog_renewals": cl.jog_renewals} if cl is not None and cl.jog_renewals else {}
            if cl is not None and cmd != "jog":
                cl.jog_renewals = 0
            n = self.cmd_rate.take()
            if n is not None:
                self.log.info("command", cmd=cmd, ok=rep["ok"], error=rep.get("error"), suppressed=n or None, **extra, **peer)
            self.events.write("command", cmd=cmd, ok=rep["ok"], error=rep.get("error"), request=req, **extra, **peer)
        if cl is not None:
            if cmd == "jog" and "distance_m" not in fields:
                if rep["ok"] and not fields.get("renew"):
                    cl.jog_token = rid  # this connection's jog: only it may renew or end it
                    rep["jog"] = rid
                elif code == P.R_NO_JOG:
                    cl.jog_token = 0
            elif cmd == "jog_end":
                cl.jog_token = 0
            self._reply(cl, rep, req)

    def _send_child(self, code: int, cmd: str, fields: dict, client, req, token: int = 0, recipe=None,
                    stroke=None) -> int:
        rid = self.next_id
        self.next_id = (self.next_id + 1) & 0x7FFFFFFF or 1
        now = time.monotonic()
        timeout = float(self.sp.command_timeout_s)
        # the RT child acts only before HALF the timeout: what is answered "not in time" never runs later
        if recipe is not None:
            rec = P.encode_cycle(rid, recipe, deadline=now + 0.5 * timeout)
        elif stroke is not None:
            rec = P.encode_cycle(rid, stroke, deadline=now + 0.5 * timeout, code=P.C_IDENTIFY)
        else:
            rec = P.encode_command(code, rid, cmd, fields, self.lim, token=token, deadline=now + 0.5 * timeout)
        try:
            self.link.send(rec)
        except (BlockingIOError, OSError) as exc:
            why = "the RT loop is not reading its commands (stalled?)" if isinstance(exc, BlockingIOError) else \
                f"the RT loop is not reachable ({exc})"
            self._reply(client, {"ok": False, "cmd": cmd, "error": why + "; the command was not sent"}, req)
            return 0
        self.pending[rid] = (client, cmd, now + timeout, req, fields)
        return rid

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
            if not self.crashed:
                self.exit_code = EXIT_OK
        else:
            self.log.error("rt_died", returncode=rc, bye=self.bye,
                           note="not restarted here: systemd restarts the service, which comes up disabled")
            self.events.write("rt_died", returncode=rc, bye=self.bye)
            if not self.crashed:
                self.exit_code = EXIT_SETUP if (self.bye or {}).get("setup_error") else EXIT_CHILD_DIED

    # ------------------------------------------------------------------ operator clients
    def _note(self, kind: str, event: str, cl: Client | None, **fields) -> None:
        """A rate-limited record (journal and event log) of something a client did wrong."""
        n = self.rate[kind].take()
        if n is None:
            return
        if n:
            fields["suppressed"] = n
        if cl is not None:
            fields.update(cl.peer)
        self.log.warning(event, **fields)
        self.events.write(event, **fields)

    def _accept(self) -> None:
        now = time.monotonic()
        for _ in range(64):  # a turn of the loop accepts a bounded number
            try:
                s, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                # EMFILE/ENFILE/ENOBUFS/ENOMEM: the listener stays readable; pause instead of spinning on it
                self._note("connection", "accept_failed", None, error=f"{errno.errorcode.get(exc.errno, exc.errno)}: "
                           f"{exc.strerror}", note="accepting paused for 0.1 s")
                try:
                    self.sel.unregister(self.listener)
                except (KeyError, ValueError):
                    pass
                self.accept_paused_until = now + 0.1
                return
            s.setblocking(False)
            cl = Client(s, now)
            cl.level = access_level(cl.uid, cl.groups, self.daemon_uid, self.read_gid, self.control_gid)
            if cl.level is None:
                self._refuse_connection(cl, f"access denied: uid {cl.uid} (groups {list(cl.groups)[:16]}) may not use pressd "
                                        f"(read access: root, uid {self.daemon_uid} and group {self.read_gid}, service.socket_group)")
                continue
            if len(self.clients) >= int(self.sp.max_clients) and not self._evict_idle():
                self._refuse_connection(cl, f"too many connections (service.max_clients = {self.sp.max_clients})")
                continue
            self.clients[cl.fd] = cl
            self._interest(cl)

    def _refuse_connection(self, cl: Client, why: str) -> None:
        self._note("connection", "connection_refused", cl, why=why)
        try:
            cl.sock.send((json.dumps({"ok": False, "error": why}) + "\n").encode())
        except OSError:
            pass
        cl.closed = True
        cl.sock.close()

    def _evict_idle(self) -> bool:
        """At the connection limit: close the longest-idle connection that has no jog and no answer pending."""
        busy = {item[0] for item in self.pending.values()}
        idle = [c for c in self.clients.values() if not c.jog_token and c not in busy and c not in self.backlog]
        if not idle:
            return False
        victim = min(idle, key=lambda c: c.last_active)
        self._note("connection", "connection_evicted", victim, idle_s=round(time.monotonic() - victim.last_active, 3),
                   note="the longest-idle connection, closed for a new one (service.max_clients)")
        try:
            victim.sock.send(b'{"ok": false, "error": "connection closed: too many connections, this was the longest idle"}\n')
        except OSError:
            pass
        self._close_client(victim)
        return True

    def _interest(self, cl: Client) -> None:
        """READ while the connection's replies fit in its buffer and no complete request waits; WRITE while
        replies wait."""
        want = 0
        if len(cl.out) < self.out_max and cl not in self.backlog:
            want |= selectors.EVENT_READ
        if cl.out:
            want |= selectors.EVENT_WRITE
        if want == cl.events:
            return
        try:
            if cl.events == 0:
                self.sel.register(cl.sock, want, ("client", cl))
            elif want == 0:
                self.sel.unregister(cl.sock)
            else:
                self.sel.modify(cl.sock, want, ("client", cl))
            cl.events = want
        except (KeyError, ValueError, OSError):
            self._close_client(cl)

    def _close_client(self, cl: Client) -> None:
        if cl.closed:
            return
        cl.closed = True
        if cl.jog_token and self.link is not None:
            self.log.info("jog_end_on_disconnect", **cl.peer)
            self._send_child(P.C_JOG_END, "jog_end", {}, None, {"cmd": "jog_end", "why": "client disconnected"},
                             token=cl.jog_token)
        self.clients.pop(cl.fd, None)
        self.backlog.discard(cl)
        for rid, item in list(self.pending.items()):
            if item[0] is cl:
                self.pending[rid] = (None,) + item[1:]
        if cl.events:
            try:
                self.sel.unregister(cl.sock)
            except (KeyError, ValueError):
                pass
            cl.events = 0
        cl.sock.close()

    def _on_client(self, cl: Client, mask) -> None:
        if mask & selectors.EVENT_WRITE:
            self._flush(cl)
            if cl.closed:
                return
        if mask & selectors.EVENT_READ and len(cl.out) < self.out_max:
            try:
                data = cl.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                data = None
            except OSError:
                data = b""
            if data == b"":
                self._close_client(cl)
                return
            if data:
                cl.buf += data
                cl.last_active = time.monotonic()
        self._serve_lines(cl)

    def _serve_backlog(self) -> None:
        for cl in list(self.backlog):
            if not cl.closed:
                self._serve_lines(cl)

    def _serve_lines(self, cl: Client) -> None:
        """Serve at most LINES_PER_TURN complete request lines of this connection while its replies fit."""
        budget = LINES_PER_TURN
        buf = cl.buf
        while budget > 0 and not cl.closed and len(cl.out) < self.out_max:
            i = buf.find(b"\n")
            if cl.discarding:
                if i < 0:
                    buf.clear()
                    break
                del buf[: i + 1]
                cl.discarding = False
                continue
            if i < 0:
                if len(buf) > P.MAX_LINE:  # ONE error for the whole over-long line; the rest is discarded
                    self._bad(cl, f"request line: longer than {P.MAX_LINE} bytes (discarded up to its newline)",
                              bytes(buf[:120]), nbytes=len(buf))
                    buf.clear()
                    cl.discarding = True
                break
            line = bytes(buf[:i])
            del buf[: i + 1]
            if line.strip():
                self._request(cl, line)
                budget -= 1
        if cl.closed:
            return
        if len(cl.out) < self.out_max and buf.find(b"\n") >= 0:
            self.backlog.add(cl)
        else:
            self.backlog.discard(cl)
        self._interest(cl)

    def _bad(self, cl: Client, error: str, line: bytes | None, req=None, cmd=None, nbytes=None) -> None:
        error = error[:500]
        shown = None if line is None else line[:120].decode("utf-8", errors="replace")
        if nbytes is None and line is not None:
            nbytes = len(line)
        self._note("bad_request", "bad_request", cl, error=error, line=shown, line_bytes=nbytes)
        rep = {"ok": False, "error": error}
        if cmd:
            rep["cmd"] = cmd
        self._reply(cl, rep, req)

    def _request(self, cl: Client, line: bytes) -> None:
        req = None
        try:
            req = P.parse_line(line)
            cmd, fields = P.validate(req, self.lim)
        except P.ProtocolError as exc:
            self._bad(cl, str(exc), line, req)
            return
        if P.level_of(cmd) == P.CONTROL and cl.level != P.CONTROL:
            self._bad(cl, f"field 'cmd': {cmd!r} needs control access (root, uid {self.daemon_uid} or group "
                          f"{self.control_gid if self.control_gid is not None else '-'}, service.control_group); "
                          f"uid {cl.uid} may read the status only", line, req, cmd)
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
        if cmd == "cycle":
            self._request_cycle(cl, fields, req)
            return
        if cmd == "identify":
            self._request_identify(cl, fields, req)
            return
        if cmd in ("sim_fault", "sim_param") and self.args.backend != "inprocess":
            self._reply(cl, {"ok": False, "cmd": cmd, "error": f"field 'cmd': {cmd} is only available with --backend inprocess"}, req)
            return
        token = 0
        if cmd == "jog" and fields.get("renew"):
            if not cl.jog_token:
                self._reply(cl, {"ok": False, "cmd": cmd, "error": "field 'renew': this connection has no continuous jog "
                                 "running (it ran out, was stopped or ended, or another connection started it): "
                                 "a renewal never starts motion, start a new jog"}, req)
                return
            token = cl.jog_token
        elif cmd == "jog_end":
            if not cl.jog_token:
                self._reply(cl, {"ok": False, "cmd": cmd, "error": "field 'cmd': jog_end: this connection has no "
                                 "continuous jog to end (only the connection that started a jog may end it; "
                                 "stop ends any motion)"}, req)
                return
            token = cl.jog_token
        self._send_child(P.CMD_CODES[cmd], cmd, fields, cl, req, token)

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
        rep["clients"] = len(self.clients)
        rep["results"] = {k: v for k, v in self.results.items()}
        if self.condition is not None:
            rep["condition"] = dict(self.condition.status(), store=dict(self.cond_store))
        else:
            rep["condition"] = {"enabled": False}
        run = self.ident["running"]
        rep["identify"] = {"running": None if run is None else {"recipe": run["path"],
                                                                "duration_s": round(run["stroke"].duration_s, 6)},
                           "count": self.ident["count"], "last": self.ident["last"]}
        cyc = self.cycle_active
        if cyc is not None:
            steps = cyc["recipe"].steps
            k = st.get("cycle_step")
            ph = st.get("cycle_phase")
            from presscontrol.cycle.sequencer import PHASE_NAMES

            rep["press_cycle"] = {"recipe": cyc["recipe"].name, "part_id": cyc["part_id"],
                            "running": st["state"] == "CYCLE",
                            "step": (steps[int(k)].name if k is not None and 0 <= int(k) < len(steps)
                                     else ("decompress (abort)" if k is not None and int(k) == -2 else None)),
                            "phase": PHASE_NAMES[int(ph)] if ph is not None and 0 <= int(ph) < len(PHASE_NAMES) else None}
        if self.rt_report:
            rt = self.rt_report.get("rt", {})
            rep["rt_setup"] = {k: (v.get("ok") if isinstance(v, dict) else v) for k, v in rt.items() if k != "kernel"}
        _status_extras(rep, self.cfg, self.ring)
        return rep

    def _reply(self, cl: Client | None, rep: dict, req) -> None:
        if self.metrics is not None:
            self.metrics.on_reply(req, rep)
        if cl is None or cl.closed:
            return
        if isinstance(req, dict) and "id" in req and isinstance(req["id"], (str, int)) and not isinstance(req["id"], bool):
            if not isinstance(req["id"], str) or len(req["id"]) <= P.MAX_ID:
                rep["id"] = req["id"]
        cl.out += (json.dumps(rep, default=str) + "\n").encode()
        self._flush(cl)

    def _flush(self, cl: Client) -> None:
        try:
            while cl.out:
                n = cl.sock.send(cl.out)
                if n <= 0:
                    break
                del cl.out[:n]
                cl.out_since = time.monotonic()
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            cl.out.clear()
            self._close_client(cl)
            return
        if not cl.out:
            cl.out_since = None
        elif cl.out_since is None:
            cl.out_since = time.monotonic()
        if len(cl.out) < self.out_max and cl.buf.find(b"\n") >= 0 and not cl.discarding:
            self.backlog.add(cl)
        self._interest(cl)

    # ------------------------------------------------------------------ stop
    def _begin_stop(self, why: str) -> None:
        self.stopping = True
        self.notifier.notify("STOPPING=1", "STATUS=stopping")
        self.log.info("stopping", why=why)
        self.events.write("stopping", why=why)
        if self.child and self.child.poll() is None:
            self.child.send_signal(signal.SIGTERM)  # the loop finishes its cycle, writes safe outputs, exits

    def _release(self) -> None:
        if self.listener is not None:
            self.listener.close()
            self.listener = None
            self._unlink_socket()
        if self.lock_fd >= 0:
            os.close(self.lock_fd)  # (the lock file stays: removing it would race with the next daemon)
            self.lock_fd = -1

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
        if self.link is not None:  # (after a crash of the main loop) the child's last words: its BYE, rt_exited
            try:
                self._on_link()
            except Exception as exc:  # noqa: BLE001
                self.log.error("rt_link_unread", error=f"{type(exc).__name__}: {exc}"[:300])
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
            cl.closed = True
            try:
                cl.sock.close()
            except OSError:
                pass
        self._release()
        self.events.write("exit", code=self.exit_code)
        self.events.close()
        self.log.info("exit", code=self.exit_code)
        self.notifier.close()

    # ------------------------------------------------------------------ press cycles
    def _open_results(self) -> None:
        """The results database in the record directory (created if missing): its cycle counter for the
        status. A database that cannot be opened is reported, not fatal (the press still runs; each cycle's
        store is tried again and reported)."""
        if not self.args.record_dir:
            return
        from presscontrol.cycle.store import DB_NAME, ResultStore, StoreError

        path = Path(os.path.realpath(self.args.record_dir)) / DB_NAME
        self.results["db"] = str(path)
        try:
            with ResultStore(path) as st:
                self.results["next_cycle"] = st.next_cycle()
                for key in ("leakage", "friction_n"):
                    v = st.meta(f"condition.commissioning.{key}")
                    try:
                        self._cond_learned[key] = float(v) if v is not None else None
                    except ValueError:
                        self.log.warning("condition_meta_unreadable", key=key, value=v[:60])
        except StoreError as exc:
            self.results["error"] = str(exc)
            self.log.error("results_unavailable", error=str(exc))
            self.events.write("results_unavailable", error=str(exc))

    def _recipe_path(self, cl, fields, req, cmd: str, what: str, sender: str) -> str | None:
        """The recipe path of a ``cycle``/``identify`` request, or None (refused: no record directory, or a
        relative path)."""
        if not self.args.record_dir:
            self._bad(cl, f"field 'cmd': {cmd} needs pressd --record-dir (where {what})", None, req, cmd)
            return None
        path = fields["recipe"]
        if not os.path.isabs(path):
            self._bad(cl, f"field 'recipe': {P.show(path)} is not an absolute path ({sender} sends one)", None, req, cmd)
            return None
        return path

    def _fits_link(self, cl, obj, req, cmd: str, code: int) -> bool:
        """A validated recipe/stroke that fits one RT-link record (MAX_CYCLE_RECORD); else refused naming
        'recipe' (never the ValueError of encode_cycle out of the request handler, which ends the daemon)."""
        try:
            P.encode_cycle(0, obj, 0.0, code=code)
        except ValueError as exc:
            self._bad(cl, f"field 'recipe': {exc}", None, req, cmd)
            return False
        return True

    def _request_cycle(self, cl, fields, req) -> None:
        from presscontrol.cycle.recipe import load_recipe
        from presscontrol.errors import PressControlError

        path = self._recipe_path(cl, fields, req, "cycle", "each part's result is stored", "pressctl cycle")
        if path is None:
            return
        try:
            recipe = load_recipe(path, self.cfg)  # the relief setting: the daemon's press configuration's
        except (PressControlError, OSError, ValueError) as exc:
            self._bad(cl, f"field 'recipe': {exc}"[:2000], None, req, "cycle")
            return
        if not self._fits_link(cl, recipe, req, "cycle", P.C_CYCLE):
            return
        rid = self._send_child(P.C_CYCLE, "cycle", fields, cl, req, recipe=recipe)
        if rid:
            self.cycle_req[rid] = {"recipe": recipe, "path": path, "part_id": fields.get("part_id")}

    def _on_result(self, raw: bytes) -> None:
        try:
            res = json.loads(raw)
            if not isinstance(res, dict):
                raise ValueError("not an object")
        except ValueError as exc:
            self.log.error("cycle_result_unreadable", error=str(exc))
            self.events.write("cycle_result_unreadable", error=str(exc))
            return
        if res.get("kind") == "identify":
            self._on_ident_result(res)
            return
        cyc = self.cycle_active
        self.log.info("cycle_ended", recipe=res.get("recipe"), nok_reason=res.get("nok_reason") or None,
                      peak_force_n=(res.get("values") or {}).get("peak_force_n"))
        if cyc is None or cyc["recipe"].name != res.get("recipe"):
            self.events.write("cycle_result_orphan", result=res)
            return
        self._jobs.put(("result", {"res": res, "cycle": cyc}, None, None, None))

    # ------------------------------------------------------------------ the identification stroke
    def _request_identify(self, cl, fields, req) -> None:
        """``identify``: the stroke recipe read and checked here against the daemon's press configuration (the
        window inside the soft limits, the speed per volt; a ConfigError names the key), and against the ring
        (the capture must hold the whole stroke); pickled to the RT child, which runs it open loop."""
        from presscontrol.errors import PressControlError
        from presscontrol.ident.stroke import load_stroke

        path = self._recipe_path(cl, fields, req, "identify", "the stroke's record is written",
                                 "pressctl identify --stroke")
        if path is None:
            return
        if self.ring is None:
            self._bad(cl, "field 'cmd': identify needs the RT child's shared ring (the stroke is recorded there); "
                          "it is unavailable (see the journal: capture_unavailable)", None, req, "identify")
            return
        try:
            stroke = load_stroke(path, self.cfg)
        except (PressControlError, OSError, ValueError) as exc:
            self._bad(cl, f"field 'recipe': {exc}"[:2000], None, req, "identify")
            return
        need = stroke.duration_s + IDENT_MARGIN_S
        if need > self.ring.capacity_s * IDENT_RING_SHARE:
            self._bad(cl, f"field 'recipe': the stroke lasts {stroke.duration_s:g} s; the per-cycle ring holds "
                          f"{self.ring.capacity_s:g} s (service.capture_ring_s): at least {need / IDENT_RING_SHARE:.4g} s "
                          f"are needed to record it whole", None, req, "identify")
            return
        if self.ident["running"] is not None:
            self._reply(cl, {"ok": False, "cmd": "identify", "error": "an identification stroke is running"}, req)
            return
        if not self._fits_link(cl, stroke, req, "identify", P.C_IDENTIFY):  # (a 1000-chirp stroke is 65 kB)
            return
        rid = self._send_child(P.C_IDENTIFY, "identify", fields, cl, req, stroke=stroke)
        if rid:
            self.ident_req[rid] = {"stroke": stroke, "path": path, "wall": time.time()}

    def _on_ident_result(self, res: dict) -> None:
        run = self.ident["running"]
        self.ident["running"] = None
        self.log.info("identify_ended", done=res.get("done"), reason=res.get("reason") or None,
                      t_start_s=res.get("t_start_s"), t_end_s=res.get("t_end_s"))
        if run is None:
            self.events.write("identify_result_orphan", result=res)
            return
        path = Path(os.path.realpath(self.args.record_dir)) / f"identify-{CAP.stamp(run['wall'])}.csv"
        self._jobs.put(("identify", {"res": res, "run": run}, path, None, None))

    def _write_ident(self, info: dict, path: Path) -> dict:
        """(capture worker thread) The stroke's rows from the ring: from ``IDENT_PRE_S`` before its start to its
        end, every column the loop records (``pressctl identify --csv`` reads t_s, u_v, x1_m, p1_pa, p2_pa)."""
        res, run = info["res"], info["run"]
        out = {"kind": "identify", "path": str(path), "done": bool(res.get("done")), "reason": res.get("reason") or "",
               "recipe": run["path"], "n": res.get("n")}
        ring = self.ring
        if ring is None:
            raise OSError("the shared ring is gone")
        t0, t1 = float(res["t_start_s"]) - IDENT_PRE_S, float(res["t_end_s"])
        n = int((ring.newest_t_s() - t0) * ring.rate_hz) + 100
        rows = ring.view.snapshot(last=n)[1]
        tt = rows[:, ring.view.index["t_s"]]
        rows = rows[(tt >= t0 - 1e-9) & (tt <= t1 + 1e-9)]
        out["truncated"] = ident_record_truncated(rows[0, ring.view.index["t_s"]] if rows.shape[0] else None, t0,
                                                  ring.rate_hz)
        CAP.write_rows(path, ring.columns, rows)
        out.update(CAP.summary(rows, ring))
        out["removed"] = CAP.prune(path.parent, int(self.sp.capture_keep))
        return out

    def _on_ident_done(self, res: dict) -> None:
        self.ident["count"] += 1
        res = {k: v for k, v in res.items() if k != "removed"}
        self.ident["last"] = res
        if res.get("error"):
            self.log.error("identify_capture_failed", **res)
            self.events.write("identify_capture_failed", **res)
        else:
            self.log.info("identify_captured", **res)
            self.events.write("identify_captured", **res)

    def _store_result(self, info: dict) -> dict:
        """(capture worker thread) The part's record from the result datagram and the ring's curve, stored."""
        from presscontrol.cycle.result import part_record
        from presscontrol.cycle.store import ResultStore, StoreError

        res, cyc = info["res"], info["cycle"]
        recipe = cyc["recipe"]
        t0, t1 = float(res["t_start_s"]), float(res["t_end_s"])
        t = x = f = st = ()
        truncated = True
        cond = None
        ring = self.ring
        if ring is not None:
            rate = ring.rate_hz
            n = int((ring.newest_t_s() - t0) * rate) + 100
            rows = ring.view.snapshot(last=n)[1]
            cols = ring.view.index
            if rows.shape[0]:
                tt = rows[:, cols["t_s"]]
                m = (tt >= t0 - 1e-9) & (tt <= t1 + 1e-9) & (rows[:, cols["enabled"]] > 0.5) \
                    if "enabled" in cols else (tt >= t0 - 1e-9) & (tt <= t1 + 1e-9)
                cond = self._cycle_condition(cols, rows[m])
                sel = rows[m][:: int(recipe.curve_every_cycles)]
                cap = int(recipe.curve_max_points)
                truncated = bool(tt[0] > t0 + 1.5 / rate) or sel.shape[0] > cap
                sel = sel[:cap]
                t = sel[:, cols["t_s"]].tolist()
                x = sel[:, cols["x1_m"]].tolist()
                f = sel[:, cols["force_n"]].tolist()
                nsteps = len(recipe.steps)
                st = [int(k) if 0 <= k < nsteps else -1 for k in sel[:, cols["cycle_step"]].tolist()]
        part = part_record(recipe, res["values"], res["nok_reason"], bool(res["done"]), res["steps"], t, x, f, st,
                           truncated)
        out = {"kind": "result", "recipe": recipe.name, "part_id": cyc["part_id"], "result": part["result"],
               "nok_reason": part["nok_reason"], "peak_force_n": part["values"].get("peak_force_n"),
               "curve_points": len(t), "curve_truncated": truncated}
        try:
            with ResultStore(self.results["db"]) as db:
                out["cycle"] = db.add(part, source="pressd", part_id=cyc["part_id"])
                out["next_cycle"] = db.next_cycle()
                if cond is not None:
                    db.add_condition(dict(cond, kind="cycle", cycle=out["cycle"], t_s=t1))
        except StoreError as exc:
            out["error"] = str(exc)
        return out

    def _cycle_condition(self, cols, rows) -> dict | None:
        """(capture worker thread) The part cycle's condition estimates (leakage from its final rest, friction
        from its steady strokes down and up; presscontrol.ident.monitor.cycle_estimates), recorded per part;
        the trend and its warnings are of the interval rows."""
        cp = getattr(self.cfg, "condition", None)
        if cp is None or not cp.enabled or rows.shape[0] < 20:
            return None
        from presscontrol.hydraulics import HydraulicModel
        from presscontrol.ident.monitor import MonitorParams, cycle_estimates

        names = [None] * len(cols)
        for k, i in cols.items():
            names[i] = k
        try:
            est = cycle_estimates(names, rows, HydraulicModel(self.cfg.press), MonitorParams(
                rest_s=max(cp.rest_window_s, 0.01), rest_speed_mps=cp.rest_speed_mps,
                move_speed_min_mps=cp.move_speed_min_mps, move_settle_s=cp.move_settle_s),
                cp.valve_gain_a_factor, cp.valve_gain_b_factor, cp.valve_overlap_v)
        except (KeyError, ValueError, np.linalg.LinAlgError):
            return None
        tr, warnings = self._cond_snapshot  # (one tuple, replaced whole by the main thread)
        return {"leakage": est["leakage"], "friction_n": est["friction_n"], "leakage_trend": tr.get("leakage"),
                "friction_trend": tr.get("friction_n"), "warnings": warnings}

    def _on_result_done(self, res: dict) -> None:
        err = res.get("error")
        if err:
            self.results["failed"] += 1
            self.results["error"] = err
            self.results["last"] = {k: res.get(k) for k in ("recipe", "part_id", "result", "nok_reason", "peak_force_n")}
            self.results["last"]["stored"] = False
            self.log.error("results_store_failed", **res)
            self.events.write("results_store_failed", **res)
            return
        self.results["stored"] += 1
        self.results["error"] = None
        self.results["next_cycle"] = res.get("next_cycle")
        self.results["last"] = {k: res.get(k) for k in ("cycle", "recipe", "part_id", "result", "nok_reason",
                                                          "peak_force_n", "curve_points")}
        self.results["last"]["stored"] = True
        self.log.info("part_stored", **res)
        self.events.write("part_stored", **res)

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
        self._start_condition()

    # ------------------------------------------------------------------ condition monitoring
    def _start_condition(self) -> None:
        """The condition tracker on the ring (``condition.enabled``); its rows go to the results database."""
        cp = getattr(self.cfg, "condition", None)
        if cp is None or not cp.enabled or self.ring is None:
            return
        from presscontrol.ident.condition import ConditionTracker

        learned = {k: v for k, v in self._cond_learned.items() if v is not None}
        self.condition = ConditionTracker(cp, self.cfg.press, self.ring.rate_hz, learned)
        missing = [c for c in ConditionTracker.NEEDED if c not in self.ring.view.index]
        info = {"interval_s": cp.interval_s, "commissioning": self.condition.commissioning,
                "source": self.condition.source}
        if missing:
            info["missing_columns"] = missing
        self.log.info("condition_monitoring", **info)
        self.events.write("condition_monitoring", **info)

    def _condition_tick(self) -> None:
        busy = self._cond_busy
        st = self.status or {}
        self._cond_busy = st.get("state") not in ("HOLDING", "MOVING", "JOGGING", "STOPPING", "CYCLE")
        for row in self.condition.tick(self.ring.view, busy):
            self._condition_row(row)

    def _condition_row(self, row: dict) -> None:
        """One condition row: its warnings to the journal and the event log, the metrics, the database."""
        for w in row.get("warnings_raised", ()):
            self.log.warning("condition_warning", **w, kind=row.get("kind"), t_s=row.get("t_s"))
            self.events.write("condition_warning", **w, kind=row.get("kind"), t_s=row.get("t_s"))
        for name in row.get("warnings_cleared", ()):
            self.log.info("condition_warning_cleared", name=name, t_s=row.get("t_s"))
            self.events.write("condition_warning_cleared", name=name, t_s=row.get("t_s"))
        for key, v in (row.get("learned") or {}).items():
            self.log.info("condition_commissioning_learned", key=key, value=v)
            self.events.write("condition_commissioning_learned", key=key, value=v)
        status = self.condition.status()
        self._cond_snapshot = (status["trend"], [w["name"] for w in status["warnings"]])
        if self.metrics is not None:
            self.metrics.on_condition(status)
        if self.results["db"]:
            self._jobs.put(("condition", row, None, None, None))

    def _store_condition(self, row: dict) -> dict:
        """(capture worker thread) One condition row (and learned commissioning values) into the database."""
        from presscontrol.cycle.store import ResultStore, StoreError

        out = {"kind": "condition"}
        try:
            with ResultStore(self.results["db"]) as db:
                out["id"] = db.add_condition(row)
                for key, v in (row.get("learned") or {}).items():
                    db.set_meta(f"condition.commissioning.{key}", repr(float(v)))
        except StoreError as exc:
            out["error"] = str(exc)
        return out

    def _on_condition_done(self, res: dict) -> None:
        err = res.get("error")
        if err:
            self.cond_store["failed"] += 1
            if self.cond_store["error"] != err:
                self.log.error("condition_store_failed", error=err)
                self.events.write("condition_store_failed", error=err)
            self.cond_store["error"] = err
        else:
            self.cond_store["stored"] += 1
            self.cond_store["error"] = None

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
                path = Path(os.path.realpath(self.args.record_dir)) / CAP.capture_name(fc["wall"], "+".join(fc["faults"]))
                self._jobs.put(("fault", fc, path, None, None))
            else:
                keep.append(fc)
        self.fault_captures = keep

    def _request_capture(self, cl, fields, req) -> None:
        try:
            seconds, path = CAP.check_request(fields, self.ring, self.args.record_dir,
                                              min_s=1.0 / float(self.cfg.loop.rate_hz))
        except CAP.CaptureError as exc:
            self._bad(cl, str(exc), None, req, "capture")
            return
        self._jobs.put(("ondemand", {"seconds": seconds}, path, cl, req))

    def _capture_worker(self) -> None:
        """The one capture thread: snapshot the ring, write the CSV, prune; results back via a queue."""
        while True:
            job = self._jobs.get()
            if job is None:
                return
            kind, info, path, cl, req = job
            if kind == "condition":
                try:
                    res = self._store_condition(info)
                except Exception as exc:  # noqa: BLE001 - reported, never fatal
                    res = {"kind": "condition", "error": f"{type(exc).__name__}: {exc}"[:1000]}
                self._post(res)
                continue
            if kind == "identify":
                try:
                    res = self._write_ident(info, path)
                except Exception as exc:  # noqa: BLE001 - reported, never fatal (the stroke has ended, holding)
                    res = {"kind": "identify", "path": str(path), "done": bool(info["res"].get("done")),
                           "reason": info["res"].get("reason") or "", "error": f"{type(exc).__name__}: {exc}"[:1000]}
                self._post(res)
                continue
            if kind == "result":
                try:
                    res = self._store_result(info)
                except Exception as exc:  # noqa: BLE001 - reported, never fatal (the cycle has ended safe)
                    r = info["res"]
                    res = {"kind": "result", "recipe": r.get("recipe"), "part_id": info["cycle"]["part_id"],
                           "result": "nok" if r.get("nok_reason") else None, "nok_reason": r.get("nok_reason"),
                           "peak_force_n": (r.get("values") or {}).get("peak_force_n"),
                           "error": f"{type(exc).__name__}: {exc}"[:1000]}
                self._post(res)
                continue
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
                path = base = Path(path)
                for k in range(2, 100):  # a fault capture of the same name (same ms, same faults): -2, -3, ...
                    try:
                        CAP.write_rows(path, ring.columns, rows)
                        break
                    except FileExistsError:
                        if kind != "fault":
                            raise FileExistsError(f"{path.name} already exists (a capture never overwrites a file)") from None
                        path = base.with_name(f"{base.name[:-4]}-{k}.csv")
                res["path"] = str(path)
                res["removed"] = CAP.prune(path.parent, int(self.sp.capture_keep))
            except Exception as exc:  # noqa: BLE001 - reported, never fatal
                res["error"] = f"{type(exc).__name__}: {exc}"
            self._done.put(res)
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def _post(self, res: dict) -> None:
        """(capture worker thread) A result without a client to answer, back to the main loop."""
        res.update(cl=None, req=None)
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
            if res.get("kind") == "result":
                self._on_result_done(res)
                continue
            if res.get("kind") == "identify":
                self._on_ident_done(res)
                continue
            if res.get("kind") == "condition":
                self._on_condition_done(res)
                continue
            err = res.get("error")
            if err:
                self.log.error("capture_failed", **res)
                self.events.write("capture_failed", **res)
                rep = {"ok": False, "cmd": "capture", "error": f"field 'out': {res['path']}: {err}"}
            else:
                self.log.info("capture_written", **res)
                self.events.write("capture_written", **res)
                rep = {"ok": True, "cmd": "capture", **{k: v for k, v in res.items() if k != "removed"}}
            if cl is not None and not cl.closed:
                self._reply(cl, rep, req)
