"""The daemon's settings: the ``service:`` section of the press configuration.

Declared once with :func:`~presscontrol.params.param` (unit, default, range, description). The RT child copies
what it needs into plain attributes when it starts and never reads this record inside the cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

from presscontrol.params import param


@dataclass(frozen=True)
class ServiceParams:
    """pressd: operator limits (soft limits, move and jog speeds), the jog deadman lease, the status stream
    between the RT child and the supervisor, the watchdog's notion of a stalled loop, and the per-cycle capture."""

    soft_limit_margin_m: float = param(0.005, "m", "soft limits: moves and jogs stay within [margin, stroke - margin] of the stroke", 0.0, 1.0)
    move_speed_min_mps: float = param(1e-4, "m/s", "lowest speed an operator move may ask for (slower requests are refused: a move must end in a finite time)", 1e-6, 1.0)
    move_speed_max_mps: float = param(0.1, "m/s", "highest speed an operator move (pressctl start --speed) may ask for", 1e-4, 10.0)
    move_accel_mps2: float = param(0.5, "m/s^2", "acceleration limit of operator moves and of the controlled stop", 1e-3, 1000.0)
    move_jerk_mps3: float = param(10.0, "m/s^3", "jerk limit of operator moves and of the controlled stop", 1e-2, 1e6)
    jog_speed_min_mps: float = param(1e-4, "m/s", "lowest jog speed |v| a request may ask for", 1e-6, 1.0)
    jog_speed_max_mps: float = param(0.02, "m/s", "highest jog speed", 1e-4, 1.0)
    jog_distance_min_m: float = param(1e-5, "m", "shortest incremental jog (pressctl jog --distance)", 1e-7, 1.0)
    jog_accel_mps2: float = param(0.2, "m/s^2", "acceleration limit of a jog (start and stop)", 1e-3, 1000.0)
    jog_jerk_mps3: float = param(5.0, "m/s^3", "jerk limit of a jog (start and stop)", 1e-2, 1e6)
    jog_lease_s: float = param(0.2, "s", "deadman: a continuous jog stops (controlled) when not renewed within its lease; the default lease", 0.02, 2.0)
    jog_lease_min_s: float = param(0.02, "s", "shortest lease a jog request may carry", 0.005, 5.0)
    jog_lease_max_s: float = param(1.0, "s", "longest lease a jog request may carry", 0.02, 5.0)
    status_every_cycles: int = param(10, "cycles", "the RT child sends one status datagram to the supervisor every this many cycles (dropped if the socket is full)", 1, 10000)
    ready_after_cycles: int = param(20, "cycles", "READY=1 is sent to systemd once the RT child reports this many cycles", 1, 100000)
    stall_timeout_s: float = param(0.5, "s", "no status from the RT child for this long = a stalled loop: WATCHDOG=1 pings stop", 0.01, 60.0)
    command_timeout_s: float = param(1.0, "s", "longest wait for the RT child's answer to a command; a command the RT child reads later than half of this is refused there, never carried out", 0.01, 60.0)
    socket_mode: int = param(0o660, "-", "file mode of the operator socket, octal (0660 or 0o660: owner and group may connect; others may not)", 0o600, 0o777, octal=True)
    socket_group: str = param("", "-", "READ access: the group given to the operator socket; its members (and root and the daemon's user) may ask for status, checked by the daemon with SO_PEERCRED ('' = the daemon's group)")
    control_group: str = param("", "-", "CONTROL access: members of this group (and root and the daemon's user) may command the axis (enable, start, jog, stop, reset, capture, ...); checked by the daemon with SO_PEERCRED and SO_PEERGROUPS ('' = root and the daemon's user only)")
    max_clients: int = param(32, "connections", "most operator connections at once; at the limit the longest-idle one (never a running jog's) is closed for a new one", 1, 1000)
    client_buffer_bytes: int = param(262144, "bytes", "per connection: unsent replies beyond this stop the reading of its requests until the client reads", 4096, 16777216)
    client_timeout_s: float = param(30.0, "s", "a connection whose replies have waited unread this long is closed", 0.5, 3600.0)
    log_rate_per_s: float = param(20.0, "1/s", "bad requests and refused access are logged (journal and event log) at most this many per second; the rest are counted and the count logged", 0.1, 10000.0)
    event_log_max_bytes: int = param(16777216, "bytes", "the event log (events.jsonl) is rotated when it would grow beyond this", 65536, 1 << 40)
    event_log_keep: int = param(4, "files", "rotated event logs kept (events.jsonl.1 is the newest)", 1, 1000)
    capture_ring_s: float = param(30.0, "s", "per-cycle capture: the RT child records every cycle into a shared-memory ring of this many seconds (at the loop rate), which the supervisor reads for fault and on-demand captures; the longest pressctl capture", 1.0, 600.0)
    capture_pre_s: float = param(2.0, "s", "fault capture: cycles from this long before the latch of a fault", 0.0, 600.0)
    capture_post_s: float = param(0.5, "s", "fault capture: cycles up to this long after the latch (the file is written once the ring holds them: the post-trigger delay)", 0.0, 600.0)
    capture_keep: int = param(20, "files", "capture files (capture-*.csv) kept in the record directory; the oldest are removed", 1, 100000)
    stop_timeout_s: float = param(3.0, "s", "on SIGTERM: longest wait for the RT child to write safe outputs and exit before it is killed", 0.1, 60.0)


__all__ = ["ServiceParams"]
