"""Agents forked from one preloaded interpreter, so that each does not pay its imports again.

Rules:
1. ``AgentForker`` starts each agent as a child of the standard library's forkserver (the
   ``multiprocessing`` "forkserver" context): one fresh interpreter, exec'd by the launcher (so
   it holds nothing of the launcher's memory: no credentials, no Zenoh session), imports the
   agent's modules once (``PRELOAD``: numpy, msgpack, zenoh, the agent and its command line,
   and ``agents.kernel.loaded``: the agent's compiled law, in memory) and forks one child per
   agent. Importing zenoh starts no thread and no runtime (opening a
   session does), so the fork is safe; each child opens its own session after the fork
   (``tests/test_forked.py`` checks this).
2. A child becomes the ``python -m deploy.child agent ...`` it replaces, in this order: its own
   session and process group (``os.setsid``: group id = pid), its niceness, stdout and stderr
   to its log file, the launcher's extra environment, its command line as ``/proc/<pid>/cmdline``
   and ``ps`` show it (the same argv), then ``deploy.child`` run as ``__main__`` (``runpy``).
   Its credentials are read by the agent's own code, from the files its argv names, after the
   fork: no child ever holds another robot's key or password. It first freezes the objects it
   inherited (``gc.freeze``): the collector would otherwise walk them all and so copy every
   page of the shared heap into each child (about 20 ms of CPU each time).
3. It dies with its launcher, even one killed by SIGKILL: a thread waits on the launcher's
   sentinel (``multiprocessing.parent_process()``: a pipe only the launcher holds open) and
   sends the child SIGTERM, on which ``tfa agent`` exits cleanly. ``deploy.child``'s
   parent-death signal is chained to the forkserver (``TFA_PARENT_PID`` is the forkserver's
   pid), so a killed forkserver, through which alone exit codes come back, takes its agents
   with it instead of leaving agents whose exit no one reports.
4. ``ForkedProcess`` gives such a child the part of ``subprocess.Popen`` the launcher uses:
   ``pid``, ``poll``, ``wait``, ``returncode`` (minus the signal number after a signal) and no
   ``stdout``.
5. The forkserver is the standard library's, one per launcher process: it is not stopped per
   swarm, and ends by itself once the launcher process and all its children have exited. The
   command line (``deploy.child``, ``deploy.cli``, ``deploy.commands.agent``) is named here as
   strings, for the forkserver to import; this module never imports it.
"""

from __future__ import annotations

import ctypes
import gc
import io
import multiprocessing
import multiprocessing.connection
import multiprocessing.forkserver
import os
import runpy
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence
from multiprocessing.process import BaseProcess
from pathlib import Path

from deploy.launch import PARENT_ENV
from protocol.errors import LaunchError

#: What the forkserver imports once, before any fork: everything ``tfa agent`` imports up to its
#: first session, so a child starts with them in memory (shared, copy-on-write). ``__main__``
#: (the launcher's script, guarded by ``if __name__ == "__main__"``) is multiprocessing's default
#: preload: without it each child would run the script again.
PRELOAD = ["__main__", "numpy", "numpy.random", "numpy.ma", "msgpack", "zenoh", "secrets",
           "protocol.messages", "agents.process", "agents.kernel.loaded", "world.scenario",
           "deploy.zenoh.config",
           "deploy.cli", "deploy.commands.agent", "deploy.recording.output",
           "deploy.launch.forked"]
#: The module a child runs as ``__main__``, as ``python -m`` would.
CHILD_MODULE = "deploy.child"
#: The pid of the process that imported this module: in a child of the forkserver (which
#: preloads it), the forkserver's, known without asking the parent that may have just died.
IMPORTED_BY = os.getpid()


class ForkedProcess:
    """One agent forked by the forkserver, seen as a ``subprocess.Popen`` (rule 4).

    Args:
        process: The started ``multiprocessing`` process.
        args: Its argv as shown in ``/proc/<pid>/cmdline``.
    """

    stdout: None = None

    def __init__(self, process: BaseProcess, args: list[str]) -> None:
        self._process = process
        self.args = args
        assert process.pid is not None  # started
        self.pid: int = process.pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        """Its exit code once it has exited, else None (no wait)."""
        if self.returncode is None:
            self.returncode = self._process.exitcode
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """Waits up to ``timeout`` seconds (None: forever) for its exit; returns its code.

        Raises:
            subprocess.TimeoutExpired: when it is still running at the timeout.
        """
        self._process.join(timeout)
        code = self.poll()
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        return code


class AgentForker:
    """Starts agents as forks of the preloaded forkserver (see the module rules)."""

    def __init__(self) -> None:
        self._context = multiprocessing.get_context("forkserver")

    def warm(self) -> None:
        """Starts the forkserver, if it is not running, so its imports overlap other start-up
        work; its first fork waits for them."""
        self._context.set_forkserver_preload(PRELOAD)
        multiprocessing.forkserver.ensure_running()

    def start(self, args: Sequence[str], log: Path, append: bool = False,
              env: Mapping[str, str] | None = None, nice: int = 0) -> ForkedProcess:
        """Forks ``python -m deploy.child *args`` writing its output to ``log``.

        Args:
            args: The ``tfa`` command line (``["agent", "--id", "3", ...]``).
            log: Its log file (stdout and stderr).
            append: Append to ``log`` (a restart) instead of replacing it.
            env: Extra environment variables of the child.
            nice: Niceness to add to the child (0: none).

        Returns:
            The running child.

        Raises:
            LaunchError: when the forkserver could not be reached or could not fork.
        """
        argv = [sys.executable, "-m", CHILD_MODULE, *args]
        process = self._context.Process(
            target=run_child, args=(argv, str(log), append, dict(env or {}), nice),
            name=" ".join(args[:3]), daemon=True)
        try:
            process.start()
        except (OSError, EOFError) as exc:  # no forkserver, or it could not fork (EAGAIN)
            raise LaunchError(f"cannot start {' '.join(args[:3])}: the forkserver did not "
                              f"fork it ({type(exc).__name__}: {exc})") from None
        return ForkedProcess(process, argv)


def run_child(argv: list[str], log: str, append: bool, env: dict[str, str], nice: int) -> None:
    """The body of a forked child (rule 2); raises ``SystemExit`` with the command's status."""
    gc.freeze()  # what came from the forkserver is never collected here, so never copied for it
    os.setsid()
    if nice:  # before any thread of ours: Linux keeps a niceness per thread, inherited
        os.nice(nice)
    _die_with_launcher()
    _redirect_output(log, append)
    os.environ.update(env)
    os.environ[PARENT_ENV] = str(IMPORTED_BY if os.getpid() != IMPORTED_BY else os.getppid())
    show_argv(argv)
    sys.argv = [CHILD_MODULE, *argv[3:]]  # runpy puts the file's path first, as python -m does
    runpy.run_module(CHILD_MODULE, run_name="__main__", alter_sys=True)


def _die_with_launcher() -> None:
    launcher = multiprocessing.parent_process()
    if launcher is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([launcher.sentinel])
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="launcher watch", daemon=True).start()


def _redirect_output(log: str, append: bool) -> None:
    """Points fds 1 and 2 at ``log`` and makes ``sys.stdout``/``sys.stderr`` write through
    (unbuffered, as ``PYTHONUNBUFFERED`` makes a started interpreter)."""
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | (os.O_APPEND if append else os.O_TRUNC), 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout = io.TextIOWrapper(open(1, "wb", buffering=0, closefd=False),  # noqa: SIM115
                                  encoding="utf-8", line_buffering=True, write_through=True)
    sys.stderr = io.TextIOWrapper(open(2, "wb", buffering=0, closefd=False),  # noqa: SIM115
                                  encoding="utf-8", errors="backslashreplace",
                                  line_buffering=True, write_through=True)


def show_argv(argv: Sequence[str]) -> bool:
    """Rewrites this process's command line as ``/proc/self/cmdline`` and ``ps`` show it.

    The kernel reads it from the process's own argv area (``arg_start`` to ``arg_end`` in
    ``/proc/self/stat``), which a forked child shares with the forkserver's command line. The
    new argv is written there, NUL-separated and NUL-padded, cut to the area's size. Nothing is
    written unless the area holds exactly what ``/proc/self/cmdline`` reads.

    Args:
        argv: The command line to show.

    Returns:
        True when it was rewritten (Linux), False otherwise.
    """
    try:
        fields = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        start, end = int(fields[45]), int(fields[46])  # fields 48 and 49 of proc(5)
        current = Path("/proc/self/cmdline").read_bytes()
    except (OSError, IndexError, ValueError):
        return False
    size = end - start
    if size <= 1 or ctypes.string_at(start, size) != current:
        return False
    text = b"\0".join(arg.encode() for arg in argv)[:size - 1]
    ctypes.memmove(start, text.ljust(size, b"\0"), size)
    return True
