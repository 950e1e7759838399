"""The safety monitors' limits, delays and reactions: the ``safety:`` section of ``config/press.yaml``.

Declared once with :func:`~presscontrol.params.param`. The defaults were checked against every shipped
scenario (paper-I/II, mismatch-I/II, hardware-I/II, workpiece) run through the RT loop with the default
controller (tests/sim/test_safety_injected.py: no trip). Peaks seen there, against the defaults:

* following error: 0.55 mm (workpiece, at the contact), <= 0.17 mm elsewhere; the limit is
  2 mm + 0.05 s x |v1d| (2.0 mm at rest, 3.6 mm at the paper's 31 mm/s, 4.5 mm at 50 mm/s), 5-cycle filter;
* p1: 14.1 MPa (workpiece, at the 14 MPa cap-side relief); p2: 17.6 MPa (workpiece return stroke; 16.6 MPa
  on the paper's upstroke, the rod-side intensification). The supply is 20 MPa and a chamber may reach it
  legitimately (ram driven against an end stop or a rigid part), so the limits are ps + 1 MPa = 21 MPa:
  above that only intensification (a trapped rod side, a pulling load) or a failed relief gets a chamber;
  3-cycle filter (the noise is 2.5 kPa rms: a 1 MPa excursion is no outlier; the 20 cycles shipped before
  made a detectable over-pressure wait 20 ms);
* force A1 p1 - A2 p2: -13.3 .. +56.8 kN (workpiece); the limits are the press's rating +5 % (105 kN; the
  cap side at 20 MPa pushes 100.5 kN) and -70 kN (the rod side at 20 MPa pulls 60.7 kN): set the tonnage
  limit of a tool lower here; 3-cycle filter;
* velocity estimate: 98 mm/s peak (workpiece, a 50 mm/s move); the limit is 150 mm/s for 20 cycles (the valve
  fully open moves the ram ~0.2 m/s: a runaway; 20, not 5: after loop stalls on a loaded machine the
  differentiated estimate swings +-300 mm/s for a few cycles, and a runaway is FOLLOWING_ERROR's in 5);
* transducers: the 4-20 mA readings of a healthy transmitter lie in -0.31 .. 25.8 MPa (3.8-20.5 mA); a
  broken wire reads -6.25 MPa, a short +32.8 MPa; the window is [-0.5 MPa, range + 0.5 MPa] (3.68-20.32 mA)
  for 3 cycles; position [-5 mm, stroke + 5 mm];
* frozen readings: the longest run of an unchanged reading while the reference moves was 3 samples (x1)
  and 5 (p1/p2); the rule counts only while |v1d| >= 2 mm/s (2 um per sample: 2 LSB of the position
  transducer), so 100 samples (x1) and 250 (p1, p2) never occur while the ram follows its reference.
  A pressure reading is checked only because the transducers' noise (2.5 kPa rms) exceeds one ADC LSB
  (381 Pa): with a quieter transducer set ``frozen_p_cycles: 0``. These counts are the rule itself, not a
  delay that could be shortened: over CAN a chamber at tank pressure reads a constant 0 Pa (the frame's
  floor), and at a move's start the ram lags its reference; a frozen x1 while driving also shows as
  FOLLOWING_ERROR (docs/operating.md, Faults);
* pressure plausibility (analytic redundancy): at rest (0.2 s within 0.1 mm, the reference at rest) between 2
  and 100 mm, |A1 p1 - A2 p2 + m g - load| > 1.5 kN for 5 cycles: a 1 MPa offset reads 5.0 kN (p1) or 3.0 kN
  (p2); healthy, the residual at rest is m g x the mass error (0.5 kN for the mismatch scenarios' +30 %) plus
  friction and damping of the creeping ram (< 0.3 kN). Not judged in motion, in contact (the workpiece at
  120 mm is below the zone), against the end stop; the tolerance must exceed the press's static friction.

Every reaction defaults to ``safe`` (valve null + holding valve closed). ``controlled_stop`` (the ram brought
to rest in closed loop and held at that position, the loop stays enabled) may be chosen for the faults that
leave the feedback intact; asking it for a fault that takes the feedback away is refused at load. (The
reaction was called ``hold`` before; that value is refused, naming ``controlled_stop``.)
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from presscontrol.params import param
from presscontrol.safety.faults import FEEDBACK_FAULTS, REACTION_KEYS, REACTIONS, RENAMED_REACTIONS

_R = REACTIONS


def _reaction(doc: str):
    return param("safe", "-", doc + ": 'safe' (valve null + holding valve closed) or 'controlled_stop' (brought to rest in closed loop and held at that position)",
                 choices=_R, renamed_choices=RENAMED_REACTIONS)


def _reaction_fb(doc: str):
    return param("safe", "-", doc + ": takes away the feedback, so only 'safe' (valve null + holding valve closed)", choices=_R,
                 renamed_choices=RENAMED_REACTIONS)


@dataclass(frozen=True)
class SafetyParams:
    """The safety monitors of the supervise stage (presscontrol/safety): limits with time filters, and the
    reaction of each fault. Every fault latches; a reset clears it only once its condition is gone."""

    enabled: bool = param(True, "-", "run the safety monitors every cycle (false: only the loop's own checks)")
    # following error
    following_error_m: float = param(2e-3, "m", "following-error limit at standstill, e0 in e_max = e0 + k_v |v1d|", 1e-6, 1.0)
    following_error_per_speed_s: float = param(0.05, "s", "speed-dependent part of the following-error limit, k_v in e_max = e0 + k_v |v1d|", 0.0, 10.0)
    following_error_delay_cycles: int = param(5, "cycles", "consecutive cycles above e_max (while enabled) that latch FOLLOWING_ERROR", 1, 1_000_000)
    # over-pressure, over-force
    p1_max_pa: float = param(2.1e7, "Pa", "cap-side pressure that latches P1_OVER_PRESSURE (default ps + 1 MPa)", 1e5, 1e9)
    p2_max_pa: float = param(2.1e7, "Pa", "rod-side pressure that latches P2_OVER_PRESSURE (default ps + 1 MPa: rod-side intensification)", 1e5, 1e9)
    pressure_delay_cycles: int = param(3, "cycles", "consecutive cycles above p1_max_pa / p2_max_pa before the fault latches", 1, 1_000_000)
    force_max_n: float = param(1.05e5, "N", "largest pressing force A1 p1 - A2 p2 (+x, downwards): the tonnage limit; above latches OVER_FORCE", 0.0, 1e8)
    force_min_n: float = param(-7.0e4, "N", "largest pulling force as a negative A1 p1 - A2 p2; below latches OVER_FORCE", -1e8, 0.0)
    force_delay_cycles: int = param(3, "cycles", "consecutive cycles outside [force_min_n, force_max_n] before OVER_FORCE latches", 1, 1_000_000)
    # velocity
    velocity_max_mps: float = param(0.15, "m/s", "|x2_est| above this (while enabled) latches OVER_SPEED", 1e-4, 100.0)
    velocity_delay_cycles: int = param(20, "cycles", "consecutive cycles above velocity_max_mps before OVER_SPEED latches", 1, 1_000_000)
    # transducer plausibility
    pressure_margin_pa: float = param(5e5, "Pa", "a pressure reading outside [-margin, sensors.pressure.range_pa + margin] is a transducer fault (broken wire < 4 mA, short / overrange > 20 mA)", 0.0, 1e8)
    position_margin_m: float = param(5e-3, "m", "a position reading outside [-margin, press.stroke_m + margin] is a transducer fault", 0.0, 1.0)
    transducer_delay_cycles: int = param(3, "cycles", "consecutive implausible readings before P1/P2/X1_TRANSDUCER latches", 1, 1000)
    # the I/O node's own transducer diagnosis (over CAN a 0 mA reading is clamped to the frame's range and looks
    # plausible; the node reports the broken wire as EMCY): the codes of the default node, CiA 301 class 0x73xx
    # "sensor", + 1 position, + 2 p1, + 3 p2 (presscontrol.frames.EMCY_SENSOR)
    x1_emcy_code: int = param(0x7301, "-", "EMCY error code with which the I/O node reports a position transducer fault: latches X1_TRANSDUCER while it stands (0 = none)", 0, 0xFFFF)
    p1_emcy_code: int = param(0x7302, "-", "EMCY error code with which the I/O node reports a p1 transducer fault (broken wire, short): latches P1_TRANSDUCER while it stands (0 = none)", 0, 0xFFFF)
    p2_emcy_code: int = param(0x7303, "-", "EMCY error code with which the I/O node reports a p2 transducer fault: latches P2_TRANSDUCER while it stands (0 = none)", 0, 0xFFFF)
    frozen_x1_cycles: int = param(100, "cycles", "fresh position samples unchanged by >= 1 LSB (sensors.position.resolution_m) while the ram should move that latch X1_FROZEN (0 = off)", 0, 1_000_000)
    frozen_p_cycles: int = param(250, "cycles", "fresh pressure samples unchanged by >= 1 ADC LSB while the ram should move that latch P1/P2_FROZEN (0 = off; needs transducer noise above one LSB)", 0, 1_000_000)
    frozen_v_min_mps: float = param(2e-3, "m/s", "the ram should move while |v1d| is at least this (the frozen-value rule counts only then)", 1e-5, 10.0)
    frozen_u_min_v: float = param(0.0, "V", "the ram should also count as moving while |u| is at least this (0 = off: a ram pressing on a rigid part may stand with a large command)", 1e-3, 100.0, zero_ok=True)
    # analytic redundancy of the pressure transducers: the force balance at rest
    plausibility_force_tol_n: float = param(1500.0, "N", "at rest, |A1 p1 - A2 p2 + m g - plausibility_load_n| above this latches PRESSURE_IMPLAUSIBLE: the static friction and unknown loads the press may hold at rest (a p1 offset of dp shows as A1 dp, 5.0 kN per MPa; p2 as A2 dp, 3.0 kN per MPa); 0 = off", 0.0, 1e7)
    plausibility_load_n: float = param(0.0, "N", "known constant force on the ram at rest besides its weight m g (press.mass_kg), positive opposing +x (e.g. a counterbalance)", -1e7, 1e7)
    plausibility_x_min_m: float = param(0.002, "m", "the force balance is checked only with the ram at rest between plausibility_x_min_m and plausibility_x_max_m: clear of the top end stop", 0.0, 10.0)
    plausibility_x_max_m: float = param(0.1, "m", "... and above the zone where the tool can touch a part (a ram at rest on a part carries an unknown contact force)", 0.0, 10.0)
    plausibility_rest_band_m: float = param(1e-4, "m", "at rest: the position stayed within this band (and, enabled, |v1d| <= band / window: 0.5 mm/s by default) for plausibility_rest_cycles; quasi-static (the holding valve closed, the ram creeps through the valve null leakage at up to ~0.3 mm/s: friction and damping then stay within a few hundred N)", 1e-7, 1.0)
    plausibility_rest_cycles: int = param(200, "cycles", "fresh samples at rest before the force balance is judged (its validity window: accelerations and pressure transients have decayed)", 1, 1_000_000)
    plausibility_delay_cycles: int = param(5, "cycles", "consecutive judged cycles outside the tolerance that latch PRESSURE_IMPLAUSIBLE", 1, 1000)
    # reactions
    feedback_lost_reaction: str = _reaction_fb("reaction to FEEDBACK_LOST (the loop's own)")
    measurement_invalid_reaction: str = _reaction_fb("reaction to MEASUREMENT_INVALID (the loop's own)")
    following_error_reaction: str = _reaction("reaction to FOLLOWING_ERROR")
    p1_over_pressure_reaction: str = _reaction("reaction to P1_OVER_PRESSURE")
    p2_over_pressure_reaction: str = _reaction("reaction to P2_OVER_PRESSURE")
    over_force_reaction: str = _reaction("reaction to OVER_FORCE")
    over_speed_reaction: str = _reaction("reaction to OVER_SPEED")
    p1_transducer_reaction: str = _reaction_fb("reaction to P1_TRANSDUCER")
    p2_transducer_reaction: str = _reaction_fb("reaction to P2_TRANSDUCER")
    x1_transducer_reaction: str = _reaction_fb("reaction to X1_TRANSDUCER")
    p1_frozen_reaction: str = _reaction_fb("reaction to P1_FROZEN")
    p2_frozen_reaction: str = _reaction_fb("reaction to P2_FROZEN")
    x1_frozen_reaction: str = _reaction_fb("reaction to X1_FROZEN")
    heartbeat_lost_reaction: str = _reaction_fb("reaction to HEARTBEAT_LOST (the I/O node's heartbeat stopped)")
    status_pdo_lost_reaction: str = _reaction_fb("reaction to STATUS_PDO_LOST (the I/O node's status PDO stopped)")
    pressure_implausible_reaction: str = _reaction_fb("reaction to PRESSURE_IMPLAUSIBLE (a pressure transducer offset)")

    def check(self):
        return reaction_problems(self)


def reaction_problems(sp) -> list:
    """(key, value, expected) for every feedback fault asked to react 'controlled_stop' (ARCHITECTURE rule 4)."""
    out = []
    for f in fields(sp):
        bit = REACTION_KEYS.get(f.name)
        if bit is None:
            continue
        v = getattr(sp, f.name)
        if v not in REACTIONS:
            new = RENAMED_REACTIONS.get(v)
            hint = f" (did you mean {new!r}? {v!r} is its old name)" if new else ""
            out.append((f.name, v, "one of " + ", ".join(repr(r) for r in REACTIONS) + hint))
        elif v != "safe" and bit & FEEDBACK_FAULTS:
            out.append((f.name, v, "'safe': this fault takes away the feedback, so it can only map to valve null + holding valve closed"))
    return out


__all__ = ["SafetyParams", "reaction_problems"]
