"""``InProcessIO``: the simulated press as a :class:`~presscontrol.io.base.PlantIO`, stepped in lock-step.

``write(u_v, holding_valve_open)`` applies the command and advances the plant one sample (``plant.dt_s``);
``read()`` returns ``plant.measure()``, the sensor readings at the plant's present time. So each cycle of the
RT loop is one plant sample whatever the wall clock does: results do not depend on machine stalls, and with
a :class:`~presscontrol.rt.clock.FakeClock` a run goes as fast as the CPU allows.

The sample is fresh when the plant has stepped since the previous read (the first read is fresh too). Its
age is 0 (lock-step: the reading is of "now" in plant time); ``stamp_s`` is the plant time.

``follow_clock=True`` (``pressctl run`` with the real clock): a real press keeps moving while the loop
stalls, so ``read(now_s)`` first advances the plant, holding the last command, until its time has caught up
with the loop clock (one sample behind, the one ``write`` will step); ``catch_up_steps`` counts those steps.
Without a stall it never steps. Lock-step (the default) is what makes results independent of stalls.

The valve's enable is not this backend's: there is no I/O node in between, so ``write(0, False)`` and
:meth:`safe_output` are the controller's own safe output (valve commanded to null, holding valve closed) and
the valve stays ENABLED (``plant.valve_enabled`` is never touched here): its null leakage acts as on a real
press whose controller holds null. Only a real loss of the enable puts the valve in its fail-safe position
(``valve.fail_safe``): the CAN device's safe outputs (:mod:`presscontrol.sim.can_device`), or a test that
sets ``plant.valve_enabled = False`` (docs/model.md, "Safe states").

``extra_columns`` (recorded by the loop after the pipeline's columns) are the plant's TRUE state at the
sample instant, the same columns as in ``pressctl sim``'s files: ``x1_true_m, x2_true_mps, p1_true_pa,
p2_true_pa, load_n, spool_v`` (the loop's own ``x1_m, p1_pa, p2_pa`` are the readings).
"""

from __future__ import annotations

from presscontrol.io.base import OK, ST_CLOSED, ST_NO_NEW_DATA, Feedback, PlantIO


class InProcessIO(PlantIO):
    """Lock-step backend around a :class:`~presscontrol.sim.plant.Plant`."""

    name = "inprocess"
    extra_columns = ("x1_true_m", "x2_true_mps", "p1_true_pa", "p2_true_pa", "load_n", "spool_v")

    def __init__(self, plant, follow_clock: bool = False, max_catch_up_steps: int = 10_000):
        super().__init__()
        self.plant = plant
        self.follow_clock = bool(follow_clock)
        self.max_catch_up_steps = int(max_catch_up_steps)
        self.catch_up_steps = 0
        self._t_origin = None
        self._steps = 0
        self._u = 0.0
        self._hold = False
        self.extra_values = [0.0] * len(self.extra_columns)
        self._open = False
        self._stepped = True          # the first read is fresh
        self._seq = 0
        self.health.device_state = 5.0  # operational

    def open(self) -> None:
        self._open = True

    def read(self, now_s: float, fb: Feedback) -> int:
        if not self._open:
            fb.fresh = False
            return ST_CLOSED | ST_NO_NEW_DATA
        plant = self.plant
        if self.follow_clock:
            if self._t_origin is None:
                self._t_origin = now_s
            behind = int((now_s - self._t_origin) / plant.dt_s + 0.5) - self._steps
            if behind > self.max_catch_up_steps:
                behind = self.max_catch_up_steps
            while behind > 0:
                plant.step(self._u, holding_valve_open=self._hold)
                self._steps += 1
                self.catch_up_steps += 1
                behind -= 1
        x1, p1, p2 = plant.measure()
        fb.x1_m = x1
        fb.p1_pa = p1
        fb.p2_pa = p2
        fb.stamp_s = plant.t_s
        fb.age_s = 0.0
        fb.valid = True
        ev = self.extra_values
        ev[0] = plant.x1_m
        ev[1] = plant.x2_mps
        ev[2] = plant.p1_pa
        ev[3] = plant.p2_pa
        ev[4] = plant.load_n
        ev[5] = plant.spool_v
        h = self.health
        h.sensor_age_s = 0.0
        if self._stepped:
            self._stepped = False
            self._seq += 1
            fb.seq = self._seq
            fb.fresh = True
            h.rx_frames += 1.0
            h.rx_missed_cycles = 0.0
            return OK
        fb.fresh = False
        h.rx_missed_cycles += 1.0
        return ST_NO_NEW_DATA

    def write(self, u_v: float, holding_valve_open: bool) -> int:
        if not self._open:
            self.health.tx_fail += 1.0
            return ST_CLOSED
        self.plant.step(u_v, holding_valve_open=holding_valve_open)
        self._u = u_v
        self._hold = holding_valve_open
        self._steps += 1
        self._stepped = True
        self.health.tx_frames += 1.0
        return OK

    def safe_output(self) -> None:
        """Valve null, holding valve closed: one more plant sample with that command (if open). The valve's
        enable stays as it is (on): this is a command, not a loss of the enable."""
        if self._open:
            try:
                self.plant.step(0.0, holding_valve_open=False)
                self._stepped = True
            except Exception:  # noqa: BLE001 - a shutdown path must not fail
                pass

    def close(self) -> None:
        self.safe_output()
        self._open = False


__all__ = ["InProcessIO"]
