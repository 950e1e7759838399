"""``pressctl install``: lay out the service's files on the press PC from the installed package.

    pressctl install [--prefix DIR] [--dry-run] [--pressd PATH]

Copies what the wheel carries (:mod:`presscontrol.data`; a checkout works the same) to where systemd and
the daemon look for it (docs/deployment.md):

======================================  ===============================================  ==================
shipped                                 installed to                                     if it exists
======================================  ===============================================  ==================
systemd/pressd.service                  /etc/systemd/system/pressd.service               kept
systemd/80-can0.network, 80-can0.link   /etc/systemd/network/                            kept
config/press.yaml, config/frames/*      /etc/presscontrol/ (the configuration)           kept
systemd/presscontrol.sysusers           /usr/lib/sysusers.d/presscontrol.conf            replaced
systemd/presscontrol.tmpfiles           /usr/lib/tmpfiles.d/presscontrol.conf            replaced
config/ (templates, scenarios)          /usr/share/presscontrol/config/                  replaced
docs/*.md, docs/*.json (Grafana)        /usr/share/doc/presscontrol/                     replaced
======================================  ===============================================  ==================

Nothing under ``/etc`` is ever overwritten: a file there that differs from the shipped one is kept and
reported (the shipped version is under /usr/share/presscontrol/ to compare with). The unit's ``ExecStart``
names the ``pressd`` of this installation (``--pressd`` to override). ``--prefix DIR`` installs under DIR as
a staging root (the files' contents still name the final paths, like DESTDIR); ``--dry-run`` says what it
would do and writes nothing. The installed configuration is loaded and checked at the end. Every file gets
one line: ``new``, ``same`` (identical already), ``replaced``, ``kept`` (exists and differs; /etc only).
Then it prints the commands that activate the files (it runs none of them). Exit 0; 1 a file could not be
written or the installed configuration does not load; 2 bad arguments.
"""

from __future__ import annotations

import os
import sys
import sysconfig
from dataclasses import dataclass
from pathlib import Path

SHIPPED_PRESSD = "/opt/presscontrol/.venv/bin/pressd"
SHIPPED_DOC = "Documentation=file:///usr/share/doc/presscontrol/"


@dataclass(frozen=True)
class Item:
    src: str        # path relative to the data root (repo layout)
    dest: str       # absolute final path
    keep: bool      # an existing, different file is kept (configuration), not replaced


def plan(root: Path) -> list[Item]:
    """Every file to install, from the data root (``config/``, ``systemd/``, ``docs/`` under it)."""
    items = [
        Item("systemd/pressd.service", "/etc/systemd/system/pressd.service", True),
        Item("systemd/80-can0.network", "/etc/systemd/network/80-can0.network", True),
        Item("systemd/80-can0.link", "/etc/systemd/network/80-can0.link", True),
        Item("systemd/presscontrol.sysusers", "/usr/lib/sysusers.d/presscontrol.conf", False),
        Item("systemd/presscontrol.tmpfiles", "/usr/lib/tmpfiles.d/presscontrol.conf", False),
        Item("config/press.yaml", "/etc/presscontrol/press.yaml", True),
    ]
    for f in sorted((root / "config" / "frames").glob("*.yaml")):
        items.append(Item(f"config/frames/{f.name}", f"/etc/presscontrol/frames/{f.name}", True))
    for f in sorted((root / "config").rglob("*.yaml")):
        rel = f.relative_to(root).as_posix()
        items.append(Item(rel, "/usr/share/presscontrol/" + rel, False))
    for f in sorted([*(root / "docs").glob("*.md"), *(root / "docs").glob("*.json")]):
        items.append(Item(f"docs/{f.name}", f"/usr/share/doc/presscontrol/{f.name}", False))
    return items


def default_pressd() -> str:
    """The ``pressd`` console script of the environment this ``pressctl`` runs in."""
    return str(Path(sysconfig.get_path("scripts")) / "pressd")


def content(root: Path, item: Item, pressd: str) -> bytes:
    data = (root / item.src).read_bytes()
    if item.src == "systemd/pressd.service":
        text = data.decode()
        if SHIPPED_PRESSD not in text:
            raise RuntimeError(f"{root / item.src}: no ExecStart with {SHIPPED_PRESSD} to point at this installation")
        data = text.replace(SHIPPED_PRESSD, pressd).encode()
    return data


def install(prefix: Path, dry_run: bool, pressd: str, root: Path | None = None, out=None) -> dict:
    """Lay out the files; returns {"new": [...], "same": [...], "replaced": [...], "kept": [...]} of final paths."""
    from presscontrol.data import data_root

    root = root or data_root()
    out = out or sys.stdout
    done: dict[str, list[str]] = {"new": [], "same": [], "replaced": [], "kept": []}
    verb = "would " if dry_run else ""
    for it in plan(root):
        data = content(root, it, pressd)
        target = prefix / it.dest.lstrip("/")
        if target.is_dir():
            raise IsADirectoryError(f"{target} is a directory, expected a file (from {it.src})")
        if target.exists():
            if target.read_bytes() == data:
                what = "same"
            elif it.keep:
                what = "kept"
            else:
                what = "replaced"
        else:
            what = "new"
        done[what].append(it.dest)
        note = ""
        if what == "kept":
            note = f"  (exists and differs: not overwritten; the shipped version is /usr/share/presscontrol/{it.src})" \
                if it.src.startswith("config/") else "  (exists and differs: not overwritten)"
        print(f"{verb + what if what in ('new', 'replaced') else what:<14} {target}{note}", file=out)
        if dry_run or what in ("same", "kept"):
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name("." + target.name + ".pressctl-install")
        tmp.write_bytes(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    return done


def check_installed(prefix: Path, dry_run: bool, root: Path) -> str:
    """Load the installed press configuration (the staged one under prefix; in a dry run the shipped one)."""
    from presscontrol.config import load_press_config

    path = (root / "config" / "press.yaml") if dry_run else prefix / "etc/presscontrol/press.yaml"
    load_press_config(path)
    return str(path)


def add_parser(sub) -> None:
    p = sub.add_parser("install", help="lay out the systemd unit, sysusers, tmpfiles, networkd files, docs and "
                                       "/etc/presscontrol configuration from the installed package",
                       description=__doc__.split("\n\n")[0].strip())
    p.add_argument("--prefix", default="/", metavar="DIR",
                   help="staging root the files go under (default /); the files name the final paths")
    p.add_argument("--dry-run", action="store_true", help="say what would be written; write nothing")
    p.add_argument("--pressd", default=None, metavar="PATH",
                   help=f"the pressd the unit starts (default: this installation's, {default_pressd()})")
    p.set_defaults(func=run)


def run(args) -> int:
    from presscontrol.data import data_root
    from presscontrol.errors import ConfigError, PressControlError

    prefix = Path(args.prefix)
    if not prefix.is_absolute():
        prefix = Path.cwd() / prefix
    problems = []
    if prefix.exists() and not prefix.is_dir():
        problems.append(("--prefix", args.prefix, "a directory (this is a file)"))
    pressd = args.pressd or default_pressd()
    if not os.path.isabs(pressd):
        problems.append(("--pressd", pressd, "an absolute path"))
    elif args.pressd is None and not os.access(pressd, os.X_OK):
        problems.append(("--pressd", pressd, "an executable pressd (this installation has none; name it with --pressd)"))
    if problems:
        raise ConfigError(problems)
    root = data_root()
    staged = str(prefix) != "/"
    print(f"install: from {root} to {'the system' if not staged else prefix} "
          f"{'(dry run: nothing is written)' if args.dry_run else ''}".rstrip())
    try:
        done = install(prefix, args.dry_run, pressd, root)
    except OSError as exc:
        print(f"pressctl install: error: {exc}", file=sys.stderr)
        return 1
    try:
        checked = check_installed(prefix, args.dry_run, root)
    except PressControlError as exc:
        print(f"pressctl install: the configuration does not load: {exc}", file=sys.stderr)
        return 1
    n = {k: len(v) for k, v in done.items()}
    print(f"install: {n['new']} new, {n['replaced']} replaced, {n['same']} unchanged, {n['kept']} kept; "
          f"unit ExecStart {pressd}; configuration {checked} loads")
    if done["kept"]:
        print("install: kept (not overwritten, they differ from the shipped files): " + ", ".join(done["kept"]))
    if not args.dry_run:
        where = "" if not staged else f" (on the target system; the files are staged under {prefix})"
        print(f"next{where}:\n"
              "  systemd-sysusers && systemd-tmpfiles --create\n"
              "  systemctl daemon-reload && networkctl reload\n"
              "  systemd-analyze verify /etc/systemd/system/pressd.service\n"
              "  pressctl config check /etc/presscontrol/press.yaml\n"
              f"  {Path(pressd).with_name('pressctl')} latency --seconds 60   # commissioning, see docs/deployment.md\n"
              "  systemctl enable --now pressd")
    return 0
