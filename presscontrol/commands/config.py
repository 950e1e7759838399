"""``pressctl config``: check configuration files before anything runs; print the reference; list the registered
controllers (``pressctl config controllers``)."""

from __future__ import annotations

import sys


def add_parser(sub) -> None:
    p = sub.add_parser("config", help="check configuration files, print the configuration reference")
    csub = p.add_subparsers(dest="config_command", metavar="ACTION")
    csub.required = True
    c = csub.add_parser("check", help="validate press configurations, scenarios and frame maps; exit 2 on any error")
    c.add_argument("files", nargs="+", metavar="FILE", help="YAML files (press configuration, scenario or frame map)")
    c.set_defaults(func=_check)
    r = csub.add_parser("reference", help="print the configuration reference (every key, unit, default, range)")
    r.add_argument("--out", metavar="FILE", help="write it to FILE instead of stdout (docs/configuration.md)")
    r.set_defaults(func=_reference)
    k = csub.add_parser("controllers", help="list the registered controllers: gain section, force control, recorded diagnostics")
    k.add_argument("--json", action="store_true", help="print them as a JSON list")
    k.set_defaults(func=_controllers)


def controllers_table() -> list[dict]:
    """One entry per registered controller (presscontrol/control/registry.py), in registration order."""
    from presscontrol.control import registry

    return [{"name": s.name, "description": s.description,
             "gains_section": f"control.{s.name}" if s.gains is not None else None,
             "force_control": s.force_cls is not None, "paper_literal": not s.model_terms,
             "diagnostics": list(s.diag_names)} for s in registry.specs()]


def _controllers(args) -> int:
    import json

    rows = controllers_table()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        flags = ", ".join(f for f, on in (("force control", r["force_control"]), ("the paper's literal law", r["paper_literal"])) if on)
        print(f"{r['name']:<11}{r['description']}" + (f" [{flags}]" if flags else ""))
        print(f"{'':<11}gains: {r['gains_section'] or '(none)'}; diagnostics: {', '.join(r['diagnostics'])}")
    return 0


def _check(args) -> int:
    from presscontrol.config import load_any
    from presscontrol.errors import ConfigError

    status = 0
    for path in args.files:
        try:
            kind, obj = load_any(path)
        except ConfigError as exc:
            print(f"FAIL {path}:", file=sys.stderr)
            for line in str(exc).splitlines():
                print(f"  {line}", file=sys.stderr)
            status = 2
            continue
        print(f"OK   {path} ({kind})")
        for line in _describe(kind, obj):
            print(f"     {line}")
    return status


def _describe(kind, obj):
    if kind == "scenario":
        s = obj.scenario
        lo, hi = s.trajectory.span()
        yield f"{s.description or obj.name}: {s.duration_s:g} s, reference {s.trajectory.kind} {lo * 1e3:.1f}..{hi * 1e3:.1f} mm, {len(s.loads)} load(s), seed {s.seed}"
        yield f"press configuration {obj.press_path}"
    elif kind == "press configuration":
        p = obj.press
        yield f"m {p.mass_kg:g} kg, A1 {p.area_cap_m2 * 1e4:.3f} cm^2, A2 {p.area_rod_m2 * 1e4:.3f} cm^2, stroke {p.stroke_m * 1e3:g} mm, ps {p.supply_pressure_pa / 1e6:g} MPa, beta {p.bulk_modulus_pa / 1e9:g} GPa"
    elif kind == "recipe":
        yield f"{obj.name} v{obj.version}: " + " -> ".join(f"{st.name} ({st.TYPE})" for st in obj.steps)
    elif kind == "CANopen configuration":
        p = obj.params
        yield (f"bus {p.interface or '(python-can configuration)'} {p.channel or ''}, SYNC {p.sync_period_s * 1e3:g} ms; nodes "
               + ", ".join(f"{n.name} 0x{n.node_id:02X} ({n.profile})" for n in obj.params.nodes))
    elif kind == "frame map":
        from presscontrol.frames import describe

        yield from describe(obj).splitlines()


def reference_records():
    """The records documented in docs/configuration.md, in order."""
    from presscontrol.config import PressConfig
    from presscontrol.frames import FrameMapParams
    from presscontrol.cycle.recipe import Recipe
    from presscontrol.params import Scenario

    return [("Press configuration (config/press.yaml)", PressConfig), ("Scenario (config/scenarios/*.yaml)", Scenario),
            ("Recipe (config/recipes/*.yaml, docs/cycle.md)", Recipe), ("Frame map (config/frames/*.yaml)", FrameMapParams)]


def reference_text() -> str:
    from presscontrol.params import reference_markdown

    head = (
        "# Configuration reference\n\n"
        "Generated from the parameter declarations (`presscontrol/params.py` and the records beside the code that\n"
        "uses them) by `pressctl config reference --out docs/configuration.md`; a test keeps it current.\n"
        "SI units throughout; a key's unit is also the end of its name. Ranges are inclusive unless shown with\n"
        "a parenthesis; \"0 or [a, b]\" allows 0 (none, off) besides the physical range. A key whose default reads\n"
        "**required** must be in the file, and so must every key of a section marked \"required, every key\": a\n"
        "press configuration describes its own press and its protection in full (a truncated or empty file is\n"
        "refused, not read as the paper's press). Strings are at most 4096 characters, lists at most 1000 items.\n"
        "Check a file with `pressctl config check FILE...` before using it (it also checks the frame map the\n"
        "file names and the socket group; the YAML reader's limits are in `presscontrol/yamlio.py`).\n\n"
    )
    return head + reference_markdown(reference_records())


def _reference(args) -> int:
    text = reference_text()
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    else:
        sys.stdout.write(text)
    return 0
