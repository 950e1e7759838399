"""Test doubles for the RT loop tests: a pipeline that records its calls, scriptable backends."""

from __future__ import annotations

import math

from presscontrol.io.base import OK, ST_NO_NEW_DATA, ST_STALE, PlantIO


class RecordingPipeline:
    """A pipeline double: records the order of stage calls and the dt it was given; u = gain * (x1d - x1)."""

    columns = ("x1d_m", "e_m")

    def __init__(self, x1d=0.1, gain=10.0, log_calls=True):
        self.values = [0.0, 0.0]
        self.calls: list[str] = []
        self.dts: list[float] = []
        self.resets: list[tuple] = []
        self.x1d = x1d
        self.gain = gain
        self.x1 = 0.0
        self.log_calls = log_calls
        self.raise_in: str | None = None
        self.u_override = None

    def _log(self, name):
        if self.log_calls:
            self.calls.append(name)
        if self.raise_in == name:
            raise RuntimeError(f"boom in {name}")

    def reset(self, t_s, x1_m, p1_pa, p2_pa):
        self._log("reset")
        self.resets.append((t_s, x1_m, p1_pa, p2_pa))
        self.x1 = x1_m

    def estimate(self, t_s, dt_s, x1_m, p1_pa, p2_pa):
        self._log("estimate")
        self.x1 = x1_m

    def reference(self, t_s):
        self._log("reference")
        self.values[0] = self.x1d

    def control(self, dt_s):
        self._log("control")
        if self.log_calls:
            self.dts.append(dt_s)
        e = self.x1d - self.x1
        self.values[1] = e
        return self.u_override if self.u_override is not None else self.gain * e

    def limit(self, u):
        self._log("limit")
        return max(-10.0, min(10.0, u))

    def hold(self):
        pass


class ScriptedIO(PlantIO):
    """A backend double: a fixed sample; ``silent_from`` cycle on, no fresh samples; writes logged."""

    name = "scripted"

    def __init__(self, x1=0.1, p1=5e6, p2=8e6, silent_from=None, nan_from=None, status_from=None, status=0,
                 log_writes=True):
        super().__init__()
        self.log_writes = log_writes
        self.x1, self.p1, self.p2 = x1, p1, p2
        self.silent_from = silent_from
        self.nan_from = nan_from
        self.status_from = status_from
        self.status = status
        self.reads = 0
        self.writes: list[tuple[float, bool]] = []
        self.safe_calls = 0
        self.closed = False
        self.log: list[str] | None = None

    def open(self):
        pass

    def read(self, now_s, fb):
        n = self.reads
        self.reads += 1
        if self.log is not None:
            self.log.append("read")
        if self.silent_from is not None and n >= self.silent_from:
            fb.fresh = False
            return ST_NO_NEW_DATA
        fb.x1_m = math.nan if (self.nan_from is not None and n >= self.nan_from) else self.x1
        fb.p1_pa = self.p1
        fb.p2_pa = self.p2
        fb.fresh = True
        fb.valid = True
        fb.age_s = 0.0
        fb.seq += 1
        if self.status_from is not None and n >= self.status_from:
            return self.status
        return OK

    def write(self, u_v, holding_valve_open):
        if self.log is not None:
            self.log.append("write")
        if self.log_writes:
            self.writes.append((u_v, holding_valve_open))
        return OK

    def safe_output(self):
        self.safe_calls += 1
        super().safe_output()

    def close(self):
        self.closed = True
        super().close()


class StartupIO(ScriptedIO):
    """One old sample waiting before the loop starts (a device's answer to NMT start), then a gap, then live
    samples: the situation in which a loop that armed on the old sample latched FEEDBACK_LOST at once."""

    def __init__(self, old_age_s=0.0127, gap_cycles=2, **kw):
        super().__init__(**kw)
        self.old_age_s = old_age_s
        self.gap_cycles = gap_cycles

    def read(self, now_s, fb):
        n = self.reads
        if 1 <= n <= self.gap_cycles:
            self.reads += 1
            fb.fresh = False
            fb.age_s = self.old_age_s + n * 1e-3
            return ST_NO_NEW_DATA | ST_STALE
        st = super().read(now_s, fb)
        if n == 0:
            fb.age_s = self.old_age_s
        return st
