"""systemd/pressd.service: hardened (systemd-analyze security exposure <= 3.0) and consistent with pressd."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

UNIT = Path(__file__).resolve().parents[2] / "systemd" / "pressd.service"


def _settings() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            k, v = line.split("=", 1)
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def test_unit_keeps_real_time_and_can_and_drops_every_capability():
    from presscontrol.service.supervisor import EXIT_SETUP

    s = _settings()
    assert s["CapabilityBoundingSet"] == [""] and s["AmbientCapabilities"] == [""]
    assert s["RestartPreventExitStatus"] == [str(EXIT_SETUP)]
    assert s["LimitRTPRIO"] == ["90"] and s["LimitMEMLOCK"] == ["infinity"] and "LimitNOFILE" in s
    assert "AF_CAN" in s["RestrictAddressFamilies"][0].split() and s["RestrictRealtime"] == ["no"]
    assert s["PrivateNetwork"] == ["no"]
    assert not any("@resources" in v for v in s.get("SystemCallFilter", []))  # sched_setscheduler, mlockall


def test_tmpfiles_has_no_unused_records_rule():
    text = (UNIT.parent / "presscontrol.tmpfiles").read_text()
    assert "records" not in re.sub(r"#.*", "", text)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed (apt-get install systemd)")
def test_systemd_analyze_security_exposure_at_most_3():
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", "--no-pager", str(UNIT)],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for pressd\.service: ([0-9.]+)", r.stdout + r.stderr)
    assert m, r.stdout[-2000:] + r.stderr[-2000:]
    print("exposure", m.group(1))
    assert float(m.group(1)) <= 3.0
