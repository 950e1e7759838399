"""Argument types shared by several ``pressctl`` subcommands (argparse turns their errors into exit 2)."""

from __future__ import annotations

import argparse
import math


def positive_seconds(text: str) -> float:
    """A duration in seconds: a positive, finite number."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a positive number of seconds") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a positive, finite number of seconds")
    return v


def controller_problems(names, option: str = "--controller") -> list:
    """(option, name, expected) for every name that is not a registered controller."""
    from presscontrol.control.pipeline import CONTROLLERS

    return [(option, n, "one of " + ", ".join(CONTROLLERS)) for n in names if n not in CONTROLLERS]


def output_file_problems(option: str, value) -> list:
    """(option, value, expected) if ``value`` (None: not given) cannot be written as a file."""
    from pathlib import Path

    if value is None:
        return []
    p = Path(value)
    if p.is_dir():
        return [(option, value, "a file name (this is a directory)")]
    if not p.parent.is_dir():
        return [(option, value, f"a file in an existing directory ({p.parent} is not one)")]
    return []
