"""What a running swarm does when one of its processes exits: the supervision of ``tfa spawn``.

Rules:
1. Agent loss is normal. ``on_agent_exit`` says what follows an agent's exit: ``continue``
   (the default) runs on without it, ``restart`` starts it again with the same id after a
   bounded backoff (``Backoff``), ``stop`` stops the whole swarm (a failure, exit 1).
2. The world's exit stops everything, unless the swarm keeps a snapshot (``SwarmSpec.snapshot``):
   then the world is started again from its snapshot file, and the agents, which hold still
   while it is gone, resume; a world that does not start again (no snapshot written yet, not
   ready in time) stops everything, as its exit would. The recorder's exit stops everything.
3. The router's exit (a router the launcher started: ``secure``, ``tls``, or ``local`` with
   ``SwarmSpec.router``) is survived: after the agents' bounded backoff it is started again on
   the same endpoint with the same credentials, and a start that fails waits the next, longer
   delay. Its clients (world, recorder, agents, the launcher's own session) reconnect and
   re-declare their tokens, subscribers and queryables by themselves (Zenoh's connect retry,
   ``deploy/zenoh/*.json5``); ``watch`` notes when the world's and every running agent's token
   has arrived again since the exit, the proof that they did. A world that exits while the
   router is down is restarted (rule 2) once the router is back: a client cannot open a
   session without one.
4. ``Backoff`` and ``Supervisor`` are pure: time comes in as arguments, they decide and count.
   ``watch`` is the loop that applies their decisions to a ``Launcher`` and reports each event
   through ``note`` (it prints nothing itself).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Generic, TypeVar

from protocol.errors import LaunchError

if TYPE_CHECKING:
    from deploy.launch.launcher import Launcher

AGENT_EXIT_POLICIES = ("continue", "restart", "stop")
ROUTER = "router"  # the name of the router's part
K = TypeVar("K", bound=Hashable)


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
class Restarts(Generic[K]):
    """When each exited process (by key) is due to start again, under ``backoff``; pure."""

    backoff: Backoff = field(default_factory=Backoff)
    _due: dict[K, float] = field(default_factory=dict)
    _row: dict[K, int] = field(default_factory=dict)
    _since: dict[K, float] = field(default_factory=dict)

    def exited(self, key: K, now: float) -> float:
        """Schedules ``key``'s restart; returns its delay, s (the row restarts after a run of
        ``backoff.stable`` s)."""
        ran = now - self._since.get(key, -float("inf"))
        row = 0 if ran >= self.backoff.stable else self._row.get(key, 0)
        self._row[key] = row + 1
        self._due[key] = now + self.backoff.delay(row)
        return self.backoff.delay(row)

    def failed(self, key: K, now: float) -> float:
        """A start of ``key`` that failed at ``now``: schedules the next, longer delay."""
        row = self._row.get(key, 0)
        self._row[key] = row + 1
        self._due[key] = now + self.backoff.delay(row)
        return self.backoff.delay(row)

    def due(self, now: float) -> list[K]:
        """The keys whose restart time has come (each is handed out once)."""
        ready = [k for k, at in self._due.items() if at <= now]
        for k in ready:
            del self._due[k]
        return ready

    def started(self, key: K, now: float) -> None:
        """Records that ``key`` (re)started at ``now``."""
        self._since[key] = now


@dataclass
class Supervisor:
    """Decides and counts what happens to agents (rule 1) and the router (rule 3) that exit;
    pure.

    Args:
        policy: ``continue``, ``restart`` or ``stop``.
        backoff: The restart delays, of agents and of the router.
    """

    policy: str = "continue"
    backoff: Backoff = field(default_factory=Backoff)
    exits: int = 0
    restarts: int = 0
    world_restarts: int = 0
    router_exits: int = 0
    router_restarts: int = 0
    router_down: bool = False
    down: dict[int, int] = field(default_factory=dict)   # agent id -> its exit code
    awaiting: float | None = None  # when the router restarted, until its clients are back
    _agents: Restarts[int] = field(init=False)
    _router: Restarts[str] = field(init=False)

    def __post_init__(self) -> None:
        if self.policy not in AGENT_EXIT_POLICIES:
            raise ValueError(f"policy must be one of {AGENT_EXIT_POLICIES}, got {self.policy!r}")
        self._agents = Restarts(self.backoff)
        self._router = Restarts(self.backoff)

    def agent_exited(self, robot_id: int, code: int, now: float) -> str:
        """Records an agent's exit; returns the event's line (without a prefix)."""
        self.exits += 1
        self.down[robot_id] = code
        if self.policy != "restart":
            return f"agent {robot_id} exited (code {code}); the swarm runs on without it"
        delay = self._agents.exited(robot_id, now)
        return f"agent {robot_id} exited (code {code}); restarting it in {delay:.1f} s"

    def due(self, now: float) -> list[int]:
        """The agents whose restart time has come (each is handed out once)."""
        return sorted(self._agents.due(now))

    def agent_started(self, robot_id: int, now: float) -> None:
        """Records that an agent (re)started at ``now``."""
        if robot_id in self.down:
            del self.down[robot_id]
            self.restarts += 1
        self._agents.started(robot_id, now)

    def router_exited(self, code: int, now: float) -> str:
        """Records the router's exit and schedules its restart (rule 3); returns the line."""
        self.router_exits += 1
        self.router_down, self.awaiting = True, None
        delay = self._router.exited(ROUTER, now)
        return (f"router exited (code {code}); restarting it on the same endpoint with the "
                f"same credentials in {delay:.1f} s")

    def router_due(self, now: float) -> bool:
        """True once when the router's restart time has come."""
        return bool(self._router.due(now))

    def router_failed(self, why: str, now: float) -> str:
        """Records a restart of the router that failed; returns the line."""
        delay = self._router.failed(ROUTER, now)
        return f"router did not start again ({why}); trying again in {delay:.1f} s"

    def router_started(self, now: float) -> None:
        """Records that the router (re)started at ``now``: its clients are awaited."""
        if self.router_down:
            self.router_restarts += 1
            self.router_down, self.awaiting = False, now
        self._router.started(ROUTER, now)

    def clients_back(self, world: bool, agents: int, expected: int, now: float) -> str | None:
        """After a router restart: the line once the world's token and ``expected`` agents'
        have arrived again (counted by the caller since the router's exit), else None."""
        if self.awaiting is None or not world or agents < expected:
            return None
        since, self.awaiting = self.awaiting, None
        return (f"router: the world and {agents} agents are back, {now - since:.1f} s after "
                f"its restart")

    def summary(self) -> str:
        """The status line's part: ``agent_exits=E restarts=R down=D`` (and world and router
        restarts, and ``router=down`` while it is)."""
        text = f"agent_exits={self.exits} restarts={self.restarts} down={len(self.down)}"
        text += f" world_restarts={self.world_restarts}" if self.world_restarts else ""
        text += f" router_restarts={self.router_restarts}" if self.router_exits else ""
        return text + (" router=down" if self.router_down else "")


def watch(launcher: Launcher, until: float, tick: Callable[[], None], supervisor: Supervisor,
          note: Callable[[str], None], period: float = 0.5) -> list[str]:
    """Runs the swarm until ``time.monotonic()`` reaches ``until`` or a part's exit stops it.

    Args:
        launcher: The running swarm.
        until: The end, in ``time.monotonic()`` seconds.
        tick: Called every ``period`` seconds (a status display).
        supervisor: What to do when agents (rule 1) or the router (rule 3) exit.
        note: Called with each event's line (an agent exited, restarted; the world or the
            router restarted; the router's clients are back).
        period: Seconds between ticks.

    Returns:
        The names of the parts whose exit stopped the swarm ([] when ``until`` came first).
    """
    for i in range(launcher.n):
        supervisor.agent_started(i, time.monotonic())
    base: dict[int | str, int] = {}  # the token arrivals when the router last exited
    world_due = False  # the world exited; it restarts once a router is there to connect to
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
                world_due = True
            elif part.name == ROUTER:  # no token can arrive again before the restart
                base = launcher.token_arrivals()[0]
                note(supervisor.router_exited(launcher.retire(part), now))
            else:
                return [part.name]
        if supervisor.router_due(now):
            _restart_router(launcher, supervisor, note)
        if world_due and not supervisor.router_down:
            try:
                launcher.restart_world()
            except LaunchError as exc:  # no snapshot yet, or not ready in time: a failure
                note(f"world did not restart: {str(exc).splitlines()[0]}")
                return ["world"]
            supervisor.world_restarts += 1
            world_due = False
            note(f"world restarted from {launcher.spec.snapshot}; agents resume")
        for robot_id in supervisor.due(now):
            launcher.spawn_agent(robot_id, restart=True)
            supervisor.agent_started(robot_id, now)
            note(f"agent {robot_id} restarted with the same id")
        if supervisor.awaiting is not None:
            counts, present = launcher.token_arrivals()
            fresh = {k for k in present if counts[k] > base.get(k, 0)}
            line = supervisor.clients_back("world" in fresh, len(fresh - {"world"}),
                                           launcher.n - len(supervisor.down), time.monotonic())
            if line:
                note(line)
        tick()
    return []


def _restart_router(launcher: Launcher, supervisor: Supervisor,
                    note: Callable[[str], None]) -> None:
    """Starts the router again (rule 3), or schedules the next try if it does not start."""
    try:
        launcher.restart_router()
    except LaunchError as exc:
        note(supervisor.router_failed(str(exc).splitlines()[0], time.monotonic()))
        return
    supervisor.router_started(time.monotonic())
    note(f"router restarted on {launcher.spec.endpoint} with the same credentials; its "
         "clients reconnect")
