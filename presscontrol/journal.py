"""pressd's log lines into journald as operators use it: native fields and PRIORITY.

Under systemd (stderr is the journal stream: ``$JOURNAL_STREAM`` names stderr's device and inode) every
structlog event goes to journald's native socket as one entry:

* ``PRIORITY``: critical 2, error 3, warning 4, info 6, debug 7; ``rt_died``, ``rt_stalled`` and
  ``rt_kill`` (the loop itself is gone or stuck) are crit (2), ``fault_latched`` is err (3) at least. So
  ``journalctl -p err -u pressd`` lists exactly the faults and failures.
* ``MESSAGE``: ``fault_latched: faults=['P1_WIRE_BREAK'] x1_m=0.1 ...`` (readable in ``journalctl``);
* ``SYSLOG_IDENTIFIER=pressd``, ``PRESSD_EVENT=<event>``, and every field as ``PRESSD_<KEY>`` (strings as
  they are, anything else as JSON), ``PRESSD_JSON`` the whole record: ``journalctl -u pressd
  PRESSD_EVENT=fault_latched -o json`` selects by field.

Anywhere else (a terminal, a file, a test) the line is the JSON line on stderr as before. If the native
socket refuses an entry (too large, gone, its queue full: the send never blocks) that line goes to stderr with a ``<N>`` syslog prefix, which
journald's stream reader turns into the same PRIORITY.
"""

from __future__ import annotations

import json
import os
import socket
import struct
import sys

JOURNAL_SOCKET = "/run/systemd/journal/socket"
LEVELS = {"critical": 2, "fatal": 2, "exception": 3, "error": 3, "warning": 4, "warn": 4, "info": 6, "debug": 7}
#: events more severe than the level they are logged at
EVENT_PRIORITY = {"rt_died": 2, "rt_stalled": 2, "rt_kill": 2, "fault_latched": 3}


def journal_stream_is_stderr(fd: int = 2) -> bool:
    """True when ``$JOURNAL_STREAM`` (``<dev>:<inode>``, set by systemd) is this process's stderr."""
    js = os.environ.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in js.split(":"))
        st = os.fstat(fd)
    except (ValueError, OSError):
        return False
    return st.st_dev == dev and st.st_ino == ino


def priority(rec: dict) -> int:
    p = LEVELS.get(str(rec.get("level", "info")).lower(), 6)
    return min(p, EVENT_PRIORITY.get(str(rec.get("event")), 7))


def _field_name(key: str) -> str:
    name = "".join(c if c.isalnum() else "_" for c in str(key).upper())
    name = name.lstrip("_0123456789") or "FIELD"
    return "PRESSD_" + name


def entry(rec: dict, line: str) -> dict[str, str]:
    """The journal fields of one structlog record (already rendered as ``line``)."""
    ev = str(rec.get("event", ""))
    rest = " ".join(f"{k}={v}" for k, v in rec.items() if k not in ("event", "level", "timestamp"))
    fields = {"MESSAGE": f"{ev}: {rest}" if rest else ev, "PRIORITY": str(priority(rec)),
              "SYSLOG_IDENTIFIER": "pressd", "PRESSD_EVENT": ev, "PRESSD_JSON": line}
    for k, v in rec.items():
        if k in ("event",):
            continue
        fields[_field_name(k)] = v if isinstance(v, str) else json.dumps(v, default=str)
    return fields


def serialize(fields: dict[str, str]) -> bytes:
    """journald's native protocol: ``KEY=value\\n``, or ``KEY\\n<le64 length><value>\\n`` for values with a
    newline."""
    out = bytearray()
    for k, v in fields.items():
        b = v.encode("utf-8", "replace")
        if b"\n" in b:
            out += k.encode() + b"\n" + struct.pack("<Q", len(b)) + b + b"\n"
        else:
            out += k.encode() + b"=" + b + b"\n"
    return bytes(out)


def parse(data: bytes) -> dict[str, str]:
    """The fields of one native-protocol datagram (the inverse of :func:`serialize`)."""
    out, i = {}, 0
    while i < len(data):
        nl = data.index(b"\n", i)
        line = data[i:nl]
        if b"=" in line:
            k, v = line.split(b"=", 1)
            out[k.decode()] = v.decode("utf-8", "replace")
            i = nl + 1
        else:
            (n,) = struct.unpack("<Q", data[nl + 1:nl + 9])
            out[line.decode()] = data[nl + 9:nl + 9 + n].decode("utf-8", "replace")
            i = nl + 9 + n + 1
    return out


class JournalLogger:
    """A structlog logger (the JSON renderer's output in, one journal entry or stderr line out)."""

    def __init__(self, file=None, socket_path: str | None = None, native: bool | None = None):
        self.file = file or sys.stderr
        self.path = socket_path or os.environ.get("PRESSCONTROL_JOURNAL_SOCKET") or JOURNAL_SOCKET
        self.native = journal_stream_is_stderr() if native is None else native
        self.sock = None
        if self.native:
            try:
                self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self.sock.setblocking(False)  # a stuck journald must not stop the supervisor: stderr instead
            except OSError:
                self.native = False

    def msg(self, message: str) -> None:
        rec = None
        if self.native:
            try:
                rec = json.loads(message)
                self.sock.sendto(serialize(entry(rec, message)), self.path)
                return
            except (OSError, ValueError, TypeError):
                pass
        prefix = f"<{priority(rec if isinstance(rec, dict) else _safe(message))}>" if self.native else ""
        try:
            print(prefix + message, file=self.file, flush=True)
        except (OSError, ValueError):
            pass

    log = debug = info = warning = warn = error = critical = exception = fatal = msg


def _safe(message: str) -> dict:
    try:
        rec = json.loads(message)
        return rec if isinstance(rec, dict) else {}
    except ValueError:
        return {}


class JournalLoggerFactory:
    def __init__(self, file=None):
        self.file = file

    def __call__(self, *args):
        return JournalLogger(self.file)
