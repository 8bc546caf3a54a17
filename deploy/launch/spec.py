"""What to launch: the frozen description of one swarm (``deploy.launch.launcher`` runs it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from deploy.security.credentials import endpoint as profile_endpoint


@dataclass(frozen=True)
class SwarmSpec:
    """What to launch.

    Attributes:
        scenario: Scenario name or ``.toml`` path.
        n: Number of robots (None: the scenario's).
        seed: Run seed (None: the scenario's); agents get it too.
        port: TCP port of the swarm's router (the world's under ``local``) on 127.0.0.1.
        swarm: Swarm name.
        record: MCAP file for a recorder, or None for no recorder.
        live: Port of a Foxglove WebSocket live view served by the recorder (one is started,
            recording into the log folder, when ``record`` is None), or None.
        timing_dir: Folder for each agent's ``--timing`` JSON, or None.
        log_dir: Folder for each process's output; None uses a temporary folder, removed after a
            clean stop.
        startup_timeout: Seconds for everything to be ready; None scales with n (30 + 0.4·n).
        stop_timeout: Seconds each process gets to exit after SIGINT before SIGKILL.
        agent_args: Extra arguments of every ``tfa agent``.
        wave: Agents are started in waves of this many, each wave's tokens awaited before the
            next, so that hundreds of interpreters starting at once do not starve the sessions
            already up (their leases expire under such a load spike).
        env: Extra environment of every process. Agents, forked from an interpreter that
            has already imported their modules, get it after the fork: a variable read at
            import time reaches them only from the launcher's own environment.
        agent_nice: Niceness added to every agent (0: none). With more agents than the cores
            can run, a positive value keeps the world (which serves them all) responsive.
        profile: ``local`` (the world is the router), ``secure`` or ``tls`` (a ``tfa router``
            with the swarm's access rules; see ``deploy.security.credentials``).
        secrets: The credentials folder of ``secure``/``tls`` (kept), or None for a temporary
            one.
        certs: ``tls`` only: an existing ``tfa certs`` folder instead of new certificates.
        overrides: ``SECTION.KEY=VALUE`` scenario overrides (``--set``), applied before ``n``
            and ``seed``; the world gets them too, and the agents read the result from it.
        snapshot: A file the world snapshots its bodies and time to every second; a world
            that exits is then started again from it (``deploy.launch.supervise``).
        router: ``local`` only: start a standalone ``tfa router`` on ``port`` (no identities)
            and make the world its client, as ``secure`` and ``tls`` always do; a router that
            exits is then started again (``deploy.launch.supervise``).
    """

    scenario: str = "flock20"
    n: int | None = None
    seed: int | None = None
    port: int = 7447
    swarm: str = "default"
    record: Path | None = None
    live: int | None = None
    timing_dir: Path | None = None
    log_dir: Path | None = None
    startup_timeout: float | None = None
    stop_timeout: float = 15.0
    agent_args: tuple[str, ...] = ()
    wave: int = 25
    agent_nice: int = 0
    env: tuple[tuple[str, str], ...] = ()
    profile: str = "local"
    secrets: Path | None = None
    certs: Path | None = None
    overrides: tuple[str, ...] = ()
    snapshot: Path | None = None
    router: bool = False

    @property
    def endpoint(self) -> str:
        return profile_endpoint(self.profile, self.port)
