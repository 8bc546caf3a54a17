"""Real-process helpers for integration tests.

Rules:
1. Every process runs in its own process group, so teardown reaches its children.
2. Readiness is a line the process prints (e.g. ``READY world``), waited for with a timeout,
   never a sleep.
3. Teardown is SIGINT to the group, then a bounded wait; the exit code is returned for the test
   to assert. SIGKILL is only the last resort, and is reported as a failure.
4. ``start_world`` and ``start_agents`` are the one place the usual ``tfa world`` (a router on
   a fresh loopback endpoint, no status lines) and ``tfa agent`` command lines are written;
   ``stop_all`` stops a group of them in parallel.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

from deploy.launch.part import any_free_port

REPO = Path(__file__).resolve().parent.parent
_SIGINT = signal.SIGINT  # inside ``Proc`` the name ``signal`` is the method below


#: A TCP port on 127.0.0.1 that the OS just handed out (and released).
free_port = any_free_port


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

    def mark(self) -> int:
        """How many lines were read so far (``wait_for(..., since=mark())`` skips them)."""
        with self._cond:
            return len(self.lines)

    def wait_for(self, pattern: str, timeout: float = 30.0, since: int = 0) -> re.Match[str]:
        """Blocks until a line (from line ``since`` on) matches ``pattern``; raises
        AssertionError with the output."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = since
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


def start_world(scenario: str | Path, swarm: str, *extra: str, n: int | None = None,
                ep: str | None = None, ready: str = r"^READY world",
                timeout: float = 30.0) -> tuple[Proc, str]:
    """Starts ``tfa world`` as the router of ``swarm`` and waits for its readiness line.

    Args:
        scenario: A shipped scenario's name or a scenario file.
        swarm: The swarm name.
        extra: More ``tfa world`` arguments (``--set``, ``--seed``, ``--snapshot`` ...).
        n: ``--n``, the number of robots; None keeps the scenario's.
        ep: The endpoint it listens on; None picks a free loopback port.
        ready: The pattern of the line that says it is ready.
        timeout: Seconds to wait for that line.

    Returns:
        ``(proc, endpoint)``; the caller stops it (``with proc:``). A world that never gets
        ready is stopped before the error is raised.
    """
    ep = endpoint(free_port()) if ep is None else ep
    sized = [] if n is None else ["--n", str(n)]
    proc = Proc(["world", str(scenario), *sized, "--swarm", swarm, "--listen", ep,
                 "--status-every", "0", *extra])
    try:
        proc.wait_for(ready, timeout)
    except BaseException:
        proc.stop()
        raise
    return proc, ep


def start_agents(swarm: str, ids: Iterable[int], ep: str, *extra: str) -> list[Proc]:
    """One ``tfa agent`` per id, each a client of ``ep``; the caller waits for their READY."""
    return [Proc(["agent", "--id", str(i), "--swarm", swarm, "--connect", ep, *extra])
            for i in ids]


def stop_all(procs: Sequence[Proc], timeout: float = 20.0) -> list[int]:
    """SIGINT to every live one at once (they exit in parallel), then their exit codes.

    A process still running after ``timeout`` s is ended by ``Proc.stop`` and gives -9.
    """
    for p in procs:
        if p.popen.poll() is None:
            p.signal(_SIGINT)
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout))
        except subprocess.TimeoutExpired:
            codes.append(p.stop())
    return codes
