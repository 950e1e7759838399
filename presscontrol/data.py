"""Files the package ships besides its code: configuration templates, systemd units, docs.

In a checkout they are at the top of the clone (``config/``, ``systemd/``, ``docs/``); an installed wheel
carries copies in ``presscontrol/_data/`` (the build step in setup.py). :func:`data_path` finds them in
either place, so ``pressctl latency`` and the default frame map work from an installed wheel as from a clone.
"""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent
#: where the shipped files are looked for, in order: the wheel's copy, then the checkout
ROOTS = (_PKG / "_data", _PKG.parent)
DATA_DIRS = ("config", "systemd", "docs")


def data_root() -> Path:
    """The directory holding ``config/``, ``systemd/`` and ``docs/`` (the wheel's copy, else the checkout)."""
    for r in ROOTS:
        if all((r / d).is_dir() for d in DATA_DIRS):
            return r
    raise FileNotFoundError("presscontrol's data files (config/, systemd/, docs/) are neither in "
                            f"{ROOTS[0]} (an installed wheel) nor in {ROOTS[1]} (a checkout)")


def data_path(rel: str) -> Path:
    """A shipped file by its repository path, e.g. ``config/press.yaml``. When neither place has the data
    the checkout's path is returned, so that the error the caller raises names a real-looking file."""
    for r in ROOTS:
        p = r / rel
        if p.exists():
            return p
    return ROOTS[-1] / rel
