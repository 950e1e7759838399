"""Operator-side progress of a move: ``pressctl start --wait`` and ``pressctl jog --distance --wait``.

After the daemon accepted a move, :func:`wait_motion` polls ``status`` (10 Hz) on the same connection and
shows the progress (a line rewritten in place on a terminal, one line a second otherwise) until the axis is
at rest again, then prints the final position, the target and the error. Ctrl-C while waiting sends
``stop`` (a controlled stop, then hold): an operator who interrupts a waited move wants it to stop.

Exit status as the other operator commands: 0 the move finished and the axis holds; 1 it ended otherwise (a
fault latched, the axis was disabled, the daemon stopped, the wait timed out; the reason is printed); 3 the
daemon went away.
"""

from __future__ import annotations

import sys
import time

MOVING_STATES = ("MOVING", "STOPPING", "JOGGING")
POLL_S = 0.1
#: at rest: |velocity| below this in SETTLE_POLLS polls in a row, waited for at most SETTLE_MAX_S
SETTLE_V_MPS = 2e-4
SETTLE_POLLS = 3
SETTLE_MAX_S = 3.0


def _mm(v, nd=3) -> str:
    return "-" if v is None else f"{v * 1e3:.{nd}f}"


def progress_line(st: dict, start_m: float | None, target_m: float | None) -> str:
    x, xd = st.get("x1_m"), st.get("x1d_m")
    pct = ""
    if None not in (x, start_m, target_m) and abs(target_m - start_m) > 1e-9:
        f = min(max((x - start_m) / (target_m - start_m), 0.0), 1.0)
        n = int(round(f * 20))
        pct = f"  [{'#' * n}{'.' * (20 - n)}] {f * 100:3.0f}%"
    v = st.get("x2_est_mps")
    e = None if x is None or xd is None else (x - xd) * 1e6
    return (f"{st.get('state', '?'):<9} x {_mm(x)} mm -> {_mm(target_m)} mm"
            f"  v {'-' if v is None else f'{v * 1e3:7.2f}'} mm/s"
            f"  e(x-x1d) {'-' if e is None else f'{e:+8.1f}'} um{pct}")


def wait_motion(request, cmd: str, timeout_s: float, out=None, tty: bool | None = None) -> int:
    """Poll ``request({"cmd": "status"})`` until the accepted move ``cmd`` is over; print progress and the
    result. ``request`` raises the caller's Unreachable when the daemon goes away (propagated)."""
    out = out or sys.stderr
    tty = out.isatty() if tty is None else tty
    t0 = time.monotonic()
    first = request({"cmd": "status"})
    start_m = first.get("x1_m")
    target_m = first.get("target_m")
    seen_moving = first.get("state") in MOVING_STATES
    last_line = 0.0
    st = first
    try:
        while True:
            state = st.get("state")
            if state in MOVING_STATES:
                seen_moving = True
                if st.get("target_m") is not None:
                    target_m = st.get("target_m")
            elif state == "FAULT" or (state in ("DISABLED", "ENABLING") and seen_moving):
                _end_line(out, tty)
                print(f"pressctl {cmd}: the move ended in {state}" +
                      (f" (faults: {', '.join(st.get('faults') or [])})" if st.get("faults") else "") +
                      f" at {_mm(st.get('x1_m'))} mm", file=out)
                return 1
            elif seen_moving or time.monotonic() - t0 > 0.5:
                # at rest again (HOLDING): the move is over (a move the daemon finished within one status
                # period shows HOLDING only; the 0.5 s grace covers the status record's age)
                break
            now = time.monotonic()
            if now - t0 > timeout_s:
                _end_line(out, tty)
                print(f"pressctl {cmd}: still {state} after {timeout_s:g} s (--wait-timeout); the move goes on", file=out)
                return 1
            if tty:
                print("\r" + progress_line(st, start_m, target_m) + "\x1b[K", end="", file=out, flush=True)
            elif now - last_line >= 1.0:
                print(progress_line(st, start_m, target_m), file=out, flush=True)
                last_line = now
            time.sleep(POLL_S)
            st = request({"cmd": "status"})
    except KeyboardInterrupt:
        _end_line(out, tty)
        rep = request({"cmd": "stop"})
        print(f"pressctl {cmd}: interrupted: stop {'sent' if rep.get('ok') else 'refused: ' + str(rep.get('error'))}",
              file=out)
        return 130
    _end_line(out, tty)
    st, settled = _settle(request, st)
    x, tgt = st.get("x1_m"), target_m if target_m is not None else st.get("target_m")
    err = None if x is None or tgt is None else (x - tgt) * 1e6
    print(f"{cmd}: done in {time.monotonic() - t0:.1f} s: position {_mm(x)} mm, target {_mm(tgt)} mm, "
          f"error {'-' if err is None else f'{err:+.1f}'} um (state {st.get('state')})"
          + ("" if settled else f"; the ram was still moving after {SETTLE_MAX_S:g} s"))
    return 0


def _settle(request, st):
    """The reference is at rest (HOLDING); the ram follows within a few 10 ms. Wait until it is at rest too
    (|velocity| below SETTLE_V_MPS in SETTLE_POLLS polls in a row, at most SETTLE_MAX_S): the position an
    operator reads afterwards is the final one. (status, settled)."""
    t_end = time.monotonic() + SETTLE_MAX_S
    still = 0
    while time.monotonic() < t_end:
        time.sleep(POLL_S)
        st = request({"cmd": "status"})
        v = st.get("x2_est_mps")
        if st.get("state") != "HOLDING":
            return st, False
        still = still + 1 if v is not None and abs(v) < SETTLE_V_MPS else 0
        if still >= SETTLE_POLLS:
            return st, True
    return st, False


def _end_line(out, tty: bool) -> None:
    if tty:
        print("\r\x1b[K", end="", file=out, flush=True)
