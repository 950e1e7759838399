"""Operator commands: talk to ``pressd`` over its UNIX socket (JSON lines; docs/operating.md).

``status``, ``enable``, ``disable``, ``start``, ``stop``, ``jog``, ``reset``, ``capture``, ``cycle``. Operators type mm and mm/s;
the wire protocol is SI (m, m/s). Exit status: 0 done; 1 refused by the daemon (its reason is printed);
2 bad input; 3 the daemon is not reachable (the socket path is named).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import sys
import time

DEFAULT_SOCKET = os.environ.get("PRESSD_SOCKET", "/run/presscontrol/pressd.sock")
EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_UNREACHABLE = 0, 1, 2, 3


class Unreachable(Exception):
    pass


class Connection:
    def __init__(self, path: str, timeout_s: float = 3.0):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        try:
            self.sock.connect(path)
        except OSError as exc:
            self.sock.close()
            raise Unreachable(f"pressd is not reachable at {path} ({exc.strerror or exc}); is the service running "
                              f"(systemctl status pressd) and may you use the socket (group)?") from None
        self.buf = b""

    def request(self, req: dict) -> dict:
        try:
            self.sock.sendall((json.dumps(req) + "\n").encode())
            while b"\n" not in self.buf:
                data = self.sock.recv(65536)
                if not data:
                    raise Unreachable(f"pressd at {self.path} closed the connection")
                self.buf += data
        except socket.timeout:
            raise Unreachable(f"pressd at {self.path} did not answer in time") from None
        except OSError as exc:
            raise Unreachable(f"pressd at {self.path}: {exc}") from None
        line, self.buf = self.buf.split(b"\n", 1)
        try:
            rep = json.loads(line)
        except ValueError:
            raise Unreachable(f"pressd at {self.path} answered something that is not a JSON line") from None
        if not isinstance(rep, dict):
            raise Unreachable(f"pressd at {self.path} answered something that is not a JSON object")
        return rep

    def close(self):
        self.sock.close()


def _usage(cmd, msg) -> int:
    print(f"pressctl {cmd}: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _one(args, req: dict) -> int:
    try:
        c = Connection(args.socket)
        try:
            rep = c.request(req)
            if rep.get("ok") and getattr(args, "wait", False) and not getattr(args, "json", False):
                _print_reply(args, rep, req["cmd"])
                from presscontrol.ui import wait_motion

                return wait_motion(c.request, args.command, args.wait_timeout)
        finally:
            c.close()
    except Unreachable as exc:
        print(f"pressctl {req['cmd']}: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    return _print_reply(args, rep, req["cmd"])


def _print_reply(args, rep: dict, cmd: str = "?") -> int:
    from presscontrol.viz import in_operator_units

    cmd = rep.get("cmd") or cmd
    if getattr(args, "json", False):
        print(json.dumps(rep))
    elif rep.get("ok"):
        print(f"{cmd}: ok" + (f" (state {rep['state']})" if rep.get("state") else ""))
    else:
        print(f"pressctl {cmd}: refused: {in_operator_units(str(rep.get('error')))}", file=sys.stderr)
    return EXIT_OK if rep.get("ok") else EXIT_REFUSED


def _fmt(v, scale=1.0, nd=3, unit=""):
    if v is None:
        return "-"
    return f"{v * scale:.{nd}f}{unit}"


def cmd_status(args) -> int:
    try:
        c = Connection(args.socket)
        try:
            rep = c.request({"cmd": "status"})
        finally:
            c.close()
    except Unreachable as exc:
        print(f"pressctl status: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    if args.json:
        print(json.dumps(rep))
        return EXIT_OK if rep.get("ok") else EXIT_REFUSED
    if rep.get("state") == "STARTING":
        print("state      STARTING (the RT loop has not reported yet)")
        return EXIT_OK
    from presscontrol.viz import nmt_name

    lines = [
        f"state      {rep['state']}" + ("" if rep.get("rt_alive", True) else "   (RT loop not reporting!)"),
        f"faults     {', '.join(rep['faults']) or 'none'}" + (f"   (present now: {', '.join(rep['active_faults'])})" if rep.get("active_faults") else ""),
        f"position   {_fmt(rep['x1_m'], 1e3, 3, ' mm')}   reference {_fmt(rep['x1d_m'], 1e3, 3, ' mm')}   target {_fmt(rep['target_m'], 1e3, 3, ' mm')}",
        f"velocity   {_fmt(rep.get('x2_est_mps'), 1e3, 2, ' mm/s')}   reference {_fmt(rep.get('v1d_mps'), 1e3, 2, ' mm/s')}",
        f"force      {_fmt(rep.get('force_n'), 1e-3, 2, ' kN')} (A1 p1 - A2 p2)",
        f"pressures  p1 {_fmt(rep['p1_pa'], 1e-5, 2, ' bar')}   p2 {_fmt(rep['p2_pa'], 1e-5, 2, ' bar')}",
        f"command    {_fmt(rep['u_v'], 1.0, 4, ' V')}   holding valve {'open' if rep['holding_valve_open'] else 'closed'}",
        f"soft lim   [{_fmt(rep['soft_min_m'], 1e3, 1)}, {_fmt(rep['soft_max_m'], 1e3, 1)}] mm",
        f"loop       cycle {rep['cycle']}  period {_fmt(rep['period_us'], 1, 0, ' us')} (max {_fmt(rep['period_max_us'], 1, 0, ' us')})  "
        f"lateness {_fmt(rep['lateness_us'], 1, 0, ' us')} (max {_fmt(rep['lateness_max_us'], 1, 0, ' us')})  overruns {rep['overruns']}  missed {rep['missed_slots']}",
        f"io         {rep.get('backend')}  rx {rep['io_rx_frames']:.0f}  tx {rep['io_tx_frames']:.0f}  tx_fail {rep['io_tx_fail']:.0f}  "
        f"bus_off {rep['io_bus_off']:.0f}  node {nmt_name(rep['io_device_state'])}  sensor_age {_fmt(rep['io_sensor_age_s'], 1e3, 1, ' ms')}",
    ]
    from presscontrol.devices.backend import format_nodes

    lines += format_nodes(rep.get("nodes") or [])
    cyc = rep.get("press_cycle")
    if cyc:
        lines.append(f"cycle      {cyc.get('recipe')}  part {cyc.get('part_id') or '-'}  "
                     + (f"step {cyc.get('step') or '-'} ({cyc.get('phase') or '-'})  force {_fmt(rep.get('force_n'), 1e-3, 2, ' kN')}  "
                        f"peak {_fmt(rep.get('cycle_peak_force_n'), 1e-3, 2, ' kN')}  {_fmt(rep.get('cycle_elapsed_s'), 1, 2, ' s')}"
                        if cyc.get("running") else "not running"))
    res = rep.get("results") or {}
    if res.get("db"):
        last = res.get("last") or {}
        lines.append(f"results    {res.get('stored', 0)} stored, {res.get('failed', 0)} failed, next cycle {res.get('next_cycle')}"
                     + (f"; last: cycle {last.get('cycle') or '-'} {str(last.get('result') or '?').upper()}" if last else "")
                     + (f"; STORE ERROR: {res['error']}" if res.get("error") else ""))
    lines += _condition_lines(rep)
    print("\n".join(lines))
    return EXIT_OK


def _condition_lines(rep: dict) -> list[str]:
    """Condition monitoring (warnings, never faults; docs/condition-monitoring.md) and the identification stroke."""
    out = []
    cond = rep.get("condition") or {}
    if cond.get("enabled"):
        tr, com = cond.get("trend") or {}, cond.get("commissioning") or {}
        lpm = 1e7 * 6e4  # m^3/(s Pa) -> L/min through one edge at a 100 bar drop (the operator's units)
        out.append(f"condition  leakage {_fmt(tr.get('leakage'), lpm, 3, ' L/min')} per edge at a 100-bar drop (commissioning "
                   f"{_fmt(com.get('leakage'), lpm, 3, ' L/min')})   friction {_fmt(tr.get('friction_n'), 1.0, 0, ' N')} "
                   f"(commissioning {_fmt(com.get('friction_n'), 1.0, 0, ' N')})   rows {cond.get('intervals', 0)}")
        for w in cond.get("warnings") or []:
            out.append(f"WARNING    {w.get('text')}")
    idn = rep.get("identify") or {}
    if idn.get("running"):
        out.append(f"identify   running {idn['running'].get('recipe')}")
    elif idn.get("last"):
        last = idn["last"]
        out.append(f"identify   last stroke {'done' if last.get('done') else 'ended: ' + str(last.get('reason'))}: {last.get('path')}"
                   + (f" (NOT WRITTEN: {last['error']})" if last.get("error") else ""))
    return out


def cmd_simple(args) -> int:
    return _one(args, {"cmd": args.command})


def cmd_start(args) -> int:
    if not (math.isfinite(args.to) and math.isfinite(args.speed) and args.speed > 0):
        return _usage("start", f"--to {args.to} mm and --speed {args.speed} mm/s must be finite, the speed > 0")
    return _one(args, {"cmd": "start", "to_m": args.to * 1e-3, "speed_mps": args.speed * 1e-3})


def cmd_jog(args) -> int:
    if not math.isfinite(args.velocity) or args.velocity == 0.0:
        return _usage("jog", f"--velocity {args.velocity} mm/s must be finite and non-zero")
    if args.distance is not None:
        if not (math.isfinite(args.distance) and args.distance > 0):
            return _usage("jog", f"--distance {args.distance} mm must be > 0 (the direction is the velocity's sign)")
        return _one(args, {"cmd": "jog", "velocity_mps": args.velocity * 1e-3, "distance_m": args.distance * 1e-3})
    if args.wait:
        return _usage("jog", "--wait needs --distance (a continuous jog runs while the command runs)")
    if not (0.02 <= args.lease <= 1.0):
        return _usage("jog", f"--lease {args.lease} s must be in [0.02, 1] s")
    if args.seconds is not None and not (args.seconds > 0):
        return _usage("jog", f"--seconds {args.seconds} must be > 0")
    # continuous jog: renew the lease while running; Ctrl-C, SIGTERM or --seconds end it (jog_end), and if
    # this process dies the lease runs out in the loop by itself. The renewals say so ("renew"): once the
    # lease has run out (this process was frozen, the daemon stalled) a renewal is refused, never a restart.
    req = {"cmd": "jog", "velocity_mps": args.velocity * 1e-3, "lease_s": args.lease}
    renew = dict(req, renew=True)
    stop = {"flag": False}

    def _term(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    old = signal.signal(signal.SIGTERM, _term)
    try:
        c = Connection(args.socket)
    except Unreachable as exc:
        print(f"pressctl jog: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    t_end = None if args.seconds is None else time.monotonic() + args.seconds
    rc = EXIT_OK
    try:
        rep = c.request(req)
        if not rep.get("ok"):
            return _print_reply(args, rep, "jog")
        print(f"jogging at {args.velocity:g} mm/s (Ctrl-C to stop)", file=sys.stderr)
        period = args.lease / 3.0
        while not stop["flag"] and (t_end is None or time.monotonic() < t_end):
            time.sleep(period)
            rep = c.request(renew)
            if not rep.get("ok"):
                print(f"pressctl jog: ended by the daemon: {rep.get('error')}", file=sys.stderr)
                rc = EXIT_REFUSED
                break
    except KeyboardInterrupt:
        pass
    except Unreachable as exc:
        print(f"pressctl jog: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        try:
            c.request({"cmd": "jog_end"})
        except (Unreachable, OSError, ValueError):
            pass
        c.close()
        signal.signal(signal.SIGTERM, old)
    print("jog ended", file=sys.stderr)
    return rc


def cmd_capture(args) -> int:
    req = {"cmd": "capture"}
    if args.seconds is not None:
        req["seconds"] = args.seconds
    if args.out is not None:
        # a bare name is a file in the daemon's record directory; a path must be that directory's, absolute
        # (the daemon's working directory is not ours)
        req["out"] = os.path.abspath(args.out) if "/" in args.out else args.out
    try:
        c = Connection(args.socket, timeout_s=args.timeout)
        try:
            rep = c.request(req)
        finally:
            c.close()
    except Unreachable as exc:
        print(f"pressctl capture: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    if getattr(args, "json", False):
        print(json.dumps(rep))
    elif rep.get("ok"):
        print(rep["path"])
        print(f"capture: {rep.get('rows', 0)} cycles, t_s {rep.get('t_from_s')} .. {rep.get('t_to_s')} s "
              f"({rep.get('span_s')} s)", file=sys.stderr)
    else:
        print(f"pressctl capture: refused: {rep.get('error')}", file=sys.stderr)
    return EXIT_OK if rep.get("ok") else EXIT_REFUSED


def _wait_options(p) -> None:
    p.add_argument("--wait", action="store_true", help="wait for the move to end, show its progress, then the final "
                                                       "position and error (Ctrl-C sends stop); exit 1 if it ended otherwise")
    p.add_argument("--wait-timeout", type=float, default=600.0, metavar="S", help="--wait: longest wait [s] (default 600)")


def _progress(rep: dict) -> str:
    cyc = rep.get("press_cycle") or {}
    step = cyc.get("step") or "-"
    ph = cyc.get("phase")
    return (f"{rep.get('state', '?'):8s} step {step}{f' ({ph})' if ph else ''}   force {_fmt(rep.get('force_n'), 1e-3, 2, ' kN')}"
            f"   position {_fmt(rep.get('x1_m'), 1e3, 3, ' mm')}")


def cmd_cycle(args) -> int:
    """One press cycle: the daemon checks the recipe against its press configuration and runs it; --wait
    shows the progress and the part's result (Ctrl-C: stop = decompress, then hold)."""
    path = os.path.abspath(args.recipe)
    if not os.path.isfile(path):
        return _usage("cycle", f"--recipe {args.recipe}: no such file")
    if args.part_id is not None and not (0 < len(args.part_id) <= 128 and args.part_id.isprintable()):
        return _usage("cycle", f"--part-id {args.part_id!r}: 1 to 128 printable characters")
    if not (args.timeout > 0):
        return _usage("cycle", f"--timeout {args.timeout} must be > 0")
    req = {"cmd": "cycle", "recipe": path}
    if args.part_id is not None:
        req["part_id"] = args.part_id
    try:
        c = Connection(args.socket)
    except Unreachable as exc:
        print(f"pressctl cycle: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    try:
        before = c.request({"cmd": "status"}).get("results") or {}
        seen = int(before.get("stored") or 0) + int(before.get("failed") or 0)
        rep = c.request(req)
        if not rep.get("ok"):
            rc = _print_reply(args, rep)
            err = str(rep.get("error", ""))
            return EXIT_USAGE if err.startswith(("field 'recipe'", "field 'part_id'")) else rc
        if not args.wait:
            return _print_reply(args, rep)
        if not args.json:
            print(f"cycle: {rep.get('recipe')} v{rep.get('recipe_version')} started (steps: "
                  f"{', '.join(rep.get('steps') or [])}; Ctrl-C stops: decompress, then hold)", file=sys.stderr)
        t_end = time.monotonic() + args.timeout
        last_line, last_print = "", 0.0
        try:
            while True:
                st = c.request({"cmd": "status"})
                res = st.get("results") or {}
                if st.get("state") != "CYCLE" and int(res.get("stored") or 0) + int(res.get("failed") or 0) > seen:
                    break
                if time.monotonic() > t_end:
                    print(f"pressctl cycle: no result after {args.timeout:g} s (state {st.get('state')})", file=sys.stderr)
                    return EXIT_REFUSED
                line = _progress(st)
                now = time.monotonic()
                if not args.json and (line != last_line and now - last_print >= 0.2 or now - last_print >= 1.0):
                    print(line, file=sys.stderr)
                    last_line, last_print = line, now
                time.sleep(0.1)
        except KeyboardInterrupt:
            r = c.request({"cmd": "stop"})
            print(f"pressctl cycle: interrupted: stop {'sent (decompress, then hold)' if r.get('ok') else 'refused: ' + str(r.get('error'))}",
                  file=sys.stderr)
            return EXIT_REFUSED
        last = res.get("last") or {}
        if args.json:
            print(json.dumps({"ok": True, "cmd": "cycle", "state": st.get("state"), "faults": st.get("faults"), **last,
                              "store_error": None if last.get("stored") else res.get("error")}))
        else:
            print(f"result {last.get('result', '?').upper()}   peak force {_fmt(last.get('peak_force_n'), 1e-3, 2, ' kN')}"
                  + (f"   ({last['nok_reason']})" if last.get("nok_reason") else ""))
            if last.get("stored"):
                print(f"stored as cycle {last.get('cycle')} in {res.get('db')}")
            else:
                print(f"NOT STORED: {res.get('error')}", file=sys.stderr)
            if st.get("faults"):
                print(f"faults: {', '.join(st['faults'])}", file=sys.stderr)
        return EXIT_OK if last.get("stored") and last.get("result") == "ok" else EXIT_REFUSED
    except Unreachable as exc:
        print(f"pressctl cycle: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    finally:
        c.close()


def add_parser(sub) -> None:
    def common(p, json_flag=True):
        p.add_argument("--socket", default=DEFAULT_SOCKET, metavar="PATH",
                       help=f"pressd's socket (default {DEFAULT_SOCKET}; env PRESSD_SOCKET)")
        if json_flag:
            p.add_argument("--json", action="store_true", help="print the daemon's reply as JSON")

    p = sub.add_parser("status", help="pressd: state, faults, position, pressures, command, loop timing, io health")
    common(p)
    p.set_defaults(func=cmd_status)
    for name, text in (("enable", "pressd: close the loop and hold the present position (needs no fault and valid feedback)"),
                       ("disable", "pressd: valve null, holding valve closed"),
                       ("stop", "pressd: controlled stop of a move or jog, then hold"),
                       ("reset", "pressd: clear latched faults whose cause is gone (the axis stays disabled)")):
        p = sub.add_parser(name, help=text)
        common(p)
        p.set_defaults(func=cmd_simple)
    p = sub.add_parser("start", help="pressd: a jerk-limited move to a position (mm, mm/s)")
    p.add_argument("--to", type=float, required=True, metavar="MM", help="target position [mm] (within the soft limits)")
    p.add_argument("--speed", type=float, required=True, metavar="MMPS", help="speed limit of the move [mm/s]")
    _wait_options(p)
    common(p)
    p.set_defaults(func=cmd_start)
    p = sub.add_parser("jog", help="pressd: jog (continuous with a deadman lease, or incremental with --distance); mm, mm/s")
    p.add_argument("--velocity", type=float, required=True, metavar="MMPS", help="jog velocity [mm/s] (+ = down, toward larger x)")
    p.add_argument("--distance", type=float, default=None, metavar="MM", help="incremental jog of this length [mm] in the velocity's direction")
    p.add_argument("--lease", type=float, default=0.2, metavar="S", help="continuous jog: deadman lease [s], renewed every lease/3 (default 0.2)")
    p.add_argument("--seconds", type=float, default=None, metavar="S", help="continuous jog: end after this long [s] (default: until Ctrl-C)")
    _wait_options(p)
    common(p)
    p.set_defaults(func=cmd_jog)
    p = sub.add_parser("cycle", help="pressd: one press cycle from a recipe (checked by the daemon against its press); "
                                     "--wait shows step, force and position, then the part's result")
    p.add_argument("--recipe", required=True, metavar="FILE", help="press-cycle recipe (config/recipes/*.yaml)")
    p.add_argument("--part-id", default=None, metavar="SN", help="serial number stored with the part")
    p.add_argument("--wait", action="store_true", help="show the progress and the result (exit 0 only for an OK part, stored)")
    p.add_argument("--timeout", type=float, default=300.0, metavar="S", help="--wait: longest wait for the result [s] (default 300)")
    common(p)
    p.set_defaults(func=cmd_cycle)
    p = sub.add_parser("capture", help="pressd: write the last N seconds of per-cycle rows (every column, every cycle) "
                                       "to a CSV now; prints its path")
    p.add_argument("--seconds", type=float, default=None, metavar="S",
                   help="how much [s] (default 10, at most the daemon's capture_ring_s)")
    p.add_argument("--out", default=None, metavar="NAME",
                   help="a NEW file name in pressd's record directory (letters, digits, '._+-', ending in .csv; or its "
                        "path there); never overwritten (default: capture-<time>-ondemand.csv there)")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="longest wait for the file [s] (default 60)")
    common(p)
    p.set_defaults(func=cmd_capture)
