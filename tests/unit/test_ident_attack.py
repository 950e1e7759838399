"""``pressctl identify --csv`` against hostile recordings and output paths (the attack on this wave's
identification): every bad file exits 2 naming the file and where, nothing tracebacks, nothing is read
without bound, and --out / --scenario-out never write through a symlink or over an input."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from presscontrol.cli import main
from presscontrol.ident import fit

ROOT = Path(__file__).resolve().parents[2]
CFG = str(ROOT / "config" / "press.yaml")
HEAD = "t_s,u_v,x1_m,p1_pa,p2_pa\n"


def _rows(n, row=lambda k: f"{k * 1e-3},0,0.1,1e6,1e6"):
    return "".join(row(k) + "\n" for k in range(n))


def _identify(capsys, path, *extra):
    rc = main(["identify", "--csv", str(path), "--config", CFG, *extra])
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("content,where", [
    (HEAD.encode(), "rows"),                                                    # a header only
    (b"", "line 1"),                                                            # empty
    (HEAD.encode() + b"1,2,3,4,5\n\x00\x01\x02garbage\n", "NUL"),               # binary garbage
    ("t_s,u_v,x1_m,p1_pa,p2_pa\n".encode() + b"0,0,\xff\xfe,1,1\n", "UTF-8"),    # not UTF-8
    (HEAD.encode() + _rows(2500).encode() + b"1,2\n", "numbers"),               # a short row
    (b"t_s\n" + b"".join(f"{k}\n".encode() for k in range(2500)), "u_v"),       # missing columns, one column
    (b'"unterminated\n1,2\n', "line 2"),                                        # a broken header
])
def test_a_hostile_recording_exits_2_naming_the_file(tmp_path, capsys, content, where):
    p = tmp_path / "r.csv"
    p.write_bytes(content)
    rc, err = _identify(capsys, p)
    assert rc == 2 and str(p) in err and where in err, err
    assert "Traceback" not in err


def test_a_recording_longer_than_the_declared_limit_is_refused_before_it_is_parsed(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(fit, "MAX_ROWS", 5000)
    p = tmp_path / "long.csv"
    p.write_text(HEAD + _rows(5001))
    rc, err = _identify(capsys, p)
    assert rc == 2 and "at most 5000 rows" in err
    monkeypatch.setattr(fit, "MAX_CSV_BYTES", 1000)
    rc, err = _identify(capsys, p)
    assert rc == 2 and "at most 1000 bytes" in err


@pytest.mark.parametrize("kind", ["fifo", "devzero", "dir"])
def test_a_recording_path_that_is_not_a_file_exits_2(tmp_path, capsys, kind):
    p = tmp_path / "r.csv"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "dir":
        p.mkdir()
    else:
        p = Path("/dev/zero")
    rc, err = _identify(capsys, p)
    assert rc == 2 and "--csv" in err


def test_out_never_writes_through_a_symlink_or_over_an_input(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text(HEAD + _rows(10))
    victim = tmp_path / "victim.yaml"
    victim.write_text("precious: true\n")
    link = tmp_path / "patch.yaml"
    link.symlink_to(victim)
    for flag in ("--out", "--scenario-out"):
        rc, err = _identify(capsys, rec, flag, str(link))
        assert rc == 2 and "symbolic link" in err and victim.read_text() == "precious: true\n"
    before = rec.read_bytes()
    rc, err = _identify(capsys, rec, "--out", str(rec))
    assert rc == 2 and "which this command reads" in err and rec.read_bytes() == before
    rc, err = _identify(capsys, rec, "--out", CFG)
    assert rc == 2 and "which this command reads" in err
    rc, err = _identify(capsys, rec, "--out", str(tmp_path))
    assert rc == 2 and "directory" in err


@pytest.mark.parametrize("n", ["0", "-3", "201", "1000000000", "9" * 50, "1e3"])
def test_max_steps_is_bounded(tmp_path, n):
    with pytest.raises(SystemExit) as e:
        main(["identify", "--csv", str(tmp_path / "r.csv"), "--max-steps", n])
    assert e.value.code == 2
