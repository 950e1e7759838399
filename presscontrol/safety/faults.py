"""The monitors' fault bits, their names and which of them take away the feedback.

Bits 0-10 are the RT loop's own (``presscontrol.rt.loop``); bit 16 (``MONITOR_BASE``) is pressd's
SUPERVISOR_LOST; the safety monitors use bits 17-30. The loop's two feedback faults are repeated here as
plain numbers (this package imports nothing from ``rt``; a unit test checks that they agree).
"""

from __future__ import annotations

# the loop's own bits that concern the feedback (= presscontrol.rt.loop.FEEDBACK_LOST, MEASUREMENT_INVALID)
LOOP_FEEDBACK_LOST = 1 << 0
LOOP_MEASUREMENT_INVALID = 1 << 1
#: every loop bit below this is the loop's own (all of them react ``safe``)
LOOP_BITS = (1 << 11) - 1

#: pressd's own fault (the first monitor bit, ``MONITOR_BASE``): the RT child lost its supervisor (EOF or a
#: broken socketpair); it always reacts ``safe`` (no reaction key) and is named wherever fault_names() is
SUPERVISOR_LOST = 1 << 16
DAEMON_FAULT_NAMES = {SUPERVISOR_LOST: "SUPERVISOR_LOST"}

FOLLOWING_ERROR = 1 << 17     # |x1 - x1d| > e0 + k_v |v1d| for delay cycles, while enabled
P1_OVER_PRESSURE = 1 << 18    # p1 > p1_max for delay cycles
P2_OVER_PRESSURE = 1 << 19    # p2 > p2_max for delay cycles
OVER_FORCE = 1 << 20          # A1 p1 - A2 p2 outside [force_min, force_max] for delay cycles
OVER_SPEED = 1 << 21          # |x2_est| > v_max for delay cycles, while enabled
P1_TRANSDUCER = 1 << 22       # p1 reading outside [-margin, range + margin] (broken wire, short, overrange)
P2_TRANSDUCER = 1 << 23       # p2 likewise
X1_TRANSDUCER = 1 << 24       # x1 reading outside [-margin, stroke + margin] (or non-finite)
P1_FROZEN = 1 << 25           # p1 reading unchanged (< 1 LSB) for N fresh samples while the ram should move
P2_FROZEN = 1 << 26           # p2 likewise
X1_FROZEN = 1 << 27           # x1 likewise
HEARTBEAT_LOST = 1 << 28      # the I/O node's heartbeat stopped for the frame map's timeout (Health.heartbeat_lost = node-id)
STATUS_PDO_LOST = 1 << 29     # the I/O node's status PDO stopped for its timeout (Health.status_lost = node-id)
PRESSURE_IMPLAUSIBLE = 1 << 30  # at rest, A1 p1 - A2 p2 + m g - F_known outside +-tolerance: a transducer offset

SUPERVISOR_LOST = 1 << 16     # pressd: the supervisor process is gone (the socketpair's EOF); outputs safe, the RT child exits
#: the daemon's own monitor bit (not a safety monitor's: no reaction key, always 'safe')
DAEMON_FAULT_NAMES = {SUPERVISOR_LOST: "SUPERVISOR_LOST"}

#: bit -> name, in the order of the config keys (``<name lower>_reaction``)
SAFETY_FAULT_NAMES = {
    FOLLOWING_ERROR: "FOLLOWING_ERROR",
    P1_OVER_PRESSURE: "P1_OVER_PRESSURE",
    P2_OVER_PRESSURE: "P2_OVER_PRESSURE",
    OVER_FORCE: "OVER_FORCE",
    OVER_SPEED: "OVER_SPEED",
    P1_TRANSDUCER: "P1_TRANSDUCER",
    P2_TRANSDUCER: "P2_TRANSDUCER",
    X1_TRANSDUCER: "X1_TRANSDUCER",
    P1_FROZEN: "P1_FROZEN",
    P2_FROZEN: "P2_FROZEN",
    X1_FROZEN: "X1_FROZEN",
    HEARTBEAT_LOST: "HEARTBEAT_LOST",
    STATUS_PDO_LOST: "STATUS_PDO_LOST",
    PRESSURE_IMPLAUSIBLE: "PRESSURE_IMPLAUSIBLE",
}
SAFETY_BITS = 0
for _b in SAFETY_FAULT_NAMES:
    SAFETY_BITS |= _b
del _b

#: faults that take away the feedback (or the node that carries it, or its trust): their reaction can only be
#: ``safe`` (ARCHITECTURE rule 4)
FEEDBACK_FAULTS = (LOOP_FEEDBACK_LOST | LOOP_MEASUREMENT_INVALID | P1_TRANSDUCER | P2_TRANSDUCER | X1_TRANSDUCER
                   | P1_FROZEN | P2_FROZEN | X1_FROZEN | HEARTBEAT_LOST | STATUS_PDO_LOST | PRESSURE_IMPLAUSIBLE)

#: the faults whose reaction the ``safety:`` section configures: config key -> bit
REACTION_KEYS = {"feedback_lost_reaction": LOOP_FEEDBACK_LOST,
                 "measurement_invalid_reaction": LOOP_MEASUREMENT_INVALID}
REACTION_KEYS.update({name.lower() + "_reaction": bit for bit, name in SAFETY_FAULT_NAMES.items()})

CONTROLLED_STOP = "controlled_stop"   # the ram brought to rest in closed loop and held there (pipeline.hold())
SAFE = "safe"                         # valve null + holding valve closed
REACTIONS = (CONTROLLED_STOP, SAFE)
#: reaction names of earlier versions (refused, naming the new one): 'hold' said "a held position", which is
#: what the reaction leads to, not what it is
RENAMED_REACTIONS = {"hold": CONTROLLED_STOP}

__all__ = [n for n in dir() if n.isupper() and not n.startswith("_")]
