"""Errors raised for bad input from outside (config files, CLI arguments, frames, socket messages).

Every such error names *where* (a key path such as ``press.mass_kg`` or ``loads[1].force_n``), *what value*
was found and *what was expected*, so that a maintenance engineer can fix the file without reading code.
"""

from __future__ import annotations

import reprlib


class PressControlError(Exception):
    """Base class of the project's own errors."""


class ConfigError(PressControlError):
    """One or more problems found while loading or validating a configuration.

    ``problems`` is a list of ``(path, value, expected)`` triples; ``str(err)`` gives one line per problem.
    """

    def __init__(self, problems, source: str | None = None):
        if isinstance(problems, tuple) and len(problems) == 3 and isinstance(problems[0], str):
            problems = [problems]
        self.problems = list(problems)
        self.source = source
        super().__init__(self.format())

    def format(self) -> str:
        prefix = f"{self.source}: " if self.source else ""
        lines = []
        for path, value, expected in self.problems:
            where = path if len(path) <= MAX_PATH else path[:MAX_PATH - 3] + "..."
            said = expected if len(expected) <= MAX_EXPECTED else expected[:MAX_EXPECTED - 3] + "..."
            lines.append(f"{prefix}{where or '<top>'}: got {show_value(value)}, expected {said}")
        return "\n".join(lines)


class _Missing:
    def __repr__(self) -> str:
        return "nothing (key missing)"


MISSING = _Missing()


def join_path(path: str, key) -> str:
    """The key path of ``key`` inside ``path``: ``a.b``, ``a[1]``."""
    if isinstance(key, int) and not isinstance(key, bool):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


class _BoundedRepr(reprlib.Repr):
    """repr() that looks at a bounded part of a value, however large or deeply nested it is (a value from a
    file may be an expanded alias bomb or a 5000-digit integer): a few items per level, a few levels."""

    def __init__(self):
        super().__init__()
        self.maxlevel, self.maxlist, self.maxtuple, self.maxdict, self.maxset = 3, 5, 5, 5, 5
        self.maxstring, self.maxother, self.maxlong = 70, 70, 40

    def repr_int(self, x, level):
        if x.bit_length() > 128:  # repr() of a huge int is slow and may be refused (sys.int_info)
            return f"<an integer of about {int(x.bit_length() * 0.30103) + 1} digits>"
        return super().repr_int(x, level)


_repr = _BoundedRepr().repr
#: the longest value, key path and expectation shown in one problem line (they may quote the input)
MAX_SHOWN = 80
MAX_PATH = 160
MAX_EXPECTED = 480


def show_value(value) -> str:
    """The value as shown in an error: bounded work, at most MAX_SHOWN characters."""
    if value is MISSING:
        return "nothing (key missing)"
    try:
        text = _repr(value)
    except Exception:  # noqa: BLE001 - a value's own __repr__ must not turn an error into a crash
        text = f"<a {type(value).__name__}>"
    return text if len(text) <= MAX_SHOWN else text[:MAX_SHOWN - 3] + "..."

_show = show_value
