"""Attacks on this session's daemon inputs (identify / sim_param) that once broke pressd: each refused with an
error naming the field, the daemon still answering afterwards."""

from __future__ import annotations

from test_daemon import Daemon
from test_daemon_cycle import _down


def _big_stroke(path):
    # 1000 chirps with distinct values (nothing for pickle to share): valid, 1 s long, but its pickled record is
    # larger than one RT-link record (protocol.MAX_CYCLE_RECORD)
    seg = "".join(f"    - {{type: chirp, amplitude_v: 0.1{i:07d}, offset_v: 0.0, f0_hz: 1.{i:07d}, f1_hz: 2.{i:07d}, "
                  f"duration_s: 0.001{i + 1:07d}}}\n" for i in range(1000))
    path.write_text("identify:\n  max_command_v: 0.5\n  segments:\n" + seg)
    return path


def test_an_identify_stroke_too_large_for_the_rt_link_is_refused_and_pressd_lives_on(tmp_path):
    d = Daemon(tmp_path)
    try:
        d.wait_up()
        rep = d.request({"cmd": "identify", "recipe": str(_big_stroke(tmp_path / "big.yaml"))})
        assert not rep["ok"] and rep["error"].startswith("field 'recipe'") and "bytes" in rep["error"], rep
        st = d.status()
        assert st["ok"] and st["state"] == "DISABLED"
    finally:
        _down(d)
