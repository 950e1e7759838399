"""The plant-I/O interface between the RT loop and whatever carries the signals.

Backends: ``can`` (python-can: ``socketcan`` on the press, ``virtual`` in tests), ``inprocess`` (the simulated
press stepped directly, in :mod:`presscontrol.sim`), ``loopback`` (for ``pressctl latency``).  ``io`` never
imports ``sim``: the in-process backend lives there and implements this interface.

Rules for every backend, because they are called from the 1 kHz cycle:

* ``read``/``write`` never block, never raise for run-time trouble and never log. They return a status code
  (``OK`` or a bit set of ``ST_*``) and keep counters in :class:`Health`.
* ``read`` fills a preallocated :class:`Feedback` in place with the newest sample and its age.
* ``open``/``close`` run outside the cycle and may raise :class:`IOSetupError` with a clear message.
* ``safe_output`` sends valve null + holding valve closed, best effort, and is what every shutdown path calls.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from presscontrol.errors import PressControlError

# status codes returned by read()/write(): 0 or a bit set
OK = 0
ST_NO_NEW_DATA = 1 << 0      # no fresh sensor sample arrived since the last read (values are the old ones)
ST_STALE = 1 << 1            # the newest sample is older than the frame map's timeout
ST_BUS_ERROR = 1 << 2        # error frames seen (bus-off, error passive, overflow: see Health)
ST_TX_FAILED = 1 << 3        # the send did not go out (queue full, bus off); counted in Health.tx_fail
ST_DECODE_ERROR = 1 << 4     # a frame with the right ID but a bad payload (length) was dropped
ST_DEVICE_FAULT = 1 << 5     # an EMCY or a device state other than operational was seen
ST_CLOSED = 1 << 6           # the backend is not open


class IOSetupError(PressControlError):
    """A backend could not be opened or configured (named channel, what was found, what is needed)."""


class Feedback:
    """The newest sensor sample, filled in place by :meth:`PlantIO.read`.

    Units: ``x1_m`` ram displacement [m] (0 at the top end stop, +x downwards); ``p1_pa``/``p2_pa`` cap- and
    rod-side chamber pressure [Pa]; ``stamp_s`` backend time when the sample was taken or received [s];
    ``age_s`` its age at the read [s]; ``fresh`` True if it arrived since the previous read; ``seq`` the
    number of samples received so far.
    """

    __slots__ = ("x1_m", "p1_pa", "p2_pa", "stamp_s", "age_s", "fresh", "seq", "valid")

    def __init__(self) -> None:
        self.x1_m = 0.0
        self.p1_pa = 0.0
        self.p2_pa = 0.0
        self.stamp_s = 0.0
        self.age_s = float("inf")
        self.fresh = False
        self.seq = 0
        self.valid = False       # False until the first complete sample (x1, p1, p2) has arrived


class Health:
    """Named health signals of a backend: counters and states, read by the loop's supervise stage.

    Every field is a number so that it can be recorded as a column (name = ``io_`` + field).
    """

    NAMES = (
        "rx_frames",          # frames received and decoded [count]
        "tx_frames",          # frames sent [count]
        "tx_fail",            # sends that failed (queue full, bus off) [count]
        "rx_missed_cycles",   # consecutive cycles without a fresh sensor sample [count]
        "sensor_age_s",       # age of the newest complete sensor sample [s]
        "error_frames",       # error frames received [count]
        "bus_off",            # 1 while the controller reports bus-off [flag]
        "error_passive",      # 1 while error-passive (rx or tx) [flag]
        "error_warning",      # 1 while error-warning [flag]
        "rx_overflow",        # controller/queue receive overflows reported [count]
        "decode_errors",      # frames with a known ID but an unusable payload [count]
        "device_state",       # NMT state of the I/O node from its heartbeat (0 boot, 4 stopped, 5 op, 127 pre-op, -1 unknown)
        "emcy_count",         # EMCY frames received [count]
        "emcy_code",          # error code of the last EMCY (0 = none / reset) [code]
        "alive_errors",       # alive counter jumps seen in device frames [count]
        # added by the CAN backend (presscontrol/io/can.py); other backends leave them 0
        "rx_fail",            # receive calls that failed (interface down) [count]
        "ack_errors",         # error frames reporting no ACK (nobody else on the bus) [count]
        "tx_overflow",        # controller transmit overflows reported [count]
        "bus_restarts",       # controller restarts after bus-off reported [count]
        "tx_error_counter",   # the CAN controller's transmit error counter, last reported (0..255) [count]
        "rx_error_counter",   # the CAN controller's receive error counter, last reported (0..255) [count]
        "heartbeat_age_s",    # age of the I/O node's newest heartbeat (inf before the first) [s]
        "device_status",      # the I/O node's status byte (dev_status signal, if the frame map has one) [bits]
        "heartbeat_lost",     # node-id whose heartbeat has not come for the frame map's heartbeat timeout_s (0 = fine) [-]
        "status_lost",        # node-id whose status PDO (dev_alive/dev_status) has not come for its timeout_s (0 = fine) [-]
        "permissive",         # the I/O node's permissive input (e-stop chain): 1 closed, 0 open (1 where not mapped) [flag]
    )
    __slots__ = NAMES

    def __init__(self) -> None:
        for n in self.NAMES:
            setattr(self, n, 0.0)
        self.device_state = -1.0
        self.heartbeat_age_s = float("inf")
        self.permissive = 1.0

    def as_dict(self) -> dict[str, float]:
        return {n: float(getattr(self, n)) for n in self.NAMES}


class PlantIO(ABC):
    """One backend. ``health`` is updated by ``read``/``write``; the loop reads it every cycle."""

    name = "abstract"

    def __init__(self) -> None:
        self.health = Health()

    @abstractmethod
    def open(self) -> None:
        """Acquire the channel or plant; raise IOSetupError with a clear message on failure."""

    @abstractmethod
    def read(self, now_s: float, fb: Feedback) -> int:
        """Drain what arrived (never blocks) and fill ``fb`` with the newest sample. Returns OK or ST_* bits."""

    @abstractmethod
    def write(self, u_v: float, holding_valve_open: bool) -> int:
        """Send the valve command [V] and the holding-valve state (True = open), one non-blocking send."""

    def wait_feedback(self, timeout_s: float) -> bool:
        """Bus pacing: block up to ``timeout_s`` until a new sensor sample can be read. True if one came."""
        return True

    def safe_output(self) -> None:
        """Valve at null, holding valve closed. Best effort; never raises."""
        try:
            self.write(0.0, False)
        except Exception:  # noqa: BLE001 - a shutdown path must not fail
            pass

    def close(self) -> None:
        """Release the channel. Calls safe_output first."""
        self.safe_output()
