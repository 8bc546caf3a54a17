"""Starts and stops the processes of one swarm: a world, an optional recorder, N agents, and
under the ``secure`` and ``tls`` profiles (or ``local`` with ``SwarmSpec.router``) the router
they all connect to.

Rules:
1. Each part is its own OS process in its own process group and session, running
   ``python -m deploy.child <command> ...`` (``tfa <command>`` that gets SIGTERM if the
   launcher dies, even by SIGKILL) with the launcher's interpreter. The router, the world and
   the recorder are started as such (``start_new_session``); agents are forked, with that same
   command line, from one interpreter that has imported them once (``deploy.launch.forked``),
   so that N agents do not import numpy and zenoh N times.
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
   ``tfa router`` started first (also under ``local`` with ``SwarmSpec.router``, there without
   identities), and every part, the launcher's own session too, has its own
   identity: the world ``world``, the recorder ``recorder``, agent i ``robot-<i>``. The
   launcher's session uses ``recorder``, the least-privileged identity its liveliness and
   status subscribers pass (``deploy.security.acl``: it may subscribe, query ``world/info``,
   and publish nothing). A temporary credentials folder is removed after a clean stop or a
   failed start-up.
6. Knows nothing of the control law; it only starts, watches and stops processes. What a part's
   exit during the run means is ``deploy.launch.supervise``'s: it ``retire``s exited agents
   (their exit is not the swarm's failure), and starts agents (``spawn_agent``) or the world
   (``restart_world``, from ``SwarmSpec.snapshot``) or the router (``restart_router``: the same
   command line, so the same endpoint and credentials) again. It counts the liveliness tokens
   that arrive (``token_arrivals``), so supervision can tell when the clients are back.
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
from collections import Counter
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from deploy.launch import PARENT_ENV, capacity
from deploy.launch.forked import AgentForker
from deploy.launch.part import Part, port_free
from deploy.launch.spec import SwarmSpec
from deploy.security.credentials import Credentials
from protocol.errors import LaunchError, TfaError
from protocol.keys import Keys
from world.runners import check_runner
from world.scenario import Scenario, load

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Launcher:
    """Runs a swarm for the duration of a ``with`` block.

    Args:
        spec: What to launch.
        machine: What this machine can hold (``deploy.launch.capacity``; read when None). A
            swarm larger than that is refused here, before anything starts.

    Attributes:
        scenario: The validated scenario (with ``n`` and ``seed`` applied).
        session: The launcher's own Zenoh client (for status), open inside the block.
        parts: Every process started, router (if any) and world first.
        creds: The identities of the parts (``secure``, ``tls``).
    """

    def __init__(self, spec: SwarmSpec, machine: capacity.Machine | None = None) -> None:
        self.spec = spec
        self.keys = Keys(spec.swarm)
        overrides = [*spec.overrides] + ([] if spec.n is None else [f"scenario.n={spec.n}"])
        if spec.seed is not None:
            overrides.append(f"scenario.seed={spec.seed}")
        self.scenario: Scenario = load(spec.scenario, overrides)
        check_runner(self.scenario, "world")  # before anything starts
        self.n = self.scenario.n
        capacity.check(self.n, capacity.this_machine() if machine is None else machine)
        self.seed = int(self.scenario.scenario.seed)
        self.creds = Credentials(spec.profile, self.n, spec.secrets, spec.certs)
        self.session: zenoh.Session | None = None
        self.parts: list[Part] = []
        self.retired: list[Part] = []      # parts that exited and were let go (supervise)
        self._where: list[str] = []
        self.alive: set[int] = set()
        self.world_alive = False
        self._arrivals: Counter[int | str] = Counter()  # robot id or "world" -> token PUTs
        self._cond = threading.Condition()
        self._held: list[Any] = []
        self._own_logs = spec.log_dir is None
        self.log_dir = Path(spec.log_dir) if spec.log_dir is not None else Path()
        self.exit_codes: dict[str, int] = {}
        self._forker = AgentForker()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Launcher:
        try:
            self.start()
        except BaseException as exc:
            self.stop()
            self.creds.remove()  # a failed start-up keeps no temporary credentials
            kept = self._own_logs and self.log_dir != Path() and self.log_dir.exists()
            if isinstance(exc, LaunchError) and kept:
                raise LaunchError(f"{exc}\n(agent logs kept in {self.log_dir})") from None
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

    def _spawn(self, name: str, args: list[str]) -> Part:
        """Starts a part that is not an agent (``spawn_agent`` forks those), read by a pipe."""
        cmd = [sys.executable, "-m", "deploy.child", *args]  # deploy.cli that dies with us
        popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, text=True, bufsize=1,
                                 start_new_session=True, env=self._env())
        part = Part(name, popen)
        part.start_reader()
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
        self._forker.warm()  # its imports overlap the router's and the world's start-up
        ep, creds, users = spec.endpoint, self.creds, self.creds.users
        where = ["--listen", ep]
        if creds.needed or spec.router:
            creds.create()
            self._spawn("router", self._router_args()).wait_line("READY router", deadline)
            where = ["--mode", "client", "--connect", ep, *creds.client_args(users.world)]
        self._where = where
        self._spawn_world(spec.scenario).wait_line("READY world", deadline)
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
                self.spawn_agent(i)
            self._check_exits()
            self._wait(lambda w=wave: all(i in self.alive for i in w), deadline,
                       lambda: f"{self.n - len(self.alive)} of {self.n} agent tokens")

    def _spawn_world(self, scenario: str) -> Part:
        spec = self.spec
        sets = [arg for item in spec.overrides for arg in ("--set", item)]
        keep = ([] if spec.snapshot is None else
                ["--snapshot", str(spec.snapshot), "--snapshot-every", "1"])
        return self._spawn("world", ["world", scenario, "--swarm", spec.swarm, *sets,
                                     "--n", str(self.n), "--seed", str(self.seed),
                                     "--set", f"scenario.seed={self.seed}", *keep,
                                     *self._where])

    def spawn_agent(self, robot_id: int, restart: bool = False) -> Part:
        """Starts agent ``robot_id`` (again, with ``restart``: its log is appended to)."""
        spec = self.spec
        args = ["agent", "--id", str(robot_id), "--swarm", spec.swarm, "--seed",
                str(self.seed), "--connect", spec.endpoint,
                *self.creds.client_args(self.creds.users.robot(robot_id)), *spec.agent_args]
        if spec.timing_dir is not None:
            args += ["--timing", str(Path(spec.timing_dir) / f"agent-{robot_id}.json")]
        log = self.log_dir / f"agent-{robot_id}.log"
        env = {"PYTHONUNBUFFERED": "1", **dict(spec.env)}
        child = self._forker.start(args, log, append=restart, env=env, nice=spec.agent_nice)
        part = Part(f"agent {robot_id}", child, log=log)
        self.parts.append(part)
        return part

    def restart_world(self, timeout: float = 60.0) -> None:
        """Starts the world again from ``spec.snapshot`` and waits for its ``READY`` line.

        Raises:
            LaunchError: without a snapshot file, or when the new world is not ready in time.
        """
        snap = self.spec.snapshot
        if snap is None or not Path(snap).is_file():
            raise LaunchError(f"cannot restart the world: no snapshot file {snap}")
        self._spawn_world(str(snap)).wait_line("READY world", time.monotonic() + timeout)

    def _router_args(self) -> list[str]:
        return ["router", *self.creds.router_args(), "--swarm", self.spec.swarm, "--n",
                str(self.n), "--listen", self.spec.endpoint]

    def restart_router(self, timeout: float = 60.0) -> None:
        """Starts the router again, as it was first started, and waits for its ``READY``.

        Raises:
            LaunchError: when it is not ready in time; it is then stopped and retired.
        """
        part = self._spawn("router", self._router_args())
        try:
            part.wait_line("READY router", time.monotonic() + timeout)
        except LaunchError:
            _killpg(part.popen.pid, signal.SIGKILL)
            self.retire(part)
            raise

    def token_arrivals(self) -> tuple[dict[int | str, int], set[int | str]]:
        """How many times each agent's token (by id) and the world's (``"world"``) arrived,
        and which of them are present now."""
        with self._cond:
            return dict(self._arrivals), {*self.alive, *(["world"] if self.world_alive else [])}

    def retire(self, part: Part) -> int:
        """Takes a part that exited out of ``parts`` (its exit is not the swarm's failure);
        returns its exit code."""
        code = part.popen.wait()
        part.exit_code = code
        part.close_output()
        self.parts.remove(part)
        self.retired.append(part)
        return code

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
                self._arrivals[rid] += 1
            else:
                self.alive.discard(rid)
            self._cond.notify_all()

    def _on_world(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.world_alive = sample.kind == zenoh.SampleKind.PUT
            self._arrivals["world"] += self.world_alive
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

    @property
    def crashed_during_run(self) -> bool:
        """Whether a part that exited during the run (and was let go) exited non-zero: its
        only output is then in its log, which is kept."""
        return any(part.exit_code != 0 for part in self.retired)

    def exited(self) -> list[Part]:
        """Parts that have exited on their own (while the swarm should be running)."""
        return [p for p in self.parts if p.popen.poll() is not None]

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
        own = self._own_logs and self.log_dir != Path() and self.log_dir.exists()
        if own and ((clean and not self.crashed_during_run) or not any(self.log_dir.iterdir())):
            shutil.rmtree(self.log_dir, ignore_errors=True)
        if clean:
            self.creds.remove()
        else:  # the launcher's folder is kept to look into; the processes' copies never are
            self.creds.remove_handed()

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
            part.close_output()


def _killpg(pgid: int, sig: int) -> None:
    """Signals process group ``pgid``, or process ``pgid`` when it has no group yet (a forked
    agent between its fork and its ``os.setsid``)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            os.kill(pgid, sig)
