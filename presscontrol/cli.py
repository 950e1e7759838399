"""``pressctl``: everything a person types.

Exit status: 0 success; 1 the job ran and failed (e.g. a benchmark floor, a fault); 2 bad input (a usage
error, a configuration error naming the key, value and what was expected); 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from presscontrol import __version__
from presscontrol.commands import COMMANDS
from presscontrol.errors import PressControlError

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: exit 2 with the message
        self.print_usage(sys.stderr)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pressctl", description="Control, simulate and test the hydraulic press axis.")
    parser.add_argument("--version", action="version", version=f"presscontrol {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"presscontrol.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = int(args.func(args) or 0)
        sys.stdout.flush()  # here, not at exit: a reader gone away is handled below, not as a traceback
        return rc
    except PressControlError as exc:
        print(f"pressctl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"pressctl {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _stdout_closed()


def _stdout_closed() -> int:
    """The reader of our output went away (``pressctl status | head``): no traceback, and none from the
    interpreter's final flush either; exit 141 (128 + SIGPIPE), as a command killed by SIGPIPE does."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


if __name__ == "__main__":
    sys.exit(main())
