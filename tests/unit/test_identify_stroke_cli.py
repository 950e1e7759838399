"""pressctl identify --stroke: bad input exits 2 naming the argument, an unreachable pressd exits 3 naming the
socket; nothing is sent anywhere (the run through pressd: tests/sim/test_daemon_identify.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from presscontrol.cli import main

ROOT = Path(__file__).resolve().parents[2]
STROKE = str(ROOT / "config" / "recipes" / "identify.yaml")


@pytest.mark.parametrize("argv,needle", [
    (["--stroke", "/nonexistent/identify.yaml"], "--stroke /nonexistent/identify.yaml: no such file"),
    (["--stroke", STROKE, "--timeout", "0"], "--timeout"),
    (["--stroke", STROKE, "--speed", "nan"], "--speed"),
    (["--stroke", STROKE, "--out", "x.yaml"], "--out"),
])
def test_bad_input_exits_2_naming_it(argv, needle, capsys, tmp_path):
    assert main(["identify", *argv, "--socket", str(tmp_path / "none.sock")]) == 2
    assert needle in capsys.readouterr().err


def test_a_bad_stroke_recipe_exits_2_naming_the_key(capsys, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(STROKE).read_text().replace("settle_s: 0.5 ", "settle_s: -1 "))
    assert main(["identify", "--stroke", str(bad), "--socket", str(tmp_path / "none.sock")]) == 2
    assert "identify.settle_s" in capsys.readouterr().err


def test_csv_and_stroke_are_exclusive(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["identify", "--csv", "a.csv", "--stroke", STROKE])
    assert exc.value.code == 2


def test_unreachable_pressd_exits_3_naming_the_socket(capsys, tmp_path):
    sock = str(tmp_path / "none.sock")
    assert main(["identify", "--stroke", STROKE, "--socket", sock]) == 3
    assert sock in capsys.readouterr().err


class _FakePressd:
    """A pressd that holds at 150 mm, accepts (or refuses) the move to the window centre, then reports MOVING;
    ``interrupt_after`` statuses into the move, Ctrl-C."""

    def __init__(self, start_error=None, interrupt_after=None):
        self.sent, self.start_error, self.interrupt_after, self.moving = [], start_error, interrupt_after, 0

    def __call__(self, socket_path):
        return self

    def request(self, req):
        self.sent.append(req["cmd"])
        if req["cmd"] == "status":
            if self.sent.count("start"):
                self.moving += 1
                if self.interrupt_after is not None and self.moving > self.interrupt_after:
                    raise KeyboardInterrupt
                return {"ok": True, "state": "MOVING", "x1_m": 0.14}
            return {"ok": True, "state": "HOLDING", "x1_m": 0.15, "identify": {"count": 0}}
        if req["cmd"] == "start":
            return {"ok": False, "error": self.start_error} if self.start_error else {"ok": True}
        return {"ok": True}

    def close(self):
        pass


def test_ctrl_c_during_the_move_to_the_window_centre_sends_stop(monkeypatch, capsys):
    from presscontrol.commands import operator

    fake = _FakePressd(interrupt_after=2)
    monkeypatch.setattr(operator, "Connection", fake)
    monkeypatch.setattr("time.sleep", lambda s: None)
    assert main(["identify", "--stroke", STROKE, "--socket", "/nonexistent.sock"]) == 1
    assert fake.sent[-1] == "stop" and "identify" not in fake.sent  # stopped, the stroke never sent
    assert "interrupted: stop sent" in capsys.readouterr().err


def test_a_speed_pressd_refuses_exits_2_naming_speed(monkeypatch, capsys):
    from presscontrol.commands import operator

    fake = _FakePressd(start_error="field 'speed_mps': 1e-303 m/s is outside [0.0001, 0.1] m/s")
    monkeypatch.setattr(operator, "Connection", fake)
    assert main(["identify", "--stroke", STROKE, "--socket", "/nonexistent.sock", "--speed", "1e-300"]) == 2
    err = capsys.readouterr().err
    assert "--speed 1e-300 mm/s" in err and "speed_mps" in err
