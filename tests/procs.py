"""Real-process helpers for integration tests.

Rules:
1. Every process runs in its own process group, so teardown reaches its children.
2. Readiness is a line the process prints (e.g. ``READY world``), waited for with a timeout,
   never a sleep.
3. Teardown is SIGINT to the group, then a bounded wait; the exit code is returned for the test
   to assert. SIGKILL is only the last resort, and is reported as a failure.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
_SIGINT = signal.SIGINT  # inside ``Proc`` the name ``signal`` is the method below


def free_port() -> int:
    """A TCP port on 127.0.0.1 that the OS just handed out (and released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Proc:
    """A ``tfa`` (or any) process with its output captured line by line.

    Args:
        args: Arguments after ``tfa`` (e.g. ``["world", "fig5", "--listen", ep]``), or a full
            command when ``raw`` is True.
        raw: Take ``args`` as the whole command line.
        env: Extra environment variables.
    """

    def __init__(self, args: Sequence[str], raw: bool = False,
                 env: dict[str, str] | None = None, cwd: Path | None = None) -> None:
        cmd = list(args) if raw else [sys.executable, "-m", "deploy.cli", *args]
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.cmd = cmd
        self.popen = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            start_new_session=True, env=full_env, cwd=str(cwd or REPO))
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_for(self, pattern: str, timeout: float = 30.0) -> re.Match[str]:
        """Blocks until a line matches ``pattern``; raises AssertionError with the output."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    match = regex.search(line)
                    if match:
                        return match
                seen = len(self.lines)
                if self.popen.poll() is not None and not self._reader.is_alive():
                    raise AssertionError(f"{self.cmd} exited ({self.popen.returncode}) before "
                                         f"printing /{pattern}/:\n{self.output}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout}s waiting for /{pattern}/ "
                                         f"from {self.cmd}:\n{self.output}")
                self._cond.wait(min(left, 0.2))

    def signal(self, sig: int) -> None:
        """Sends ``sig`` to the process group."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.popen.pid, sig)

    def stop(self, timeout: float = 20.0, sig: int = _SIGINT) -> int:
        """SIGINT to the group, wait; returns the exit code (SIGKILL and -9 on a hang)."""
        if self.popen.poll() is None:
            self.signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.popen.wait(5)
                self._finish(2)
                return -9
        self._finish(5)
        return self.popen.returncode

    def wait(self, timeout: float) -> int:
        """Waits for the process to exit by itself; returns its exit code."""
        code = self.popen.wait(timeout)
        self._finish(5)
        return code

    def _finish(self, timeout: float) -> None:
        """Joins the reader and closes the pipe (an open pipe is a ResourceWarning, an error)."""
        self._reader.join(timeout)
        if not self._reader.is_alive() and self.popen.stdout is not None:
            self.popen.stdout.close()

    def __enter__(self) -> Proc:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
