"""Errors raised for bad input from outside (config files, CLI arguments, frames, socket messages).

Every such error names *where* (a key path such as ``press.mass_kg`` or ``loads[1].force_n``), *what value*
was found and *what was expected*, so that a maintenance engineer can fix the file without reading code.
"""

from __future__ import annotations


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
            lines.append(f"{prefix}{path or '<top>'}: got {_show(value)}, expected {expected}")
        return "\n".join(lines)


class _Missing:
    def __repr__(self) -> str:
        return "nothing (key missing)"


MISSING = _Missing()


def _show(value) -> str:
    if value is MISSING:
        return "nothing (key missing)"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."
