"""Starts and stops the processes of one swarm: a world, an optional recorder, N agents, and
under the ``secure`` and ``tls`` profiles the router they all connect to.

Rules:
1. Each part is its own OS process in its own process group (``start_new_session``), started
   as ``python -m deploy.child <command> ...`` (``tfa <command>`` that gets SIGTERM if the
   launcher dies, even by SIGKILL) with the launcher's interpreter.
2. Readiness comes from signals, never sleeps: the router's ``READY router`` line (secure,
   tls), the world's ``READY world`` line, then the launcher's own Zenoh client sees the world's
   liveliness token, the recorder's ``READY record`` line, and one ``Keys.alive(id)`` token per
   agent; all within a start-up timeout.
3. All or nothing: if any part fails to start (bad scenario, port in use, a process exits
   early, the timeout passes), everything already started is stopped and ``LaunchError`` names
   what failed, with its last lines of output.
4. Stopping: SIGINT to every process group (agents, then world, then recorder, so the recording
   sees the tokens vanish, then the router), a bounded wait, SIGKILL as the fallback; every exit
   code is kept.
5. Under ``secure`` and ``tls`` (``deploy.security.credentials``) the world is a client of a
   ``tfa router`` started first, and every part, the launcher's own session too, has its own
   identity: the world ``world``, the recorder ``recorder``, agent i ``robot-<i>``. The
   launcher's session uses ``recorder``, the least-privileged identity its liveliness and
   status subscribers pass (``deploy.security.acl``: it may subscribe, query ``world/info``,
   and publish nothing). A temporary credentials folder is removed after a clean stop or a
   failed start-up.
6. Knows nothing of the control law; it only starts, watches and stops processes.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from deploy.launch import PARENT_ENV
from deploy.launch.part import Part, port_free
from deploy.security.credentials import Credentials
from deploy.security.credentials import endpoint as profile_endpoint
from protocol.errors import LaunchError, TfaError
from protocol.keys import Keys
from world.runners import check_runner
from world.scenario import Scenario, load

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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
        env: Extra environment of every process.
        agent_nice: Niceness added to every agent (0: none). With more agents than the cores
            can run, a positive value keeps the world (which serves them all) responsive.
        profile: ``local`` (the world is the router), ``secure`` or ``tls`` (a ``tfa router``
            with the swarm's access rules; see ``deploy.security.credentials``).
        secrets: The credentials folder of ``secure``/``tls`` (kept), or None for a temporary
            one.
        certs: ``tls`` only: an existing ``tfa certs`` folder instead of new certificates.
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

    @property
    def endpoint(self) -> str:
        return profile_endpoint(self.profile, self.port)



class Launcher:
    """Runs a swarm for the duration of a ``with`` block.

    Args:
        spec: What to launch.

    Attributes:
        scenario: The validated scenario (with ``n`` and ``seed`` applied).
        session: The launcher's own Zenoh client (for status), open inside the block.
        parts: Every process started, router (if any) and world first.
        creds: The identities of the parts (``secure``, ``tls``).
    """

    def __init__(self, spec: SwarmSpec) -> None:
        self.spec = spec
        self.keys = Keys(spec.swarm)
        overrides = [] if spec.n is None else [f"scenario.n={spec.n}"]
        if spec.seed is not None:
            overrides.append(f"scenario.seed={spec.seed}")
        self.scenario: Scenario = load(spec.scenario, overrides)
        check_runner(self.scenario, "world")  # before anything starts
        self.n = self.scenario.n
        self.seed = int(self.scenario.scenario.seed)
        self.creds = Credentials(spec.profile, self.n, spec.secrets, spec.certs)
        self.session: zenoh.Session | None = None
        self.parts: list[Part] = []
        self.alive: set[int] = set()
        self.world_alive = False
        self._cond = threading.Condition()
        self._held: list[Any] = []
        self._own_logs = spec.log_dir is None
        self.log_dir = Path(spec.log_dir) if spec.log_dir is not None else Path()
        self.exit_codes: dict[str, int] = {}

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Launcher:
        try:
            self.start()
        except BaseException as exc:
            self.stop()
            self.creds.remove()  # a failed start-up keeps no temporary credentials
            if isinstance(exc, TfaError | KeyboardInterrupt):
                raise
            raise LaunchError(f"start-up failed: {type(exc).__name__}: {exc}") from exc
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _deadline(self) -> float:
        timeout = self.spec.startup_timeout
        return time.monotonic() + (30.0 + 0.4 * self.n if timeout is None else timeout)

    def _env(self) -> dict[str, str]:
        return {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_ENV: str(os.getpid()),
                **dict(self.spec.env)}

    def _spawn(self, name: str, args: list[str], log: Path | None = None,
               nice: int = 0) -> Part:
        cmd = [sys.executable, "-m", "deploy.child", *args]  # deploy.cli that dies with us
        if nice:  # nice(1) execs the interpreter: same pid, every later thread inherits it
            cmd = ["nice", "-n", str(nice), *cmd]
        if log is None:
            popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, text=True, bufsize=1,
                                     start_new_session=True, env=self._env())
            part = Part(name, popen)
            part.start_reader()
        else:
            with open(log, "w", encoding="utf-8") as out:
                popen = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, text=True,
                                         start_new_session=True, env=self._env())
            part = Part(name, popen, log=log)
        self.parts.append(part)
        return part

    def start(self) -> None:
        """Starts every part and waits until all are ready (see the module rules)."""
        spec = self.spec
        if spec.wave < 1:
            raise LaunchError(f"wave must be >= 1, got {spec.wave}")
        if not port_free(spec.port):
            raise LaunchError(f"port {spec.port} on 127.0.0.1 is already in use; pick another "
                              f"with --port")
        if spec.record is not None and not Path(spec.record).parent.is_dir():
            raise LaunchError(f"--record {spec.record}: folder does not exist")
        if self._own_logs:
            self.log_dir = Path(tempfile.mkdtemp(prefix="tfa-spawn-"))
        deadline = self._deadline()
        ep, creds, users = spec.endpoint, self.creds, self.creds.users
        where = ["--listen", ep]
        if creds.needed:
            creds.create()
            router = self._spawn("router", ["router", *creds.router_args(), "--swarm",
                                            spec.swarm, "--n", str(self.n), "--listen", ep])
            router.wait_line("READY router", deadline)
            where = ["--mode", "client", "--connect", ep, *creds.client_args(users.world)]
        world = self._spawn("world", ["world", spec.scenario, "--swarm", spec.swarm,
                                      "--n", str(self.n), "--seed", str(self.seed),
                                      "--set", f"scenario.seed={self.seed}", *where])
        world.wait_line("READY world", deadline)
        self._open_session()
        self._wait(lambda: self.world_alive, deadline, "the world's liveliness token")
        if spec.record is not None or spec.live is not None:
            out = spec.record if spec.record is not None else self.log_dir / "live.mcap"
            live = [] if spec.live is None else ["--live", str(spec.live)]
            rec = self._spawn("recorder", ["record", "--out", str(out), *live,
                                           "--swarm", spec.swarm, "--connect", ep,
                                           *creds.client_args(users.recorder)])
            rec.wait_line("READY record", deadline)
        for first in range(0, self.n, spec.wave):
            wave = range(first, min(first + spec.wave, self.n))
            for i in wave:
                args = ["agent", "--id", str(i), "--swarm", spec.swarm,
                        "--seed", str(self.seed), "--connect", ep,
                        *creds.client_args(users.robot(i)), *spec.agent_args]
                if spec.timing_dir is not None:
                    args += ["--timing", str(Path(spec.timing_dir) / f"agent-{i}.json")]
                self._spawn(f"agent {i}", args, log=self.log_dir / f"agent-{i}.log",
                            nice=spec.agent_nice)
            self._check_exits()
            self._wait(lambda w=wave: all(i in self.alive for i in w), deadline,
                       lambda: f"{self.n - len(self.alive)} of {self.n} agent tokens")

    def _open_session(self) -> None:
        conf = self.creds.session_config(self.creds.users.recorder, self.spec.endpoint)
        try:
            self.session = zenoh.open(conf)
        except Exception as exc:
            raise LaunchError(f"cannot connect to the world at {self.spec.endpoint}: "
                              f"{exc}") from None
        live = self.session.liveliness()
        self._held.append(live.declare_subscriber(self.keys.alive_all, self._on_alive,
                                                  history=True))
        self._held.append(live.declare_subscriber(self.keys.world_alive, self._on_world,
                                                  history=True))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            rid = self.keys.robot_id_of(str(sample.key_expr), "alive")
        except TfaError:
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(rid)
            else:
                self.alive.discard(rid)
            self._cond.notify_all()

    def _on_world(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.world_alive = sample.kind == zenoh.SampleKind.PUT
            self._cond.notify_all()

    def _check_exits(self) -> None:
        for part in self.parts:
            if part.popen.poll() is not None:
                raise LaunchError(f"{part.name} exited with code {part.popen.returncode} "
                                  f"during start-up; its last output:\n{part.last_output()}")

    def _wait(self, ready: Any, deadline: float, what: Any) -> None:
        with self._cond:
            while not ready():
                self._cond.release()
                try:
                    self._check_exits()
                finally:
                    self._cond.acquire()
                left = deadline - time.monotonic()
                if left <= 0:
                    label = what() if callable(what) else what
                    raise LaunchError(f"start-up timed out waiting for {label}")
                self._cond.wait(min(left, 0.2))

    def exited(self) -> list[Part]:
        """Parts that have exited on their own (while the swarm should be running)."""
        return [p for p in self.parts if p.popen.poll() is not None]

    def watch(self, until: float, tick: Callable[[], None], period: float = 0.5) -> list[str]:
        """Runs the swarm until ``time.monotonic()`` reaches ``until`` or a part exits.

        Args:
            until: The end, in ``time.monotonic()`` seconds.
            tick: Called every ``period`` seconds (a status display); it prints, not this.
            period: Seconds between ticks (the last one is shorter, to end at ``until``).

        Returns:
            The names of the parts that exited on their own ([] when ``until`` came first).
        """
        failed: list[str] = []
        while time.monotonic() < until and not failed:
            time.sleep(min(period, max(0.0, until - time.monotonic())))
            tick()
            failed = [p.name for p in self.exited()]
        return failed

    # ------------------------------------------------------------------ stopping
    def stop(self) -> dict[str, int]:
        """Stops everything (see the module rules); returns exit codes by part name.

        A second Ctrl-C (or SIGTERM) while stopping is ignored, so it cannot cut the stop short
        and leave processes behind.
        """
        shield = threading.current_thread() is threading.main_thread()
        saved = [signal.signal(sig, signal.SIG_IGN) for sig in STOP_SIGNALS] if shield else []
        try:
            self._stop_all()
        finally:
            for sig, handler in zip(STOP_SIGNALS, saved, strict=False):
                signal.signal(sig, handler)
        return dict(self.exit_codes)

    def _stop_all(self) -> None:
        agents = [p for p in self.parts if p.name.startswith("agent")]
        others = [p for p in self.parts if p.name == "world"]
        recorder = [p for p in self.parts if p.name == "recorder"]
        for group in (agents, others, recorder):
            self._stop_group(group)
        if self.session is not None:
            for item in self._held:
                item.undeclare()
            self._held.clear()
            self.session.close()
            self.session = None
        self._stop_group([p for p in self.parts if p.name == "router"])
        for part in self.parts:
            if part.exit_code is not None:
                self.exit_codes[part.name] = part.exit_code
        clean = all(code == 0 for code in self.exit_codes.values())
        if self._own_logs and clean and self.log_dir != Path() and self.log_dir.exists():
            shutil.rmtree(self.log_dir, ignore_errors=True)
        if clean:
            self.creds.remove()

    def _stop_group(self, parts: list[Part]) -> None:
        live = [p for p in parts if p.exit_code is None]
        for part in live:
            if part.popen.poll() is None:
                _killpg(part.popen.pid, signal.SIGINT)
        deadline = time.monotonic() + self.spec.stop_timeout
        for part in live:
            try:
                part.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _killpg(part.popen.pid, signal.SIGKILL)
                part.popen.wait(5)
                part.killed = True
            part.exit_code = -9 if part.killed else part.popen.returncode
            if part._reader is not None:
                part._reader.join(5)
            if part.popen.stdout is not None:
                part.popen.stdout.close()


def _killpg(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)
