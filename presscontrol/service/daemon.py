"""``pressd``: the presscontrol daemon (the ``pressd`` console script).

Two processes (ARCHITECTURE rule 3): this one, the SUPERVISOR (operator socket, structured log to stderr
for journald, the event log, sd_notify), and the RT child (``presscontrol.service.rtchild``: the 1 kHz
loop in one Python thread), connected by a socketpair that the child polls without blocking each cycle.
The axis comes up DISABLED (valve null, holding valve closed). States and commands: docs/operating.md.

Exit status: 0 stopped by SIGTERM/SIGINT/SIGQUIT; 1 the RT child died or the supervisor failed (systemd's
Restart= brings the service back, disabled); 2 it could not start: bad configuration or arguments, another
pressd on the same socket, a socket path that is taken or too long, an unknown group, a record directory
it cannot write, an unwritable stderr (one line naming the cause, never a traceback).
"""

from __future__ import annotations

import argparse
import os
import sys

DEFAULT_SOCKET = "/run/presscontrol/pressd.sock"


def build_parser() -> argparse.ArgumentParser:
    from presscontrol import __version__

    p = argparse.ArgumentParser(prog="pressd", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"pressd (presscontrol) {__version__}")
    p.add_argument("--config", required=True, metavar="FILE", help="press configuration (YAML; optional 'service:' section)")
    from presscontrol.rt.backends import BACKENDS

    p.add_argument("--backend", choices=tuple(BACKENDS), default="can",
                   help="plant I/O (the backend registry, presscontrol/rt/backends.py): "
                        + "; ".join(f"'{n}' {d}" for n, (_, d) in BACKENDS.items()) + " ('inprocess' needs --scenario)")
    p.add_argument("--scenario", metavar="FILE", default=None, help="inprocess: which simulated press (a scenario file)")
    p.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET, help=f"operator socket (default {DEFAULT_SOCKET})")
    p.add_argument("--record-dir", metavar="DIR", default=None, help="where the event/fault log (events.jsonl) is kept")
    p.add_argument("--plant-clock", choices=("wall", "paced"), default="wall",
                   help="inprocess: 'wall' (default) the simulated press moves on through a stall of the loop under the "
                        "command last written, as a real one (a long stall latches LOOP_OVERRUN); 'paced' lock-step, "
                        "one sample per period of wall time, the loop in bus pacing on it (a stall stalls the press too: "
                        "reproducible physics on a loaded machine, as the HIL rig)")
    p.add_argument("--no-rt", action="store_true", help="request no real-time settings (SCHED_FIFO, mlockall, ...) in the RT child")
    p.add_argument("--metrics", metavar="LISTEN", default=None,
                   help="serve Prometheus/OpenMetrics on 127.0.0.1:PORT, [::1]:PORT or unix:/PATH (default: off; docs/metrics.md)")
    return p


def _preflight(args) -> None:
    """Start-up checks that need no configuration: StartupError (one line, exit 2) instead of a traceback."""
    from presscontrol.service.supervisor import SUN_PATH_MAX, StartupError

    n = len(os.fsencode(args.socket))
    if n > SUN_PATH_MAX:
        raise StartupError(f"--socket {args.socket[:60]}...: {n} bytes, a UNIX socket path has at most {SUN_PATH_MAX}")
    if args.record_dir:
        d = args.record_dir
        try:
            os.makedirs(d, exist_ok=True)
        except OSError as exc:
            raise StartupError(f"--record-dir {d}: cannot create it ({exc.strerror or exc})") from None
        if not os.path.isdir(d):
            raise StartupError(f"--record-dir {d}: not a directory")
        probe = os.path.join(d, f".pressd-probe-{os.getpid()}")
        try:
            fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise StartupError(f"--record-dir {d}: not writable ({exc.strerror or exc})") from None


def _stderr_broken(log_stream) -> str | None:
    """Why stderr (the journal) cannot be written, or None. A daemon without its log does not start."""
    if sys.stderr is None:
        return "stderr is closed"
    before = log_stream.failures
    log_stream.write("")
    try:
        os.fstat(sys.stderr.fileno())
        sys.stderr.flush()
    except (OSError, ValueError) as exc:
        return f"stderr is not usable ({exc})"
    return log_stream.last_error if log_stream.failures > before else None


def _say(text: str) -> None:
    """One line to stderr, or to stdout when stderr is what failed; nothing raises."""
    for stream in (sys.stderr, sys.stdout):
        if stream is None:
            continue
        try:
            stream.write(text + "\n")
            stream.flush()
            return
        except (OSError, ValueError):
            continue


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from presscontrol.errors import ConfigError
    from presscontrol.service.settings import limits_of, load_daemon_config
    from presscontrol.service.supervisor import EXIT_SETUP, LOG_STREAM, StartupError, Supervisor, group_id, make_logger

    log = make_logger()
    log.info("starting", pid=os.getpid(), socket=args.socket, backend=args.backend)
    broken = _stderr_broken(LOG_STREAM) if LOG_STREAM.failures == 0 else (LOG_STREAM.last_error or "stderr failed")
    if broken:
        _say(f"pressd: error: cannot write the log to stderr ({broken}); not starting")
        return EXIT_SETUP
    try:
        cfg, sp = load_daemon_config(args.config, backend=args.backend)
        limits = limits_of(cfg, sp)
        if args.metrics:
            from presscontrol.metrics import ListenError, parse_listen

            try:
                parse_listen(args.metrics)
                import prometheus_client  # noqa: F401
            except ListenError as exc:
                raise ConfigError([("--metrics", args.metrics, str(exc))]) from None
            except ImportError:
                raise ConfigError([("--metrics", args.metrics, "prometheus_client installed (pip install 'presscontrol[metrics]')")]) from None
        if args.backend == "inprocess":
            if not args.scenario:
                raise ConfigError([("--scenario", None, "a scenario file with --backend inprocess")])
            from presscontrol.config import load_scenario

            load_scenario(args.scenario)
        elif args.scenario:  # never let a simulated press be believed in front of a real one
            raise ConfigError([("--scenario", args.scenario, f"no scenario with --backend {args.backend}: a scenario "
                                f"picks the simulated press of --backend inprocess; {args.backend} is the press itself")])
        if args.backend == "canopen":  # the device configuration and its EDS files, checked before the RT child
            from presscontrol.devices.backend import open_backend

            open_backend(cfg, args.config)
    except ConfigError as exc:
        log.error("config_error", error=str(exc))
        _say(f"pressd: error: {exc}")
        return EXIT_SETUP
    try:
        _preflight(args)
        group_id(sp.socket_group, "socket_group")
        group_id(sp.control_group, "control_group")
        sup = Supervisor(args, cfg, sp, limits, log)
    except StartupError as exc:
        log.error("startup_error", error=str(exc))
        _say(f"pressd: error: {exc}")
        return EXIT_SETUP
    return sup.run()


if __name__ == "__main__":
    sys.exit(main())
