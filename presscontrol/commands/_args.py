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
