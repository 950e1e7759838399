"""``pressd``: the presscontrol daemon (the ``pressd`` console script).

Two processes (ARCHITECTURE rule 3): this one, the SUPERVISOR (operator socket, structured log to stderr
for journald, the event log, sd_notify), and the RT child (``presscontrol.service.rtchild``: the 1 kHz
loop in one Python thread), connected by a socketpair that the child polls without blocking each cycle.
The axis comes up DISABLED (valve null, holding valve closed). States and commands: docs/operating.md.

Exit status: 0 stopped by SIGTERM/SIGINT; 1 the RT child died (systemd's Restart= brings the service back,
disabled); 2 bad configuration or arguments.
"""

from __future__ import annotations

import argparse
import sys

DEFAULT_SOCKET = "/run/presscontrol/pressd.sock"


def build_parser() -> argparse.ArgumentParser:
    from presscontrol import __version__

    p = argparse.ArgumentParser(prog="pressd", description=__doc__.split("\n\n")[0])
    p.add_argument("--version", action="version", version=f"pressd (presscontrol) {__version__}")
    p.add_argument("--config", required=True, metavar="FILE", help="press configuration (YAML; optional 'service:' section)")
    p.add_argument("--backend", choices=("can", "inprocess"), default="can",
                   help="plant I/O: 'can' (the press) or 'inprocess' (the simulated press, with --scenario)")
    p.add_argument("--scenario", metavar="FILE", default=None, help="inprocess: which simulated press (a scenario file)")
    p.add_argument("--socket", metavar="PATH", default=DEFAULT_SOCKET, help=f"operator socket (default {DEFAULT_SOCKET})")
    p.add_argument("--record-dir", metavar="DIR", default=None, help="where the event/fault log (events.jsonl) is kept")
    p.add_argument("--no-rt", action="store_true", help="request no real-time settings (SCHED_FIFO, mlockall, ...) in the RT child")
    p.add_argument("--metrics", metavar="LISTEN", default=None,
                   help="serve Prometheus/OpenMetrics on 127.0.0.1:PORT, [::1]:PORT or unix:/PATH (default: off; docs/metrics.md)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from presscontrol.errors import ConfigError
    from presscontrol.service.settings import limits_of, load_daemon_config
    from presscontrol.service.supervisor import EXIT_SETUP, Supervisor, make_logger

    log = make_logger()
    try:
        cfg, sp = load_daemon_config(args.config)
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
        else:
            try:
                import presscontrol.io.can  # noqa: F401
            except ImportError as exc:
                raise ConfigError([("--backend", "can", f"an installed CAN backend (presscontrol.io.can: {exc})")]) from None
    except ConfigError as exc:
        log.error("config_error", error=str(exc))
        print(f"pressd: error: {exc}", file=sys.stderr)
        return EXIT_SETUP
    return Supervisor(args, cfg, sp, limits_of(cfg, sp), log).run()


if __name__ == "__main__":
    sys.exit(main())
