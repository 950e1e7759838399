"""``pressctl`` subcommands, one module each.

Every module defines ``add_parser(subparsers)`` which adds its subparser and sets ``func`` (a callable taking
the parsed ``argparse.Namespace`` and returning the exit status). Modules import heavy dependencies inside
``func`` so that ``pressctl --help`` stays fast.
"""

# order shown in `pressctl --help`
COMMANDS = ("config", "sim", "compare", "run", "latency", "plant", "dbc")
