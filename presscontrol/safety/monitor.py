"""``SafetyMonitor``: the safety monitors as one ``RtLoop(monitors=...)`` callable.

Each cycle (supervise stage) it reads the loop's feedback (``loop.fb``: x1, p1, p2, fresh), the loop's last
command (``loop.u_v``), whether it is enabled, and the pipeline's values named by ``pipeline.columns``
(``e_m`` or ``x1d_m``, ``v1d_mps``, ``x2_est_mps``: the values of the last computed cycle, published after
the previous limit stage), updates every monitor and returns the bits whose condition is present. The loop
latches them. A fault whose reaction is ``hold`` (:class:`~presscontrol.safety.table.FaultTable`) asks the
pipeline to ``hold()`` on its rising edge; the loop, given ``hold_mask=monitor.hold_mask``, does not force
safe outputs for those bits while the feedback stays valid.

Still pure numbers: no I/O, no clock, no logging; plain attribute reads and float arithmetic per call.
"""

from __future__ import annotations

import math

from presscontrol.safety import faults as F
from presscontrol.safety.monitors import FollowingError, ForceBalance, Frozen, HighLimit, Window
from presscontrol.safety.table import FaultTable


class SafetyMonitor:
    """Build once from the safety params, the press and sensor records and the pipeline; pass it to
    ``RtLoop(monitors=(..., monitor), monitor_names=monitor.names, hold_mask=monitor.hold_mask)``."""

    names = dict(F.SAFETY_FAULT_NAMES)

    __slots__ = ("table", "hold_mask", "on", "a1", "a2", "i_e", "i_x1d", "i_v1d", "i_x2", "fe", "op1", "op2",
                 "force", "speed", "tp1", "tp2", "tx1", "fz1", "fz2", "fzx", "v_min", "u_min", "last", "emcy_x1", "emcy_p1", "emcy_p2",
                 "plaus", "residual_n")

    def __init__(self, params, press, sensors, pipeline=None, columns=None):
        self.table = FaultTable(params)
        self.hold_mask = self.table.hold_mask
        self.on = bool(params.enabled)
        self.a1 = float(press.area_cap_m2)
        self.a2 = float(press.area_rod_m2)
        cols = tuple(columns if columns is not None else getattr(pipeline, "columns", ()))

        def idx(name):
            return cols.index(name) if name in cols else -1

        self.i_e = idx("e_m")
        self.i_x1d = idx("x1d_m")
        self.i_v1d = idx("v1d_mps")
        self.i_x2 = idx("x2_est_mps")
        sp = params
        self.fe = FollowingError(sp.following_error_m, sp.following_error_per_speed_s, sp.following_error_delay_cycles)
        self.op1 = HighLimit(sp.p1_max_pa, sp.pressure_delay_cycles)
        self.op2 = HighLimit(sp.p2_max_pa, sp.pressure_delay_cycles)
        self.force = Window(sp.force_min_n, sp.force_max_n, sp.force_delay_cycles)
        self.speed = HighLimit(sp.velocity_max_mps, sp.velocity_delay_cycles)
        pr = sensors.pressure
        rng = float(pr.range_pa)
        m = float(sp.pressure_margin_pa)
        d = sp.transducer_delay_cycles
        self.tp1 = Window(-m, rng + m, d, nan_is_out=True)
        self.tp2 = Window(-m, rng + m, d, nan_is_out=True)
        mx = float(sp.position_margin_m)
        self.tx1 = Window(-mx, float(press.stroke_m) + mx, d, nan_is_out=True)
        lsb_p = rng / float(2 ** int(pr.adc_bits))
        lsb_x = float(sensors.position.resolution_m) or 1e-9
        self.fz1 = Frozen(lsb_p, sp.frozen_p_cycles)
        self.fz2 = Frozen(lsb_p, sp.frozen_p_cycles)
        self.fzx = Frozen(lsb_x, sp.frozen_x1_cycles)
        self.v_min = float(sp.frozen_v_min_mps)
        self.u_min = float(sp.frozen_u_min_v) if sp.frozen_u_min_v > 0.0 else math.inf
        # the node's own diagnosis (EMCY codes; 0 = not used): -1 never matches a received code
        self.emcy_x1 = int(sp.x1_emcy_code) or -1
        self.emcy_p1 = int(sp.p1_emcy_code) or -1
        self.emcy_p2 = int(sp.p2_emcy_code) or -1
        self.plaus = ForceBalance(self.a1, self.a2, float(press.mass_kg) * float(press.gravity_mps2), sp)
        self.residual_n = 0.0
        self.last = 0

    def __call__(self, loop) -> int:
        if not self.on:
            return 0
        fb = loop.fb
        x1 = fb.x1_m
        p1 = fb.p1_pa
        p2 = fb.p2_pa
        fresh = fb.fresh
        enabled = loop.enabled
        vals = loop.pipeline.values
        bits = 0
        # transducer plausibility first: an implausible reading is not used by the other monitors. The fast
        # path of each range check (value in range, time filter already clear: update() would change nothing
        # and return False) skips the call; the monitors' states are exactly those of calling update()
        tp1, tp2, tx1 = self.tp1, self.tp2, self.tx1
        if tp1.count or not tp1.lo <= p1 <= tp1.hi:
            if tp1.update(p1):
                bits |= F.P1_TRANSDUCER
        if tp2.count or not tp2.lo <= p2 <= tp2.hi:
            if tp2.update(p2):
                bits |= F.P2_TRANSDUCER
        if tx1.count or not tx1.lo <= x1 <= tx1.hi:
            if tx1.update(x1):
                bits |= F.X1_TRANSDUCER
        # the I/O node's own transducer diagnosis: over CAN a broken wire's reading is clamped to the frame's
        # range and looks plausible, and the node's EMCY is what tells which transducer failed
        health = getattr(loop.backend, "health", None)
        code = int(health.emcy_code) if health is not None else 0
        if code:
            if code == self.emcy_p1:
                bits |= F.P1_TRANSDUCER
            elif code == self.emcy_p2:
                bits |= F.P2_TRANSDUCER
            elif code == self.emcy_x1:
                bits |= F.X1_TRANSDUCER
        # the node that carries the feedback: its heartbeat and status PDO (the backend enforces the frame
        # map's timeouts and holds the node-id while one has run out)
        if health is not None:
            if health.heartbeat_lost:
                bits |= F.HEARTBEAT_LOST
            if health.status_lost:
                bits |= F.STATUS_PDO_LOST
        ok1 = tp1.count == 0
        ok2 = tp2.count == 0
        okx = tx1.count == 0
        v1d = vals[self.i_v1d] if (enabled and self.i_v1d >= 0) else 0.0
        if v1d - v1d != 0.0:
            v1d = 0.0
        # analytic redundancy: at rest, out of contact, the chamber forces carry the weight (and the known load)
        if self.plaus.update(x1, p1, p2, v1d, fresh and ok1 and ok2 and okx, enabled):
            bits |= F.PRESSURE_IMPLAUSIBLE
        self.residual_n = self.plaus.residual
        u = loop.u_v
        moving = enabled and (v1d >= self.v_min or -v1d >= self.v_min or u >= self.u_min or -u >= self.u_min)
        if self.fz1.update(p1, moving and ok1, fresh):
            bits |= F.P1_FROZEN
        if self.fz2.update(p2, moving and ok2, fresh):
            bits |= F.P2_FROZEN
        if self.fzx.update(x1, moving and okx, fresh):
            bits |= F.X1_FROZEN
        # over-pressure / over-force on plausible readings (the same fast paths)
        v = p1 if ok1 else 0.0
        op = self.op1
        if (op.count or not v <= op.limit) and op.update(v):
            bits |= F.P1_OVER_PRESSURE
        v = p2 if ok2 else 0.0
        op = self.op2
        if (op.count or not v <= op.limit) and op.update(v):
            bits |= F.P2_OVER_PRESSURE
        v = self.a1 * p1 - self.a2 * p2 if (ok1 and ok2) else 0.0
        fw = self.force
        if (fw.count or not fw.lo <= v <= fw.hi) and fw.update(v):
            bits |= F.OVER_FORCE
        # following error and velocity: only while the loop computes
        if self.i_e >= 0:
            e = vals[self.i_e]
        elif self.i_x1d >= 0:
            e = x1 - vals[self.i_x1d]
        else:
            e = 0.0
        if self.fe.update(e, v1d, enabled and okx):
            bits |= F.FOLLOWING_ERROR
        x2 = vals[self.i_x2] if (enabled and self.i_x2 >= 0) else 0.0
        v = x2 if x2 >= 0.0 else -x2
        sp = self.speed
        if (sp.count or not v <= sp.limit) and sp.update(v):
            bits |= F.OVER_SPEED
        # a fault reacting 'hold' that is about to latch: bring the reference to rest (once, on its edge)
        new = bits & ~loop.fault_bits
        if new & self.hold_mask and enabled and not (bits & ~self.hold_mask) and not (loop.fault_bits & ~self.hold_mask):
            loop.pipeline.hold()
        self.last = bits
        return bits


__all__ = ["SafetyMonitor", "safety_loop_kwargs"]


def safety_loop_kwargs(press_config, pipeline, monitors=()) -> dict:
    """``RtLoop`` keyword arguments that add the safety monitor to ``monitors`` (after them): ``monitors``,
    ``monitor_names``, ``hold_mask``. A config without a ``safety:`` section gets the declared defaults."""
    from presscontrol.safety.params import SafetyParams

    sp = getattr(press_config, "safety", None) or SafetyParams()
    mon = SafetyMonitor(sp, press_config.press, press_config.sensors, pipeline)
    return {"monitors": tuple(monitors) + (mon,), "monitor_names": dict(SafetyMonitor.names),
            "hold_mask": mon.hold_mask}
