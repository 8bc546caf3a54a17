"""What a running swarm does when one of its processes exits: the supervision of ``tfa spawn``.

Rules:
1. Agent loss is normal. ``on_agent_exit`` says what follows an agent's exit: ``continue``
   (the default) runs on without it, ``restart`` starts it again with the same id after a
   bounded backoff (``Backoff``), ``stop`` stops the whole swarm (a failure, exit 1).
2. The world's exit stops everything, unless the swarm keeps a snapshot (``SwarmSpec.snapshot``):
   then the world is started again from its snapshot file, and the agents, which hold still
   while it is gone, resume. The recorder's or the router's exit stops everything.
3. ``Backoff`` and ``Supervisor`` are pure: time comes in as arguments, they decide and count.
   ``watch`` is the loop that applies their decisions to a ``Launcher`` and reports each event
   through ``note`` (it prints nothing itself).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from deploy.launch.launcher import Launcher

AGENT_EXIT_POLICIES = ("continue", "restart", "stop")


@dataclass(frozen=True)
class Backoff:
    """The delay before an agent's k-th restart in a row: ``first * 2**k``, at most ``cap``.

    Attributes:
        first: Seconds before the first restart.
        cap: The longest delay, s: the bound of the backoff.
        stable: An agent that ran this long before exiting starts a new row (k = 0).
    """

    first: float = 0.5
    cap: float = 8.0
    stable: float = 30.0

    def delay(self, row: int) -> float:
        """Seconds before the restart that follows ``row`` quick restarts."""
        return min(self.cap, self.first * 2.0 ** min(row, 32))


@dataclass
class Supervisor:
    """Decides and counts what happens to agents that exit (rule 1); pure.

    Args:
        policy: ``continue``, ``restart`` or ``stop``.
        backoff: The restart delays.
    """

    policy: str = "continue"
    backoff: Backoff = field(default_factory=Backoff)
    exits: int = 0
    restarts: int = 0
    world_restarts: int = 0
    down: dict[int, int] = field(default_factory=dict)   # agent id -> its exit code
    _due: dict[int, float] = field(default_factory=dict)
    _row: dict[int, int] = field(default_factory=dict)
    _since: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.policy not in AGENT_EXIT_POLICIES:
            raise ValueError(f"policy must be one of {AGENT_EXIT_POLICIES}, got {self.policy!r}")

    def agent_exited(self, robot_id: int, code: int, now: float) -> str:
        """Records an agent's exit; returns the event's line (without a prefix)."""
        self.exits += 1
        self.down[robot_id] = code
        if self.policy != "restart":
            return f"agent {robot_id} exited (code {code}); the swarm runs on without it"
        ran = now - self._since.get(robot_id, -float("inf"))
        row = 0 if ran >= self.backoff.stable else self._row.get(robot_id, 0)
        delay = self.backoff.delay(row)
        self._row[robot_id] = row + 1
        self._due[robot_id] = now + delay
        return f"agent {robot_id} exited (code {code}); restarting it in {delay:.1f} s"

    def due(self, now: float) -> list[int]:
        """The agents whose restart time has come (each is handed out once)."""
        ready = sorted(i for i, at in self._due.items() if at <= now)
        for i in ready:
            del self._due[i]
        return ready

    def agent_started(self, robot_id: int, now: float) -> None:
        """Records that an agent (re)started at ``now``."""
        if robot_id in self.down:
            del self.down[robot_id]
            self.restarts += 1
        self._since[robot_id] = now

    def summary(self) -> str:
        """The status line's part: ``agent_exits=E restarts=R down=D`` (and world restarts)."""
        text = f"agent_exits={self.exits} restarts={self.restarts} down={len(self.down)}"
        return text + (f" world_restarts={self.world_restarts}" if self.world_restarts else "")


def watch(launcher: Launcher, until: float, tick: Callable[[], None], supervisor: Supervisor,
          note: Callable[[str], None], period: float = 0.5) -> list[str]:
    """Runs the swarm until ``time.monotonic()`` reaches ``until`` or a part's exit stops it.

    Args:
        launcher: The running swarm.
        until: The end, in ``time.monotonic()`` seconds.
        tick: Called every ``period`` seconds (a status display).
        supervisor: What to do when agents exit (rule 1).
        note: Called with each event's line (an agent exited, restarted; the world restarted).
        period: Seconds between ticks.

    Returns:
        The names of the parts whose exit stopped the swarm ([] when ``until`` came first).
    """
    for i in range(launcher.n):
        supervisor.agent_started(i, time.monotonic())
    while (now := time.monotonic()) < until:
        time.sleep(min(period, max(0.0, until - now)))
        now = time.monotonic()
        for part in launcher.exited():
            if part.name.startswith("agent ") and supervisor.policy != "stop":
                robot_id = int(part.name.split()[1])
                note(supervisor.agent_exited(robot_id, launcher.retire(part), now))
            elif part.name == "world" and launcher.spec.snapshot is not None:
                code = launcher.retire(part)
                note(f"world exited (code {code}); restarting it from {launcher.spec.snapshot}")
                launcher.restart_world()
                supervisor.world_restarts += 1
                note(f"world restarted from {launcher.spec.snapshot}; agents resume")
            else:
                return [part.name]
        for robot_id in supervisor.due(now):
            launcher.spawn_agent(robot_id, restart=True)
            supervisor.agent_started(robot_id, now)
            note(f"agent {robot_id} restarted with the same id")
        tick()
    return []
