"""sd_notify without libsystemd: one AF_UNIX datagram per message to ``$NOTIFY_SOCKET``.

A leading ``@`` in the address means the Linux abstract namespace. Errors are not swallowed silently: each
failed send is counted (``failures``) and the last error kept (``last_error``) for the log.
"""

from __future__ import annotations

import os
import socket


class Notifier:
    def __init__(self, address: str | None = None):
        addr = os.environ.get("NOTIFY_SOCKET") if address is None else address
        self.address = addr or None
        self.failures = 0
        self.last_error = ""
        self.sent = 0
        self._sock = None
        if self.address:
            a = self.address
            self._addr = "\0" + a[1:] if a.startswith("@") else a
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *lines: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto("\n".join(lines).encode(), self._addr)
            self.sent += 1
            return True
        except OSError as exc:
            self.failures += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return False

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def watchdog_interval_s() -> float | None:
    """Half of ``$WATCHDOG_USEC`` in seconds (None: no watchdog). ``$WATCHDOG_PID``, when set, must be us."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec:
        return None
    pid = os.environ.get("WATCHDOG_PID")
    if pid and pid.strip() != str(os.getpid()):
        return None
    try:
        v = int(usec)
    except ValueError:
        return None
    if v <= 0:
        return None
    return v * 1e-6 / 2.0
