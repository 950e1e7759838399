"""``LoopbackIO``: an echo backend for latency testing (``pressctl latency``), no bus, no plant model.

It costs like the real backend's codec work: ``write`` encodes the command into the frame map's command
frame (the same compiled ``struct`` codecs the CAN backend uses, :mod:`presscontrol.frames`), and ``read``
encodes a sensor sample into the sensor frame(s) the way the device would and decodes it back into the
:class:`~presscontrol.io.base.Feedback`. Without a frame map (or if it cannot be loaded) it uses plain
``struct`` codecs of the same layout (int32 x1 in 0.1 um, uint16 pressures in 400 Pa; int16 command).

What the fake measurement is (``mode``):

* ``integrator`` (default): the last written command integrated like a valve-driven ram,
  ``x1 += velocity_gain * u * dt`` clamped to ``[0, stroke_m]``, fixed pressures. A controller pipeline stays
  bounded against it.
* ``echo``: ``x1 = x0 + echo_gain_m_per_v * u`` (the last command, echoed).
* ``fixed``: always ``x0``.

Every read is a fresh sample (age 0); ``wait_feedback`` waits for the next tick of a ``period_s`` grid
(a device producing frames at the cycle rate), so bus pacing can be tried with it too.
"""

from __future__ import annotations

import math
import struct
import time

from presscontrol.io.base import OK, ST_CLOSED, ST_DECODE_ERROR, ST_NO_NEW_DATA, Feedback, PlantIO

MODES = ("integrator", "echo", "fixed")


class _StructCodecs:
    """Fallback codecs: the default map's layout in plain struct."""

    def __init__(self):
        self._sensor = struct.Struct("<iHH")
        self._cmd = struct.Struct("<hBB")
        self.sensor_buf = bytearray(self._sensor.size)
        self.cmd_buf = bytearray(self._cmd.size)
        self.values = [0.0, 0.0, 0.0]

    def encode_command(self, u, hold, alive):
        r = int(round(u / 6.103515625e-4))
        r = 32767 if r > 32767 else -32768 if r < -32768 else r
        self._cmd.pack_into(self.cmd_buf, 0, r, 1 if hold else 0, alive & 0xFF)

    def decode_command(self):
        r, h, _a = self._cmd.unpack_from(self.cmd_buf, 0)
        return r * 6.103515625e-4, bool(h)

    def encode_sensor(self, x1, p1, p2):
        xr = int(round(x1 * 1e7))
        a = int(round(p1 / 400.0))
        b = int(round(p2 / 400.0))
        self._sensor.pack_into(self.sensor_buf, 0, xr, min(max(a, 0), 65535), min(max(b, 0), 65535))

    def decode_sensor(self, fb) -> bool:
        xr, a, b = self._sensor.unpack_from(self.sensor_buf, 0)
        fb.x1_m = xr * 1e-7
        fb.p1_pa = a * 400.0
        fb.p2_pa = b * 400.0
        return True


class _FrameMapCodecs:
    """The frame map's compiled codecs: the command frame and the (first) sensor frame."""

    def __init__(self, fmap):
        cmd = fmap.command_frame.codec if hasattr(fmap.command_frame, "codec") else None
        if cmd is None:
            raise AttributeError("frame has no codec")
        self.cmd = cmd
        self.cmd_buf = cmd.new_buffer()
        self.cmd_vals = [0.0] * len(cmd.names)
        self.cmd_back = [0.0] * len(cmd.names)
        self._iu = cmd.names.index("u_v")
        self._ih = cmd.names.index("holding_valve_open") if "holding_valve_open" in cmd.names else -1
        self._ia = cmd.names.index("alive") if "alive" in cmd.names else -1
        self.sensors = []
        for f in fmap.sensor_frames:
            c = f.codec
            names = c.names
            idx = tuple(names.index(n) if n in names else -1 for n in ("x1_m", "p1_pa", "p2_pa"))
            self.sensors.append((c, c.new_buffer(), [0.0] * len(names), [0.0] * len(names), idx))

    def encode_command(self, u, hold, alive):
        v = self.cmd_vals
        v[self._iu] = u
        if self._ih >= 0:
            v[self._ih] = 1.0 if hold else 0.0
        if self._ia >= 0:
            v[self._ia] = alive & 0xFF
        self.cmd.encode_into(self.cmd_buf, v)

    def decode_command(self):
        b = self.cmd_back
        self.cmd.decode_into(self.cmd_buf, b)
        return b[self._iu], (b[self._ih] != 0.0) if self._ih >= 0 else False

    def encode_sensor(self, x1, p1, p2):
        src = (x1, p1, p2)
        for c, buf, vals, _out, idx in self.sensors:
            for k in range(3):
                j = idx[k]
                if j >= 0:
                    vals[j] = src[k]
            c.encode_into(buf, vals)

    def decode_sensor(self, fb) -> bool:
        ok = True
        for c, buf, _vals, out, idx in self.sensors:
            if not c.decode_into(buf, out):
                ok = False
                continue
            if idx[0] >= 0:
                fb.x1_m = out[idx[0]]
            if idx[1] >= 0:
                fb.p1_pa = out[idx[1]]
            if idx[2] >= 0:
                fb.p2_pa = out[idx[2]]
        return ok


class LoopbackIO(PlantIO):
    """Echo backend; see the module docstring."""

    name = "loopback"

    def __init__(self, mode: str = "integrator", *, x0_m: float = 0.1, p1_pa: float = 5.0e6, p2_pa: float = 8.84e6,
                 velocity_gain_mps_per_v: float = 0.0224, echo_gain_m_per_v: float = 0.001, stroke_m: float = 0.21,
                 period_s: float = 1e-3, frame_map=None, use_frame_map: bool = True):
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"loopback mode: got {mode!r}, expected one of {', '.join(MODES)}")
        self.mode = mode
        self.x0 = float(x0_m)
        self.x1 = float(x0_m)
        self.p1 = float(p1_pa)
        self.p2 = float(p2_pa)
        self.kv = float(velocity_gain_mps_per_v)
        self.ke = float(echo_gain_m_per_v)
        self.stroke = float(stroke_m)
        self.period_s = float(period_s)
        self.u = 0.0
        self.hold = False
        self.alive = 0
        self._open = False
        self._seq = 0
        self._dither = 0
        self._next_tick = 0.0
        self.codecs = None
        self.codec_kind = "struct"
        if use_frame_map:
            try:
                if frame_map is None:
                    from presscontrol.frames import load_frame_map

                    frame_map = load_frame_map()
                self.codecs = _FrameMapCodecs(frame_map)
                self.codec_kind = f"frame map {getattr(frame_map, 'source', '') or ''}".strip()
            except Exception:  # noqa: BLE001 - no frame map: the plain struct layout
                self.codecs = None
        if self.codecs is None:
            self.codecs = _StructCodecs()
        self.health.device_state = 5.0

    def open(self) -> None:
        self._open = True
        self._next_tick = time.monotonic()

    def read(self, now_s: float, fb: Feedback) -> int:
        if not self._open:
            fb.fresh = False
            return ST_CLOSED | ST_NO_NEW_DATA
        mode = self.mode
        dp = 0.0
        if mode == "integrator":
            x = self.x1 + self.kv * self.u * self.period_s
            x = 0.0 if x < 0.0 else self.stroke if x > self.stroke else x
            self.x1 = x
            # a live transducer's readings are never constant (noise >> 1 LSB): a deterministic +-2 kPa
            # sawtooth stands in, so that the safety monitors' frozen-value checks see live pressures and the
            # cycle measured is the production one (control included), not a latched fault's
            d = self._dither + 1
            self._dither = d = 0 if d >= 8 else d
            dp = (d - 4) * 500.0
        elif mode == "echo":
            self.x1 = self.x0 + self.ke * self.u
        c = self.codecs
        c.encode_sensor(self.x1, self.p1 + dp, self.p2 - dp)   # what the device does
        if not c.decode_sensor(fb):                         # what the controller does
            self.health.decode_errors += 1.0
            fb.fresh = False
            return ST_DECODE_ERROR | ST_NO_NEW_DATA
        self._seq += 1
        fb.seq = self._seq
        fb.stamp_s = now_s
        fb.age_s = 0.0
        fb.fresh = True
        fb.valid = True
        h = self.health
        h.rx_frames += 1.0
        h.sensor_age_s = 0.0
        return OK

    def write(self, u_v: float, holding_valve_open: bool) -> int:
        if not self._open:
            self.health.tx_fail += 1.0
            return ST_CLOSED
        self.alive = (self.alive + 1) & 0xFF
        c = self.codecs
        c.encode_command(u_v, holding_valve_open, self.alive)
        u, h = c.decode_command()                           # the "device" takes the command
        self.u = u if u - u == 0.0 else 0.0
        self.hold = h
        self.health.tx_frames += 1.0
        return OK

    def wait_feedback(self, timeout_s: float) -> bool:
        """The next tick of the ``period_s`` grid (a device sending at the cycle rate), at most ``timeout_s``."""
        now = time.monotonic()
        t = self._next_tick + self.period_s
        if t < now:
            t = now + self.period_s - math.fmod(now - self._next_tick, self.period_s)
        if t - now > timeout_s:
            time.sleep(timeout_s)
            return False
        dt = t - now
        if dt > 0.0:
            time.sleep(dt)
        self._next_tick = t
        return True

    def close(self) -> None:
        self.safe_output()
        self._open = False


__all__ = ["LoopbackIO", "MODES"]
