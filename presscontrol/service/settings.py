"""Load the daemon's configuration: the press configuration plus its optional ``service:`` section.

Until ``config.py`` knows the ``service:`` section (ask: ``_optional_section("presscontrol.service.params",
"ServiceParams")``), the daemon takes it out of the mapping itself and validates both parts with the same
declaration mechanism, so a mistake names the key path, the value and what was expected.
"""

from __future__ import annotations

from presscontrol.config import PressConfig, read_yaml
from presscontrol.errors import ConfigError
from presscontrol.params import from_mapping
from presscontrol.service.params import ServiceParams


def load_daemon_config(path):
    """(PressConfig, ServiceParams) from ``path``; ConfigError naming the file and key on any problem."""
    data = dict(read_yaml(path))
    svc = data.pop("service", None) or {}
    problems = []
    if "service" in {f for f in getattr(PressConfig, "__dataclass_fields__", {})}:
        data["service"] = svc  # config.py already declares it
    try:
        cfg = from_mapping(PressConfig, data)
    except ConfigError as exc:
        problems.extend(exc.problems)
        cfg = None
    try:
        sp = getattr(cfg, "service", None) if cfg is not None and hasattr(cfg, "service") else from_mapping(ServiceParams, svc, "service")
    except ConfigError as exc:
        problems.extend(exc.problems)
        sp = None
    if problems:
        raise ConfigError(problems, source=str(path))
    return cfg, sp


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
    try:
        from presscontrol.sim.sensors import FAULTS
    except ImportError:  # pragma: no cover
        return ()
    return tuple(sorted(FAULTS))
