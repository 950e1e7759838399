"""pressctl's output to a reader that went away, pressd --version, refusals in the operator's units."""

from __future__ import annotations

import os
import subprocess
import sys

from presscontrol import __version__
from presscontrol.viz import in_operator_units, nmt_name


def _to_closed_pipe(*args):
    r, w = os.pipe()
    os.close(r)  # nobody reads: every write is EPIPE (like `pressctl status | head` after head exited)
    try:
        p = subprocess.run([sys.executable, "-m", "presscontrol.cli", *args], stdout=w, stderr=subprocess.PIPE,
                           text=True, timeout=120)
    finally:
        os.close(w)
    return p


def test_a_closed_stdout_ends_without_a_traceback():
    p = _to_closed_pipe("config", "reference")
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
    assert p.returncode == 141


def test_pressd_version():
    p = subprocess.run([sys.executable, "-m", "presscontrol.service.daemon", "--version"], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == f"pressd (presscontrol) {__version__}"


def test_refusals_in_the_operators_units():
    assert in_operator_units("field 'to_m': 0.3 m is outside the soft limits [0.005, 0.205] m") == \
        "--to (field 'to_m'): 300 mm is outside the soft limits [5, 205] mm"
    assert in_operator_units("field 'speed_mps': 0.5 m/s is outside (0, 0.1] m/s") == \
        "--speed (field 'speed_mps'): 500 mm/s is outside (0, 100] mm/s"
    assert in_operator_units("field 'lease_s': 2 s is outside [0.02, 1] s") == \
        "--lease (field 'lease_s'): 2 s is outside [0.02, 1] s"
    assert in_operator_units("not enabled") == "not enabled"


def test_nmt_names():
    assert nmt_name(5) == "OPERATIONAL (5)" and nmt_name(127.0) == "PRE-OPERATIONAL (127)" and nmt_name(None) == "-"
