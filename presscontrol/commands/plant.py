"""``pressctl plant``: the simulated press as CAN devices on a (virtual) bus, for hardware-in-the-loop tests.

    pressctl plant --channel vcan0 --scenario config/scenarios/paper-II.yaml [--interface socketcan]
                   [--frame-map FILE] [--pacing wallclock|lockstep] [--command-timeout-cycles N]
                   [--duration S] [--status-file F] [--telemetry F.csv] [--fault NAME@T_S ...]
                   [--event permissive_open@T_S | permissive_close@T_S | drop_sensor_frames=N@T_S ...]

The node behaves as :mod:`presscontrol.sim.can_device` describes (pre-operational until NMT start, TPDOs on
SYNC, heartbeat, command timeout to valve null + holding valve closed, EMCY). ``--status-file`` is a JSON
snapshot (true state, applied outputs, safe state, frame counters) rewritten atomically every
``--status-interval-s`` and at exit; ``--telemetry`` a per-step CSV (``t_s, x1_true_m, ..., safe_state, ...``: the TRUE state).
Prints ``READY`` once the node is on the bus and a JSON summary at exit. SIGTERM/SIGINT stop it cleanly
(exit 0). SIGUSR1 ends lock-step for good: from then on the plant runs on the wall clock (HIL tests warm the
controller up in lock-step, then let the press run in real time, with the node's real command timeout).
"""

from __future__ import annotations

import math
import signal


def add_parser(sub) -> None:
    p = sub.add_parser("plant", help="run the simulated press as CAN devices (HIL)",
                       description="The simulated press behind the frame map, as the I/O node would behave.")
    p.add_argument("--channel", required=True, help="CAN interface (vcan0) or virtual channel name")
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario YAML (plant, sensors, loads, seed)")
    p.add_argument("--interface", default="socketcan", help="python-can interface: socketcan (default) or virtual")
    p.add_argument("--frame-map", metavar="FILE", default=None,
                   help="frame map YAML (default: the press configuration's frame_map)")
    p.add_argument("--pacing", default="wallclock", help="wallclock (1 ms steps of wall time, default) or "
                   "lockstep (one step per command frame)")
    p.add_argument("--command-timeout-cycles", type=str, default=None, metavar="N",
                   help="plant steps without a fresh command before the node forces its outputs safe "
                   "(default: the command frame's timeout_s / cycle, 5)")
    p.add_argument("--duration", type=str, default=None, metavar="S",
                   help="stop after S seconds of plant or wall time (default: run until SIGTERM/SIGINT)")
    p.add_argument("--status-file", metavar="FILE", default=None, help="JSON status snapshot, rewritten atomically")
    p.add_argument("--status-interval-s", type=str, default="0.05", metavar="S",
                   help="wall time between status snapshots (default 0.05)")
    p.add_argument("--telemetry", metavar="FILE", default=None, help="per-step CSV of the true state and outputs")
    p.add_argument("--fault", action="append", default=[], metavar="NAME@T_S",
                   help="inject a sensor fault at plant time T_S (repeatable), e.g. p1_wire_break@2.0")
    p.add_argument("--event", action="append", default=[], metavar="NAME[=N]@T_S",
                   help="a node event at plant time T_S (repeatable): permissive_open, permissive_close (the "
                   "e-stop chain input), drop_sensor_frames=N (a burst of N lost sensor frames)")
    p.add_argument("--tpdo-trigger", default="auto", help="wallclock: send TPDOs on SYNC (sync), after each "
                   "step (step) or on SYNC while SYNCs arrive (auto, default)")
    p.add_argument("--lockstep-idle-s", type=str, default="1.0", metavar="S",
                   help="lockstep: free-run on the wall clock when commands stop for S seconds (default 1.0)")
    p.set_defaults(func=run)


def _number(problems, option, text, lo, hi, integer=False, allow_inf=False):
    if text is None:
        return None
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        problems.append((option, text, f"{'an integer' if integer else 'a number'} in [{lo}, {hi}]"))
        return None
    if not (lo <= v <= hi) or (not allow_inf and not math.isfinite(v)):
        problems.append((option, text, f"{'an integer' if integer else 'a number'} in [{lo}, {hi}]"))
        return None
    return v


def parse_args_values(args):
    """The validated option values; ConfigError names each bad option."""
    from presscontrol.errors import ConfigError
    from presscontrol.sim.plant import Plant

    problems = []
    if args.interface not in ("socketcan", "virtual"):
        problems.append(("--interface", args.interface, "'socketcan' or 'virtual'"))
    if args.pacing not in ("wallclock", "lockstep"):
        problems.append(("--pacing", args.pacing, "'wallclock' or 'lockstep'"))
    if args.tpdo_trigger not in ("auto", "sync", "step"):
        problems.append(("--tpdo-trigger", args.tpdo_trigger, "'auto', 'sync' or 'step'"))
    n = _number(problems, "--command-timeout-cycles", args.command_timeout_cycles, 1, 100000, integer=True)
    duration = _number(problems, "--duration", args.duration, 1e-3, 1e9)
    interval = _number(problems, "--status-interval-s", args.status_interval_s, 1e-3, 60.0)
    idle = _number(problems, "--lockstep-idle-s", args.lockstep_idle_s, 1e-3, 1e6)
    faults = []
    names = tuple(getattr(Plant, "FAULT_NAMES", ()))
    for text in args.fault:
        name, sep, at = text.partition("@")
        try:
            at_s = float(at) if sep else math.nan
        except ValueError:
            at_s = math.nan
        if not sep or not math.isfinite(at_s) or at_s < 0 or (names and name not in names):
            problems.append(("--fault", text, f"NAME@T_S with T_S >= 0 s and NAME one of {', '.join(names)}"))
        else:
            faults.append((name, at_s))
    from presscontrol.sim.can_device import NODE_EVENTS

    events = []
    for text in args.event:
        spec, sep, at = text.partition("@")
        name, eq, count = spec.partition("=")
        try:
            at_s = float(at) if sep else math.nan
            n_ev = int(count) if eq else 1
        except ValueError:
            at_s, n_ev = math.nan, 0
        if (not sep or not math.isfinite(at_s) or at_s < 0 or name not in NODE_EVENTS or not 1 <= n_ev <= 100000
                or (eq and name != "drop_sensor_frames")):
            problems.append(("--event", text, f"NAME@T_S or drop_sensor_frames=N@T_S with T_S >= 0 s, N in "
                             f"[1, 100000] and NAME one of {', '.join(NODE_EVENTS)}"))
        else:
            events.append((name, at_s, n_ev))
    if problems:
        raise ConfigError(problems)
    return dict(events=events, timeout_cycles=n, duration=math.inf if duration is None else duration, interval=interval,
                idle=idle, faults=faults)


def run(args) -> int:
    import json

    import can

    from presscontrol.config import load_scenario
    from presscontrol.errors import ConfigError
    from presscontrol.frames import load_frame_map
    from presscontrol.io.base import IOSetupError
    from presscontrol.sim.can_device import TELEMETRY_COLUMNS, CanDevice, write_status
    from presscontrol.sim.plant import Plant

    v = parse_args_values(args)
    loaded = load_scenario(args.scenario)
    if args.frame_map:
        fm = load_frame_map(args.frame_map)
    else:
        rel = getattr(loaded.config, "frame_map", None)
        fm = load_frame_map((loaded.press_path.parent / rel) if rel else None)
    dt = fm.cycle_s or 1e-3
    plant = Plant.from_scenario(loaded, dt_s=dt)

    # what the node receives: the map's tx frames (command, SYNC, NMT)
    filters = [{"can_id": f.id, "can_mask": 0x7FF, "extended": False} for f in fm.frames_for("tx")]
    kwargs = dict(receive_own_messages=False)
    if args.interface == "socketcan":
        kwargs["can_filters"] = filters
    try:
        bus = can.Bus(interface=args.interface, channel=args.channel, **kwargs)
    except (OSError, can.CanError, ValueError, ImportError) as exc:
        raise IOSetupError(f"CAN channel {args.channel!r} ({args.interface}): cannot open it: {exc}") from None

    telemetry = None
    if args.telemetry:
        try:
            telemetry = open(args.telemetry, "w", buffering=1 << 16)
        except OSError as exc:
            bus.shutdown()
            raise ConfigError([("--telemetry", args.telemetry, f"a writable file ({exc.strerror})")]) from None
        telemetry.write(",".join(TELEMETRY_COLUMNS) + "\n")

    stop = {"flag": False, "wallclock": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    def on_usr1(signum, frame):
        stop["wallclock"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_usr1)
    dev = CanDevice(plant, fm, bus, command_timeout_cycles=v["timeout_cycles"], tpdo_trigger=args.tpdo_trigger,
                    telemetry=telemetry)
    for name, at_s in v["faults"]:
        dev.schedule_fault(name, at_s)
    for name, at_s, count in v["events"]:
        dev.schedule_event(name, at_s, count)

    def on_status(st):
        if args.status_file:
            try:
                write_status(args.status_file, st)
            except OSError:
                pass

    status_ok = True
    if args.status_file:
        try:
            write_status(args.status_file, dev.status())
        except OSError as exc:
            status_ok = False
            bus.shutdown()
            raise ConfigError([("--status-file", args.status_file, f"a writable file ({exc.strerror})")]) from None
    try:
        dev.boot()
        on_status(dev.status())  # the file shows the post-boot state (pre-operational) before READY is printed
        print(f"READY plant node 0x{fm.node_id:02X} on {args.interface} {args.channel}, pacing {args.pacing}, "
              f"command timeout {dev.command_timeout_cycles} cycles of {dt * 1e3:g} ms", flush=True)
        final = dev.run(args.pacing, duration_s=v["duration"], stop=lambda: stop["flag"], on_status=on_status,
                        status_interval_s=v["interval"], lockstep_idle_s=v["idle"],
                        to_wallclock=lambda: stop["wallclock"])
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if telemetry is not None:
            telemetry.close()
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
    if status_ok and args.status_file:
        write_status(args.status_file, final)
    print(json.dumps(final), flush=True)
    return 0
