"""Configuration fuzzing (issue 9): thousands of mutants of the shipped press configuration, scenarios and
frame map, each either accepted or refused with a ConfigError that names the file and, for every problem,
where (a key path or a line) and what was expected. Never another exception, never a hang.

Mutations: delete, duplicate or truncate lines; replace a value by a hostile one (huge, NaN, negative, zero,
denormal, wrong type, unbuildable tag, python tag, alias); insert byte garbage; nest deeply; alias bombs.
``PRESSCONTROL_FUZZ_SEED`` and ``PRESSCONTROL_FUZZ_N`` (default 2400 mutants) reproduce or widen a run; a
failure prints the seed, the mutant's number and its text.
"""

from __future__ import annotations

import os
import random
import re
import traceback
from pathlib import Path

from presscontrol.cli import main
from presscontrol.config import load_any
from presscontrol.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
PRESS = ROOT / "config" / "press.yaml"
FRAMES = ROOT / "config" / "frames" / "canopen-aio.yaml"
SCENARIOS = sorted((ROOT / "config" / "scenarios").glob("*.yaml"))
SEED = int(os.environ.get("PRESSCONTROL_FUZZ_SEED", "20261215"))
N = int(os.environ.get("PRESSCONTROL_FUZZ_N", "2400"))

HOSTILE = [
    "1" * 5000, "9" * 400, "-" + "9" * 40, "1e400", "-1e400", ".nan", ".inf", "-.inf", "5e-324", "1.0e-320",
    "-1", "-1.0", "0", "0.0", "-0.0", "1e308", "2147483648", "0x7FFFFFFFFFFFFFFF", "0o777", "0777",
    "~", "null", "''", '""', "true", "no", "[]", "{}", "[1]", "[[1]]", "{a: 1}", "{type: [1]}", "[{type: [1]}]",
    "!!float abc", "!!int x", "!!bool maybe", "!!timestamp 2020-13-45", "!!binary zz", "!!set {a, b}",
    "!!python/name:os.system", "!!python/object/apply:os.system ['true']", "!local 1", "*undefined",
    "&a 1", "2020-01-01", "'" + "x" * 3000 + "'", "é", "\t1", "1:30", "[1, 2", "{a", "'unterminated",
    "safe", "hold", "vent", "cap", "moves", "step", "contact", "csv", "rx", "tx", "pdo", "int32", "bool",
]
GARBAGE = [b"\x00", b"\xff\xfe", b"\x80", b"\xc3\x28", b"\x07", b"\x1b[31m", b"\r", b"\t", b":", b"- ", b"&", b"*",
           b"!", b"%YAML 1.1\n", b"---\n", b"...\n", b"? ", b"|", b">", b"{", b"[", b"'", b'"', b"#", b"@", b"`"]

_VALUE = re.compile(r"^(\s*(?:- )?[A-Za-z_][A-Za-z0-9_]*:[ \t]+)([^#\n]*?)([ \t]*(?:#.*)?)$")


def _seeds() -> list[tuple[str, str]]:
    press = PRESS.read_text().replace("frame_map: frames/canopen-aio.yaml", f"frame_map: {FRAMES}")
    out = [("press.yaml", press), ("frames.yaml", FRAMES.read_text())]
    for s in SCENARIOS:
        out.append((s.name, s.read_text().replace("press_config: ../press.yaml", f"press_config: {PRESS}")))
    return out


def _replace_value(rng, lines):
    idx = [i for i, ln in enumerate(lines) if _VALUE.match(ln)]
    if not idx:
        return lines
    i = rng.choice(idx)
    m = _VALUE.match(lines[i])
    lines[i] = m.group(1) + rng.choice(HOSTILE) + m.group(3) + _eol(lines[i])
    return lines


def _eol(line: str) -> str:
    return line[len(line.rstrip("\r\n")):]


def _numeric_nudge(rng, lines):
    """Keep the type, change the magnitude: scaled, negated, zeroed or made tiny."""
    idx = [i for i, ln in enumerate(lines) if (m := _VALUE.match(ln)) and re.fullmatch(r"[-+]?[0-9.]+(e[-+]?[0-9]+)?", m.group(2))]
    if not idx:
        return lines
    i = rng.choice(idx)
    m = _VALUE.match(lines[i])
    try:
        v = float(m.group(2))
    except ValueError:
        return lines
    new = rng.choice([v * 10, v * 1e6, v / 1e6, -v, 0.0, v + 1, 5e-324, v * 1e300])
    lines[i] = m.group(1) + repr(new) + m.group(3) + _eol(lines[i])
    return lines


def mutate(rng: random.Random, text: str) -> bytes:
    lines = text.splitlines(keepends=True)
    for _ in range(rng.choice((1, 1, 1, 2, 3))):
        op = rng.randrange(10)
        if op == 0 and lines:                       # delete a line
            del lines[rng.randrange(len(lines))]
        elif op == 1 and lines:                     # duplicate a line (duplicate key, or a list item)
            i = rng.randrange(len(lines))
            lines.insert(i, lines[i])
        elif op in (2, 3, 4):
            lines = _replace_value(rng, lines)
        elif op == 5:
            lines = _numeric_nudge(rng, lines)
        elif op == 6:                               # truncate
            t = "".join(lines)
            lines = [t[: rng.randrange(len(t) + 1)]]
        elif op == 7 and lines:                     # change indentation
            i = rng.randrange(len(lines))
            lines[i] = rng.choice(("", "  ", "    ", "\t")) + lines[i].lstrip()
        elif op == 8:                               # a duplicated section at the end
            heads = [ln for ln in lines if re.match(r"^[a-z_]+:", ln)]
            if heads:
                lines.append("\n" + rng.choice(heads).split(":")[0] + ": {enabled: false}\n")
        else:                                       # structure bombs, rarely
            k = rng.randrange(4)
            if k == 0:
                lines.append("\nextra: " + "[" * 1000 + "]" * 1000 + "\n")
            elif k == 1:
                lines.append("\nb0: &b0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
                    f"b{j}: &b{j} [{', '.join([f'*b{j - 1}'] * 9)}]\n" for j in range(1, 9)))
            elif k == 2:
                lines.append("\nr: &r [*r]\n")
            else:
                lines.append("\n" + "".join(f"{'  ' * j}k{j}:\n" for j in range(200)))
    data = "".join(lines).encode()
    if rng.random() < 0.12:                         # byte garbage
        for _ in range(rng.randint(1, 4)):
            at = rng.randrange(len(data) + 1)
            data = data[:at] + rng.choice(GARBAGE) + data[at:]
    return data


def _check_one(path: Path) -> str:
    """'ok' or 'refused'; raises AssertionError on any other outcome."""
    try:
        load_any(path)
    except ConfigError as exc:
        assert exc.source is not None and str(path) in str(exc), f"refusal without the file: {exc}"
        assert exc.problems, "a ConfigError with no problem"
        for where, _, expected in exc.problems:
            assert isinstance(where, str) and isinstance(expected, str) and expected
        text = str(exc)
        assert len(text) < (len(str(path)) + 800) * len(exc.problems), "an unbounded message"
        return "refused"
    return "ok"


def test_config_mutants_never_crash(tmp_path):
    rng = random.Random(SEED)
    seeds = _seeds()
    counts = {"ok": 0, "refused": 0}
    for n in range(N):
        name, text = seeds[n % len(seeds)]
        data = mutate(rng, text)
        path = tmp_path / f"m{n % 7}-{name}"
        path.write_bytes(data)
        try:
            counts[_check_one(path)] += 1
        except BaseException as exc:  # noqa: BLE001 - report the mutant whatever happened
            shown = data[:3000].decode("utf-8", "replace")
            tb = traceback.format_exc()
            raise AssertionError(f"seed {SEED}, mutant {n} of {name} ({type(exc).__name__}: {str(exc)[:500]})\n"
                                 f"{tb[-3000:]}\n--- mutant ---\n{shown}") from None
    assert counts["ok"] + counts["refused"] == N >= 2000
    assert counts["refused"] > N // 2, counts   # most mutants are nonsense and must be refused
    print(f"config fuzz: seed {SEED}, {N} mutants: {counts}")


def test_pressctl_config_check_exits_2_on_mutants(tmp_path, capsys):
    rng = random.Random(SEED + 1)
    seeds = _seeds()
    n_bad = 0
    for n in range(60):
        name, text = seeds[n % len(seeds)]
        path = tmp_path / name
        path.write_bytes(mutate(rng, text))
        status = main(["config", "check", str(path)])
        out = capsys.readouterr()
        assert status in (0, 2)
        assert "Traceback" not in out.err
        if status == 2:
            n_bad += 1
            assert f"FAIL {path}" in out.err
    assert n_bad > 0
