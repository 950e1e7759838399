"""``SafetyMonitor``: the safety monitors as one declared RtLoop monitor.

It never gets the loop. It declares the signals it reads (:attr:`SafetyMonitor.inputs`: the measurement x1,
p1, p2 and whether it is fresh, whether the loop is in closed loop, the last command ``u_v``, the pipeline's
``e_m``, ``v1d_mps``, ``x2_est_mps`` -- the values of the last computed cycle, published after the previous
limit stage -- and the backend's ``io_emcy_code``, ``io_heartbeat_lost``, ``io_status_lost``) and the bits it
may set (:data:`~presscontrol.safety.faults.SAFETY_BITS`). The loop binds the names when it is built: a
renamed pipeline column fails there, naming it (before, a missing name fell back to -1 and silently switched
the following-error, over-speed and frozen-sensor checks off). Each cycle ``check(sig)`` updates every monitor
and returns the bits whose condition is present; the loop latches them, and on the edge of a fault whose
reaction is ``controlled_stop`` (:class:`~presscontrol.safety.table.FaultTable`, the loop's ``hold_mask``) asks the
pipeline to ``hold()`` (the loop's business, not the monitor's).

Still pure numbers: no I/O, no clock, no logging; list reads and float arithmetic per call.
"""

from __future__ import annotations

import math

from presscontrol.errors import ConfigError
from presscontrol.safety import faults as F
from presscontrol.safety.monitors import FollowingError, ForceBalance, Frozen, HighLimit, Window
from presscontrol.safety.table import FaultTable


class SafetyMonitor:
    """Build once from the safety params and the press and sensor records; pass it to
    ``RtLoop(monitors=(..., monitor), hold_mask=monitor.hold_mask)`` (the loop binds its inputs)."""

    name = "safety"
    names = dict(F.SAFETY_FAULT_NAMES)
    bits = F.SAFETY_BITS
    #: the signals read, in the order of ``bind``'s slots
    inputs = ("x1_m", "p1_pa", "p2_pa", "fresh", "enabled", "u_v", "e_m", "v1d_mps", "x2_est_mps",
              "io_emcy_code", "io_heartbeat_lost", "io_status_lost")

    __slots__ = ("table", "hold_mask", "on", "a1", "a2", "fe", "op1", "op2",
                 "force", "speed", "tp1", "tp2", "tx1", "fz1", "fz2", "fzx", "v_min", "u_min", "last", "emcy_x1", "emcy_p1", "emcy_p2",
                 "plaus", "residual_n", "s_x1", "s_p1", "s_p2", "s_fresh", "s_en", "s_u", "s_e", "s_v1d", "s_x2",
                 "s_emcy", "s_hb", "s_st", "get")

    def __init__(self, params, press, sensors, columns=None):
        self.table = FaultTable(params)
        self.hold_mask = self.table.hold_mask
        self.on = bool(params.enabled)
        self.a1 = float(press.area_cap_m2)
        self.a2 = float(press.area_rod_m2)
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
        # not bound yet (bind() is the loop's, when it is built): check() fails rather than read a wrong slot
        self.s_x1 = self.s_p1 = self.s_p2 = self.s_fresh = self.s_en = self.s_u = None
        self.s_e = self.s_v1d = self.s_x2 = self.s_emcy = self.s_hb = self.s_st = None
        self.get = None
        if columns is not None:  # stand-alone use (tests): the signal vector is given by its names
            self.bind_names(columns)

    def bind(self, slots, read=None) -> None:
        """The index of each of :attr:`inputs` in the loop's signal vector (RtLoop calls it when built) and
        ``read(sig)``, the tuple of their values in that order (the loop's is one C call, operator.itemgetter)."""
        slots = tuple(int(k) for k in slots)
        if len(slots) != len(self.inputs):
            raise ValueError(f"SafetyMonitor.bind: {len(slots)} slots for {len(self.inputs)} inputs {self.inputs}")
        (self.s_x1, self.s_p1, self.s_p2, self.s_fresh, self.s_en, self.s_u, self.s_e, self.s_v1d, self.s_x2,
         self.s_emcy, self.s_hb, self.s_st) = slots
        self.get = read if read is not None else (lambda sig: tuple([sig[k] for k in slots]))

    def bind_names(self, names) -> None:
        """Bind to a signal vector given by its names; a missing input raises ConfigError naming it."""
        names = tuple(names)
        missing = [n for n in self.inputs if n not in names]
        if missing:
            raise ConfigError([(f"monitor {self.name} input", n, "a signal of the vector: " + ", ".join(names))
                               for n in missing])
        self.bind([names.index(n) for n in self.inputs])

    def check(self, sig) -> int:
        if not self.on:
            return 0
        x1, p1, p2, fresh, enabled, u, e, v1d, x2, code, hb, st = self.get(sig)
        fresh = fresh != 0.0
        enabled = enabled != 0.0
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
        code = int(code)
        if code:
            if code == self.emcy_p1:
                bits |= F.P1_TRANSDUCER
            elif code == self.emcy_p2:
                bits |= F.P2_TRANSDUCER
            elif code == self.emcy_x1:
                bits |= F.X1_TRANSDUCER
        # the node that carries the feedback: its heartbeat and status PDO (the backend enforces the frame
        # map's timeouts and holds the node-id while one has run out)
        if hb:
            bits |= F.HEARTBEAT_LOST
        if st:
            bits |= F.STATUS_PDO_LOST
        ok1 = tp1.count == 0
        ok2 = tp2.count == 0
        okx = tx1.count == 0
        if not enabled:
            v1d = 0.0
        elif v1d - v1d != 0.0:
            v1d = 0.0
        # analytic redundancy: at rest, out of contact, the chamber forces carry the weight (and the known load)
        if self.plaus.update(x1, p1, p2, v1d, fresh and ok1 and ok2 and okx, enabled):
            bits |= F.PRESSURE_IMPLAUSIBLE
        self.residual_n = self.plaus.residual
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
        if self.fe.update(e, v1d, enabled and okx):
            bits |= F.FOLLOWING_ERROR
        if not enabled:
            x2 = 0.0
        v = x2 if x2 >= 0.0 else -x2
        sp = self.speed
        if (sp.count or not v <= sp.limit) and sp.update(v):
            bits |= F.OVER_SPEED
        self.last = bits
        return bits


class FunctionMonitor:
    """A small declared monitor from a function: ``fn(*values) -> fault bits``, called with the values of
    ``inputs`` (in that order) each cycle; bits outside ``bits`` are dropped by the loop. It allocates a tuple
    per call: for extensions and tests, not for the production cycle's monitors."""

    __slots__ = ("name", "inputs", "bits", "names", "fn", "slots")

    def __init__(self, name: str, inputs, fn, bits: int = 0, names=None):
        self.name = str(name)
        self.inputs = tuple(inputs)
        self.fn = fn
        self.bits = int(bits)
        self.names = dict(names or {})
        self.slots = None

    def bind(self, slots, read=None) -> None:
        self.slots = tuple(slots)

    def check(self, sig) -> int:
        return self.fn(*[sig[k] for k in self.slots]) or 0


def safety_monitor(press_config) -> SafetyMonitor:
    """The safety monitor of a press configuration (a config without a ``safety:`` section gets the declared
    defaults)."""
    from presscontrol.safety.params import SafetyParams

    sp = getattr(press_config, "safety", None) or SafetyParams()
    return SafetyMonitor(sp, press_config.press, press_config.sensors)


def safety_loop_kwargs(press_config, monitors=()) -> dict:
    """``RtLoop`` keyword arguments that add the safety monitor to ``monitors`` (after them): ``monitors``,
    ``hold_mask`` (the loop binds the monitor's inputs to its columns when it is built)."""
    mon = safety_monitor(press_config)
    return {"monitors": tuple(monitors) + (mon,), "hold_mask": mon.hold_mask}


__all__ = ["SafetyMonitor", "FunctionMonitor", "safety_monitor", "safety_loop_kwargs"]
