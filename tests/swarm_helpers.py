"""Helpers of the process-runtime tests (agent, recorder, spawn): real Zenoh sessions that watch.

Rules:
1. A ``Watch`` is a real Zenoh session (client or router) that keeps what it receives; tests
   block on ``wait(predicate)``, woken by each arrival, never by sleeping.
2. ``ask_stats``/``world_stats`` and ``sense_replies`` are one query each from a test's own
   session to a real world (``world/stats``, ``sense/<id>``); each query's timeout is the only
   wait.
3. ``leftovers(marker)`` lists live processes whose command line holds ``marker`` (the unique
   endpoint of a test), to prove teardown left nothing behind; ``pid_of`` picks the one of
   them a test is to kill.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from deploy.zenoh.config import session_config
from protocol import Command, Keys, SenseRequest, WorldState
from world.counters import decode_stats


class Watch:
    """A Zenoh session recording commands, world states and liveliness events.

    Args:
        mode: ``client`` (connects to ``endpoint``) or ``router`` (listens on it).
        endpoint: The loopback endpoint.
    """

    def __init__(self, mode: str, endpoint: str) -> None:
        conf = (session_config("router", listen=[endpoint]) if mode == "router"
                else session_config("client", connect=[endpoint]))
        self.session = zenoh.open(conf)
        self.cond = threading.Condition()
        self.commands: list[Command] = []
        self.states: list[WorldState] = []
        self.liveliness: list[tuple[str, str]] = []
        self._held: list[Any] = []

    def follow(self, swarm_prefix: str) -> Watch:
        """Subscribes to ``<prefix>/cmd/*``, ``<prefix>/world/state`` and liveliness ``/**``."""
        s = self.session
        self._held += [
            s.declare_subscriber(f"{swarm_prefix}/cmd/*", self._on_cmd),
            s.declare_subscriber(f"{swarm_prefix}/world/state", self._on_state),
            s.liveliness().declare_subscriber(f"{swarm_prefix}/**", self._on_live, history=True),
        ]
        return self

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        cmd = Command.decode(sample.payload.to_bytes())
        with self.cond:
            self.commands.append(cmd)
            self.cond.notify_all()

    def _on_state(self, sample: zenoh.Sample) -> None:
        state = WorldState.decode(sample.payload.to_bytes())
        with self.cond:
            self.states.append(state)
            self.cond.notify_all()

    def _on_live(self, sample: zenoh.Sample) -> None:
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        with self.cond:
            self.liveliness.append((str(sample.key_expr), kind))
            self.cond.notify_all()

    def wait(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        """Blocks until ``predicate()`` is truthy (checked on each arrival); returns its value."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout}s waiting for {what}")
                self.cond.wait(min(left, 0.5))

    def close(self) -> None:
        for item in self._held:
            item.undeclare()
        self._held.clear()
        self.session.close()

    def __enter__(self) -> Watch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def ask_stats(session: zenoh.Session, keys: Keys, timeout: float = 5.0) -> dict[str, Any] | None:
    """The world's decoded ``world/stats`` reply, or None when no ok reply came in ``timeout`` s."""
    for reply in session.get(keys.stats, timeout=timeout):
        if reply.ok is not None:
            return decode_stats(reply.ok.payload.to_bytes())
    return None


def world_stats(session: zenoh.Session, keys: Keys, timeout: float = 5.0) -> dict[str, Any]:
    """``ask_stats`` where the world must answer: no reply fails the test."""
    stats = ask_stats(session, keys, timeout)
    if stats is None:
        raise AssertionError("the world did not answer its stats query")
    return stats


def sense_replies(session: zenoh.Session, keys: Keys, rid: int, seq: int = 1) -> list[bytes]:
    """The payloads of the ok replies to one sense query for robot ``rid`` (3 s timeout).

    Empty when nobody answered, e.g. where access rules deny the session robot ``rid``'s key.
    """
    request = SenseRequest(id=rid, seq=seq, t=time.monotonic()).encode()
    return [r.ok.payload.to_bytes() for r in session.get(keys.sense(rid), payload=request,
                                                         timeout=3.0) if r.ok is not None]


def _status(entry: Path) -> tuple[str, int, str] | None:
    """(state, parent pid, command line with spaces) of a /proc entry; None once it is gone."""
    try:
        cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return fields[0], int(fields[1]), cmdline


def alive(pid: int) -> bool:
    """True while process ``pid`` exists and is not a zombie."""
    status = _status(Path(f"/proc/{pid}"))
    return status is not None and status[0] != "Z"


def children(pid: int) -> list[tuple[int, str]]:
    """(pid, command line) of the live children of process ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        status = _status(entry) if entry.name.isdigit() else None
        if status is not None and status[1] == pid and status[0] != "Z":
            found.append((int(entry.name), status[2]))
    return found


def leftovers(marker: str) -> list[str]:
    """Command lines of live processes (not zombies) that contain ``marker``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if marker in cmdline and state != "Z":
            found.append(f"{entry.name}: {cmdline}")
    return found


def pid_of(marker: str, needle: str) -> int:
    """The pid of the one live process whose command line holds ``marker`` and ``needle``.

    Raises:
        AssertionError: when none or several match (naming them).
    """
    found = [int(line.split(":", 1)[0]) for line in leftovers(marker) if needle in line]
    if len(found) != 1:
        raise AssertionError(f"{len(found)} processes match {needle!r}: {leftovers(marker)}")
    return found[0]


def record_three_agents(out: Path, swarm: str, other: Path, commands: int,
                        world_set: tuple[str, ...] = ()) -> None:
    """A real ``flock20`` world of 3 robots (``--set`` ``world_set``), ``tfa record`` into
    ``out`` and three real agents, agent 2 on the scenario file ``other``; runs until every
    agent sent ``commands`` commands, then stops all and asserts each exited 0."""
    from tests.procs import Proc, start_world

    world, ep = start_world("flock20", swarm, *world_set, n=3, timeout=60)
    with world:
        recorder = Proc(["record", "--out", str(out), "--swarm", swarm, "--connect", ep])
        agents: list[Proc] = []
        try:
            recorder.wait_for(r"READY record out=", timeout=60)
            agents = [Proc(["agent", "--id", str(i), "--swarm", swarm, "--connect", ep,
                            *(["--scenario", str(other)] if i == 2 else [])])
                      for i in range(3)]
            with Watch("client", ep) as watch:
                watch.follow(f"tfa/{swarm}")
                for a in agents:
                    a.wait_for(r"READY agent", timeout=60)
                watch.wait(lambda: min(sum(c.id == i for c in watch.commands)
                                       for i in range(3)) >= commands, 60,
                           f"{commands} commands each")
            codes = [a.stop() for a in agents]
            recorder.signal(signal.SIGINT)
            assert recorder.wait(20) == 0
        finally:
            recorder.stop()
            codes = [a.stop() for a in agents]
    assert world.popen.returncode == 0 and codes == [0, 0, 0]
