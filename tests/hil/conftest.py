"""Fixtures for the HIL tests: a real kernel (v)CAN channel and separate OS processes on it.

Run them through ``hil/run`` (it provides vcan0 on the host or inside a User-Mode Linux guest and sets
``PRESSCONTROL_HIL_CHANNEL``). Under ``-m hil`` a channel that cannot be opened is a test FAILURE, never a skip:
a HIL run that silently tested nothing must not pass.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

HIL_DIR = Path(__file__).resolve().parent
REPO_ROOT = HIL_DIR.parent.parent


def _hil_selected(config: pytest.Config) -> bool:
    """True when the run selects hil tests by marker (``-m hil``, ``-m 'hil and not slow'``, ...)."""
    expr = (config.getoption("markexpr", "") or "").replace("(", " ").replace(")", " ").split()
    for i, word in enumerate(expr):
        if word == "hil" and not (i > 0 and expr[i - 1] == "not"):
            return True
    return False


def socketcan_problem(channel: str) -> str | None:
    """None if ``channel`` opens with python-can's socketcan interface and is up, else a clear explanation."""
    hint = (
        "HIL tests need a real SocketCAN channel: run them through hil/run (it provides vcan0, on the host or "
        "in a User-Mode Linux guest), or on a Linux host: sudo modprobe vcan && sudo ip link add dev "
        f"{channel} type vcan && sudo ip link set up {channel}"
    )
    try:
        import can
    except ImportError as exc:
        return f"python-can is not importable ({exc}); install the project with its dev extras. {hint}"
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except (OSError, can.CanError) as exc:
        return f"cannot open SocketCAN channel {channel!r} with python-can: {exc!r}. {hint}"
    try:
        flags = int(Path(f"/sys/class/net/{channel}/flags").read_text(), 16)
        if not flags & 0x1:  # IFF_UP
            return f"SocketCAN channel {channel!r} exists but is down (ip link set up {channel}). {hint}"
    except OSError:
        pass  # no sysfs: the open above is the best evidence we have
    finally:
        bus.shutdown()
    return None


@pytest.fixture(scope="session")
def socketcan_probe() -> Callable[[str], str | None]:
    """The check behind ``vcan_channel``, for tests of its error messages."""
    return socketcan_problem


@pytest.fixture(scope="session")
def vcan_channel(request: pytest.FixtureRequest) -> str:
    """Name of the SocketCAN channel for HIL tests (``PRESSCONTROL_HIL_CHANNEL``, default vcan0).

    Fails the test (under ``-m hil``) if the channel cannot be opened; skips only when hil tests were not
    selected by marker (e.g. a hil test file run by hand without ``-m hil``).
    """
    channel = os.environ.get("PRESSCONTROL_HIL_CHANNEL", "vcan0")
    problem = socketcan_problem(channel)
    if problem is not None:
        if _hil_selected(request.config):
            pytest.fail(problem, pytrace=False)
        pytest.skip(problem + " (skipped because -m hil was not given)")
    return channel


@dataclass
class HilProcess:
    """A child Python process with stdout/stderr captured to files."""

    name: str
    argv: list[str]
    proc: subprocess.Popen
    stdout_path: Path
    stderr_path: Path
    _files: list = field(default_factory=list, repr=False)

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def describe(self, tail: int = 4000) -> str:
        """Exit status and the tails of both outputs, for assertion messages."""
        return (
            f"process {self.name!r} ({' '.join(self.argv)}), returncode={self.proc.poll()}\n"
            f"--- stdout ({self.stdout_path}) ---\n{self.stdout()[-tail:]}\n"
            f"--- stderr ({self.stderr_path}) ---\n{self.stderr()[-tail:]}"
        )

    def wait(self, timeout: float) -> int:
        """Wait for exit; on timeout, fail the test with the process's output."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"timed out after {timeout} s waiting for {self.describe()}", pytrace=False)

    def wait_for_output(self, text: str, timeout: float) -> None:
        """Wait until ``text`` appears on stdout; fail early if the process exits first."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.stdout():
                return
            if self.proc.poll() is not None:
                if text in self.stdout():
                    return
                pytest.fail(f"exited before printing {text!r}: {self.describe()}", pytrace=False)
            time.sleep(0.02)
        pytest.fail(f"no {text!r} on stdout within {timeout} s: {self.describe()}", pytrace=False)

    def kill(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(timeout=5)
        for f in self._files:
            f.close()


@pytest.fixture
def start_process(tmp_path: Path):
    """Start ``python -m MODULE ARGS...`` (same interpreter as the tests) as a separate OS process.

    ``start_process("pkg.mod", "--x", "1", name="plant")`` returns a :class:`HilProcess`. Its stdout and stderr
    go to ``tmp_path/NAME.stdout`` / ``.stderr``; it runs from the repo root in its own process group, with
    ``tests/hil`` on PYTHONPATH (so helper modules living next to the tests can be started) and unbuffered
    output. Every process started is killed at teardown, whatever the test's outcome.
    """
    started: list[HilProcess] = []

    def start(module: str, *args: str, name: str | None = None, env: dict[str, str] | None = None,
              cwd: Path | str | None = None) -> HilProcess:
        name = name or f"{module.rsplit('.', 1)[-1]}-{len(started)}"
        child_env = dict(os.environ)
        child_env["PYTHONUNBUFFERED"] = "1"
        child_env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(HIL_DIR), str(REPO_ROOT), child_env.get("PYTHONPATH", "")) if p
        )
        if env:
            child_env.update(env)
        argv = [sys.executable, "-m", module, *map(str, args)]
        out = open(tmp_path / f"{name}.stdout", "wb")
        err = open(tmp_path / f"{name}.stderr", "wb")
        proc = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=out, stderr=err, env=child_env,
            cwd=str(cwd or REPO_ROOT), start_new_session=True,
        )
        hp = HilProcess(name, argv, proc, tmp_path / f"{name}.stdout", tmp_path / f"{name}.stderr", [out, err])
        started.append(hp)
        return hp

    yield start
    for hp in reversed(started):
        hp.kill()
