"""Per-node health outside the cycle: heartbeat consumer and EMCY listener over a ``canopen`` Network.

:class:`NodeHealth` listens to every configured node's heartbeat (0x700 + id) and EMCY (0x80 + id). A node
whose heartbeat has not come for its ``heartbeat_consumer_s``, or whose heartbeat reports a state other than
OPERATIONAL once started, latches a fault naming it; :meth:`NodeHealth.reset` clears the latch of nodes that
are healthy again. Consumers call :meth:`NodeHealth.check` (the supervisor at its own rate; the 1 kHz path
has the frame map's heartbeat frames and the struct codecs for the same purpose).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

from .params import CanopenConfig
from .profiles import NMT_STATE_NAMES


@dataclass
class NodeStatus:
    name: str
    node_id: int
    consumer_s: float
    last_heartbeat: float | None = None
    nmt_state: int | None = None
    fault: str = ""
    emcy: list = field(default_factory=list)   # (monotonic time, code, register)


class NodeHealth:
    def __init__(self, network, cfg: CanopenConfig, clock=time.monotonic):
        self.clock = clock
        self.lock = threading.Lock()
        self.nodes = {n.node_id: NodeStatus(n.name, n.node_id, n.heartbeat_consumer_s) for n in cfg.nodes}
        self.started_at = clock()
        self.require_operational = False
        for nid in self.nodes:
            network.subscribe(0x700 + nid, self._on_heartbeat)
            network.subscribe(0x080 + nid, self._on_emcy)

    def _on_heartbeat(self, can_id, data, timestamp):
        st = self.nodes.get(can_id - 0x700)
        if st is None or len(data) != 1:
            return
        with self.lock:
            st.last_heartbeat = self.clock()
            st.nmt_state = data[0] & 0x7F

    def _on_emcy(self, can_id, data, timestamp):
        st = self.nodes.get(can_id - 0x80)
        if st is None or len(data) < 3:
            return
        with self.lock:
            st.emcy.append((self.clock(), data[0] | (data[1] << 8), data[2]))

    def expect_operational(self) -> None:
        """From now on a heartbeat state other than OPERATIONAL is a fault (call after NMT start)."""
        with self.lock:
            self.require_operational = True
            self.started_at = self.clock()

    def check(self, now: float | None = None) -> list[str]:
        """The latched faults, one line each naming the node; latches new ones first."""
        now = self.clock() if now is None else now
        out = []
        with self.lock:
            for st in self.nodes.values():
                if not st.fault:
                    since = st.last_heartbeat if st.last_heartbeat is not None else self.started_at
                    if now - since > st.consumer_s:
                        seen = "no heartbeat yet" if st.last_heartbeat is None else f"last heartbeat {now - st.last_heartbeat:.3f} s ago"
                        st.fault = f"node {st.name} (0x{st.node_id:02X}) lost: {seen} (consumer time {st.consumer_s:g} s)"
                    elif self.require_operational and st.nmt_state not in (None, 5) and st.last_heartbeat is not None:
                        st.fault = (f"node {st.name} (0x{st.node_id:02X}) left OPERATIONAL: heartbeat reports "
                                    f"{NMT_STATE_NAMES.get(st.nmt_state, st.nmt_state)}")
                if st.fault:
                    out.append(st.fault)
        return out

    def reset(self, now: float | None = None) -> list[str]:
        """Clear the latch of every node that is healthy again; returns the faults still latched."""
        now = self.clock() if now is None else now
        with self.lock:
            for st in self.nodes.values():
                fresh = st.last_heartbeat is not None and now - st.last_heartbeat <= st.consumer_s
                if fresh and (not self.require_operational or st.nmt_state == 5):
                    st.fault = ""
        return self.check(now)
