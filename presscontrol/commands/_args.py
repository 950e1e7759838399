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


#: the ``--controller`` help's pointer to the registered names (importing the registry at parser build time
#: would slow every ``pressctl`` call; the error on a bad name lists them)
CONTROLLER_HELP = "a registered controller (pressctl config controllers lists them)"


def controller_problems(names, option: str = "--controller", extra: tuple = (), force: bool = False) -> list:
    """(option, name, expected) for every name that is not a registered controller (``force``: one with force
    control, for a press cycle) nor one of ``extra``: the expected text lists the registered names
    (:mod:`presscontrol.control.registry`)."""
    from presscontrol.control import registry

    return registry.problems(names, option, force=force, extra=extra)


def output_file_problems(option: str, value) -> list:
    """(option, value, expected) if ``value`` (None: not given) cannot be written as a file
    (:func:`output_file`'s checks, collected instead of raised)."""
    from presscontrol.errors import ConfigError

    if value is None:
        return []
    try:
        output_file(option, value)
    except ConfigError as exc:
        return list(exc.problems)
    return []


def output_file(flag: str, value, suffix: str | None = None, not_same_as=()):
    """An output file named on the command line, checked before anything runs (ConfigError naming the flag,
    exit 2): in an existing directory; not a directory, a symbolic link (it would write through to wherever the
    link points), or an existing device, pipe or socket; not one of ``not_same_as`` (an input of the same run,
    e.g. the database being read); with ``suffix`` if given. Write it with :func:`write_replacing`."""
    import os
    import stat
    from pathlib import Path

    from presscontrol.errors import ConfigError

    p = Path(value)
    try:
        os.lstat(p)
    except (FileNotFoundError, NotADirectoryError):
        pass
    except (OSError, ValueError) as exc:  # a name too long (pathlib's is_symlink/is_dir raise it), a NUL byte
        raise ConfigError([(flag, str(value), f"a usable file name ({getattr(exc, 'strerror', None) or exc})")]) from None
    if p.is_symlink():
        raise ConfigError([(flag, str(value), "a file name that is not a symbolic link (the output would be written "
                            f"through it to {os.readlink(p)})")])
    if p.is_dir():
        raise ConfigError([(flag, str(value), "a file name (this is a directory)")])
    if not p.parent.is_dir():
        raise ConfigError([(flag, str(value), f"a file in an existing directory ({p.parent} is not one)")])
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise ConfigError([(flag, str(value), f"a writable file name ({exc.strerror})")]) from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise ConfigError([(flag, str(value), "a regular file (this is a device, pipe or socket)")])
    for other in not_same_as:
        if other is not None and st is not None and Path(other).exists() and os.path.samefile(p, other):
            raise ConfigError([(flag, str(value), f"a file other than {other}, which this command reads")])
    if suffix and p.suffix.lower() != suffix:
        raise ConfigError([(flag, str(value), f"a {suffix} file name")])
    return p


def write_replacing(path, write) -> None:
    """Write ``path`` whole or not at all: ``write(tmp_path)`` writes a temporary file beside it, which then
    replaces ``path`` (an interrupted or failed write leaves the old file; a symbolic link put in its place
    since the check is replaced, not followed). OSError from ``write`` propagates after the cleanup."""
    import os
    import tempfile
    from pathlib import Path

    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
