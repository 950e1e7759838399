"""Load the daemon's configuration: the press configuration, whose ``service:`` section holds the daemon's
settings (:class:`~presscontrol.service.params.ServiceParams`); a mistake names the key path (or option), the value and what was expected.
"""

from __future__ import annotations

from presscontrol.config import environment_problems, load_press_config
from presscontrol.errors import ConfigError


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


def check_service(sp) -> None:
    """The service settings that must agree with each other (a minimum not above its maximum, the default
    jog lease within the allowed leases); ConfigError naming the key and the value otherwise."""
    from presscontrol.errors import ConfigError

    problems = []
    for lo, hi in (("move_speed_min_mps", "move_speed_max_mps"), ("jog_speed_min_mps", "jog_speed_max_mps"),
                   ("jog_lease_min_s", "jog_lease_s"), ("jog_lease_s", "jog_lease_max_s")):
        if getattr(sp, lo) > getattr(sp, hi):
            problems.append((f"service.{lo}", getattr(sp, lo), f"at most service.{hi} ({getattr(sp, hi):g})"))
    if problems:
        raise ConfigError(problems)


def limits_of(cfg, sp):
    """The request limits (soft limits from the stroke and the margin)."""
    from presscontrol.service.protocol import Limits

    check_service(sp)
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
        move_speed_min_mps=sp.move_speed_min_mps,
        jog_speed_min_mps=sp.jog_speed_min_mps,
        jog_distance_min_m=sp.jog_distance_min_m,
        jog_lease_min_s=sp.jog_lease_min_s,
    )


def _sim_faults():
    from presscontrol.sim.sensors import FAULTS

    return tuple(sorted(FAULTS))
