"""One launched process of a swarm and the checks around it (``deploy.launch.launcher`` runs them).

Rules:
1. A ``Part`` holds a process started in its own process group (a ``subprocess.Popen``, or an
   agent forked by ``deploy.launch.forked``: any ``Child``), its exit code, and its last lines
   of output: read from its pipe by a thread (``start_reader``), or from its log file.
2. Readiness is a ``READY`` line it prints (``wait_line``), awaited until a deadline; an early
   exit or the deadline is a ``LaunchError`` quoting its last output.
3. Knows nothing of which command the process runs.
"""

from __future__ import annotations

import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Protocol

from protocol.errors import LaunchError

#: Lines of output kept per process for error messages.
TAIL = 40


class Child(Protocol):
    """What a part's process offers: the part of ``subprocess.Popen`` the launcher uses."""

    pid: int
    returncode: int | None

    @property
    def stdout(self) -> IO[str] | None: ...  # read only: a forked child has none

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...


@dataclass
class Part:
    """One launched process.

    Attributes:
        name: ``router``, ``world``, ``recorder`` or ``agent <id>``.
        popen: The process (``subprocess.Popen``, or a forked agent).
        log: The file its output goes to (agents), or None when read through a pipe.
        tail: Its last lines (pipe-read parts).
        exit_code: Set once it has exited; -9 when it had to be killed.
    """

    name: str
    popen: Child
    log: Path | None = None
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=TAIL))
    exit_code: int | None = None
    killed: bool = False
    ready_lines: list[str] = field(default_factory=list)
    _lines: threading.Condition = field(default_factory=threading.Condition)
    _reader: threading.Thread | None = None

    def last_output(self) -> str:
        """The process's last lines of output."""
        if self.log is not None:
            try:
                lines = self.log.read_text(encoding="utf-8", errors="replace").splitlines()
            except OSError:
                return "(no output)"
            return "\n".join(lines[-TAIL:]) or "(no output)"
        with self._lines:
            return "\n".join(self.tail) or "(no output)"

    def start_reader(self) -> None:
        def read() -> None:
            assert self.popen.stdout is not None
            for line in self.popen.stdout:
                with self._lines:
                    self.tail.append(line.rstrip("\n"))
                    if line.startswith("READY"):
                        self.ready_lines.append(line.rstrip("\n"))
                    self._lines.notify_all()
            with self._lines:
                self._lines.notify_all()
        self._reader = threading.Thread(target=read, name=f"read {self.name}", daemon=True)
        self._reader.start()

    def close_output(self) -> None:
        """After the process exited: lets the reader drain the pipe (up to 5 s), then closes
        it, so the last lines are kept in ``tail``."""
        if self._reader is not None:
            self._reader.join(5)
        if self.popen.stdout is not None:
            self.popen.stdout.close()

    def wait_line(self, prefix: str, deadline: float) -> None:
        """Blocks until a line starting with ``prefix`` is read; LaunchError otherwise."""
        with self._lines:
            while not any(line.startswith(prefix) for line in self.ready_lines):
                if self.popen.poll() is not None and not (self._reader and
                                                          self._reader.is_alive()):
                    raise LaunchError(f"{self.name} exited with code {self.popen.returncode} "
                                      f"before it was ready; its last output:\n"
                                      f"{self._tail_text()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LaunchError(f"{self.name} was not ready in time (no '{prefix}' line); "
                                      f"its last output:\n{self._tail_text()}")
                self._lines.wait(min(left, 0.2))

    def _tail_text(self) -> str:
        return "\n".join(self.tail) or "(no output)"


def any_free_port() -> int:
    """A TCP port on 127.0.0.1 that the OS just handed out and released (free until someone
    binds it: a race is caught when the process that uses it binds)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def port_free(port: int) -> bool:
    """True if nothing listens on 127.0.0.1:``port`` (a bind test; a race is still caught later)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # TIME_WAIT is no listener
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
