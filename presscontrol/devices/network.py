"""A ``canopen.Network`` whose periodic messages (heartbeats) survive a kernel without SocketCAN's broadcast
manager.

python-can's socketcan interface sends periodic messages through a CAN_BCM socket; a kernel built without
``can-bcm`` (some embedded and UML kernels) refuses it with ``OSError: [Errno 93] Protocol not supported``,
which inside canopen's SDO server turns every write of 0x1017 into an SDO abort 0x08000000. This network
falls back to python-can's thread-based cyclic sender in that case (the timing is then the thread's: fine
for heartbeats at 50-100 ms, never used for the 1 kHz cycle).
"""

from __future__ import annotations

import threading

import can
import canopen
from canopen.network import PeriodicMessageTask


class _FallbackPeriodicTask(PeriodicMessageTask):
    def _start(self):
        try:
            self._task = self.bus.send_periodic(self.msg, self.period)
        except OSError:
            self._task = can.broadcastmanager.ThreadBasedCyclicSendTask(self.bus, threading.Lock(), self.msg, self.period)


class Network(canopen.Network):
    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> PeriodicMessageTask:
        return _FallbackPeriodicTask(can_id, data, period, self.bus, remote)
