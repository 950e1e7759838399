"""Load the daemon's configuration: the press configuration, whose ``service:`` section holds the daemon's
settings (:class:`~presscontrol.service.params.ServiceParams`), and pressd's start-up checks of its
command-line paths; a mistake names the key path (or option), the value and what was expected.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from presscontrol.config import environment_problems, load_press_config
from presscontrol.errors import ConfigError

#: the longest AF_UNIX socket path (sun_path is 108 bytes with the terminating NUL)
MAX_SOCKET_PATH_BYTES = 107


def load_daemon_config(path, backend: str | None = None):
    """(PressConfig, ServiceParams) from ``path``; ConfigError naming the file and key on any problem. With
    ``backend`` (pressd's start-up) also what the file names outside itself: the socket group and, for the
    'can' backend, the frame map (:func:`presscontrol.config.environment_problems`)."""
    cfg = load_press_config(path)
    if backend is not None:
        problems = environment_problems(cfg, path, frame_map=backend == "can")
        if problems:
            raise ConfigError(problems, source=str(path))
    return cfg, cfg.service


def startup_problems(socket_path, record_dir=None) -> list:
    """pressd's command-line paths, checked before anything is created: the operator socket's path (short
    enough for AF_UNIX, in a writable directory, not over an existing file that is not a socket) and the
    record directory (a writable directory, or one that can be created)."""
    out = []
    sp = Path(socket_path)
    if len(os.fsencode(str(sp))) > MAX_SOCKET_PATH_BYTES:
        out.append(("--socket", str(sp), f"a path of at most {MAX_SOCKET_PATH_BYTES} bytes (AF_UNIX; it has {len(os.fsencode(str(sp)))})"))
    parent = sp.parent
    if not parent.is_dir():
        out.append(("--socket", str(sp), f"a path in an existing directory ({parent} is not one)"))
    elif not os.access(parent, os.W_OK | os.X_OK):
        out.append(("--socket", str(sp), f"a path in a directory the daemon may write ({parent} is not writable)"))
    try:
        st = os.lstat(sp)
    except OSError:
        pass
    else:
        if not stat.S_ISSOCK(st.st_mode):
            out.append(("--socket", str(sp), "a path that is free or a socket (it exists and is not a socket: it is never removed)"))
    if record_dir:
        rd = Path(record_dir)
        probe = rd
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if probe.exists() and not probe.is_dir():
            out.append(("--record-dir", str(rd), f"a directory ({probe} is not one)"))
        elif not os.access(probe, os.W_OK | os.X_OK):
            out.append(("--record-dir", str(rd), f"a directory the daemon may write ({probe} is not writable)"))
    return out


def limits_of(cfg, sp):
    """The request limits (soft limits from the stroke and the margin)."""
    from presscontrol.service.protocol import Limits

    stroke = float(cfg.press.stroke_m)
    return Limits(
        soft_min_m=sp.soft_limit_margin_m,
        soft_max_m=stroke - sp.soft_limit_margin_m,
        move_speed_max_mps=sp.move_speed_max_mps,
        jog_speed_max_mps=sp.jog_speed_max_mps,
        jog_lease_s=sp.jog_lease_s,
        jog_lease_max_s=sp.jog_lease_max_s,
        stroke_m=stroke,
        sim_faults=_sim_faults(),
    )


def _sim_faults():
    from presscontrol.sim.sensors import FAULTS

    return tuple(sorted(FAULTS))
