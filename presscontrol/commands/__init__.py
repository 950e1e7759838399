"""``pressctl`` subcommands, one module each.

Every module defines ``add_parser(subparsers)`` which adds its subparser and sets ``func`` (a callable taking
the parsed ``argparse.Namespace`` and returning the exit status). Modules import heavy dependencies inside
``func`` so that ``pressctl --help`` stays fast.
"""

# order shown in `pressctl --help`; "operator" adds the daemon commands (status, enable, disable, start, stop, jog, reset)
COMMANDS = ("config", "sim", "compare", "tune", "robustness", "run", "latency", "plant", "can", "dbc", "operator",
            "results", "identify", "install", "plot", "watch")
