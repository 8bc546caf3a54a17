"""The agent shell: one robot as its own process, on its own clock, over Zenoh.

Rules:
1. Owns the loop of one robot: ask the world what the robot senses (a query on
   ``Keys.sense(id)``), run the pure law (the scenario's ``control.law`` from ``agents.laws``:
   its compiled reply reader where the registry has one, ``Law.one_reply``, which for TFA is
   ``agents.kernel.reply``: the reply's bytes to the command in one call; else its one-robot
   path, ``Law.one_robot``, which for TFA is ``agents.fast.decide``, equal to
   ``agents.controller.decide``, on the reply decoded to lists by ``protocol.sense_rows``;
   else its numpy law on a ``SenseReply``), publish a ``Command``
   with the same seq. Request and command are spliced by ``protocol.splice``: the bytes of
   their ``encode()``, for less work a tick.
   A law that uses velocities asks for them (a version-2 ``SenseRequest``); TFA sends version
   1. The laws live in ``agents/``; this module only moves data.
2. Its rate, phase and jitter are its own (``agents.timing.Schedule`` seeded with (seed, id));
   ticks are scheduled on the monotonic clock and never synchronised with other robots.
3. When the world does not answer (timeout, error, world gone) it holds still: it publishes a
   zero command and keeps trying, and resumes as soon as replies come back.
4. Light: imports only numpy, msgpack, zenoh and our pure modules (numba too, once a law with
   a compiled reader runs); no scipy, no rich, no mcap.
5. Knows nothing of other robots, of the world's physics or of recordings.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, NamedTuple

import numpy as np
import zenoh

from agents.controller import Observation
from agents.laws import Controller
from agents.robot import ConfigReader, RobotConfig
from agents.timing import DEFAULT_TIMEOUT_FRACTION, Schedule, TickLog
from protocol.errors import LaunchError, ProtocolError
from protocol.keys import Keys, check_robot_id
from protocol.messages import SenseReply, WorldInfo
from protocol.sense_rows import SenseRows, decode_rows
from protocol.splice import CommandBytes, RequestBytes

#: Seconds between WorldInfo queries while waiting for the world to appear.
INFO_RETRY = 0.5
#: Seconds between attempts to open the session while the router is not there yet.
CONNECT_RETRY = 0.25


@dataclass(frozen=True)
class AgentOptions:
    """How to run one agent.

    Attributes:
        robot_id: The robot this process drives.
        swarm: The swarm name (second chunk of every key).
        seed: Run seed; with the id it draws the agent's rate, phase and jitter.
        config: Parameters from a local scenario; None reads them from the world's
            ``WorldInfo.scenario`` through ``read_config``.
        read_config: How to read the world's scenario text (``ConfigReader``).
        sense_timeout: Seconds to wait for a sense reply; None means half the agent's period.
        connect_wait: Seconds to keep trying to reach the world's router when the agent starts
            first (a Zenoh client cannot open a session without one); 0 tries once.
    """

    robot_id: int
    swarm: str = "default"
    seed: int = 0
    config: RobotConfig | None = None
    read_config: ConfigReader | None = None
    sense_timeout: float | None = None
    connect_wait: float = 30.0

    def __post_init__(self) -> None:
        check_robot_id(self.robot_id)
        Keys(self.swarm)
        if not (self.connect_wait >= 0 and np.isfinite(self.connect_wait)):
            raise ValueError(f"connect wait must be >= 0 s, got {self.connect_wait!r}")
        if self.sense_timeout is not None and not self.sense_timeout > 0:
            raise ValueError(f"sense timeout must be > 0 s, got {self.sense_timeout!r}")
        if self.config is None and self.read_config is None:
            raise ValueError("an agent needs a local config or a reader of the world's scenario")


def observation_of(reply: SenseReply) -> Observation:
    """The controller's view of a sense reply (both are in the robot's compass frame)."""
    target = None if reply.target is None else np.asarray(reply.target, dtype=np.float64)
    velocity = None if reply.velocity is None else np.asarray(reply.velocity, dtype=np.float64)
    return Observation(neighbours=reply.neighbours, obstacles=reply.obstacles, target=target,
                       velocity=velocity, neighbour_velocities=reply.neighbour_velocities)


class Decided(NamedTuple):
    """A sense reply read and decided by ``Law.one_reply`` in one call: its id and seq, and
    the command ``vel`` (units/s, compass frame). A tuple: one is made every tick."""

    id: int
    seq: int
    vel: tuple[float, float]


#: A sense reply as the loop holds it: ``SenseReply``, ``SenseRows`` for a one-robot law, or
#: ``Decided`` where the compiled reader took it.
Sensed = SenseReply | SenseRows | Decided


def law_of_reply(law: Controller) -> tuple[Callable[[bytes], Sensed],
                                           Callable[[Any], tuple[float, float]]]:
    """The robot's law as the loop runs it: how to decode a reply, and the law on it.

    A law with a compiled reply reader (``Law.one_reply``: TFA's ``agents.kernel.reply``) reads
    and decides in one call each reply of the world's layout; any other reply goes the
    one-robot way. A law with a one-robot path (``Law.one_robot``: TFA's ``agents.fast.decide``,
    proven equal to the numpy law, which stays the definition) runs it on
    ``protocol.sense_rows``' lists (the same checks as ``SenseReply.decode``, without numpy);
    every other law runs its numpy ``Controller.decide`` on a ``SenseReply``.

    Returns:
        ``(decode, decide)``: payload bytes to a validated reply (raises ``ProtocolError``),
        and that reply to ``(vx, vy)``, units/s.
    """
    one_robot = law.spec.one_robot
    if one_robot is not None:
        params = law.params

        def fast_law(reply: SenseRows) -> tuple[float, float]:
            return one_robot(reply.neighbours, reply.obstacles, reply.target, params)
        read = None if law.spec.one_reply is None else law.spec.one_reply(params)
        if read is None:
            return decode_rows, fast_law

        def decode(payload: bytes) -> Sensed:
            status, rid, seq, vx, vy = read(payload)
            return Decided(rid, seq, (vx, vy)) if status == 0 else decode_rows(payload)

        def decide(sensed: Decided | SenseRows) -> tuple[float, float]:
            return sensed.vel if isinstance(sensed, Decided) else fast_law(sensed)
        return decode, decide

    def numpy_law(reply: SenseReply) -> tuple[float, float]:
        out = law.decide(observation_of(reply))
        return float(out[0]), float(out[1])
    return SenseReply.decode, numpy_law


class Agent:
    """One robot's process-side loop; a context manager owning the Zenoh session.

    Args:
        options: What to run.
        config: The Zenoh config (a client of the world's router, normally).
        say: Where status lines go (``READY agent id=<id>`` and hold/resume notices).
        stop: Set to give up waiting for the router (``run`` then returns at once).

    Raises:
        LaunchError: on ``__enter__`` when no session opened within ``connect_wait``.
    """

    def __init__(self, options: AgentOptions, config: zenoh.Config,
                 say: Callable[[str], None] = print,
                 stop: threading.Event | None = None) -> None:
        self.options = options
        self._stop = stop or threading.Event()
        self.keys = Keys(options.swarm)
        self._config = config
        self._say = say
        self._session: zenoh.Session | None = None
        self._token: zenoh.LivelinessToken | None = None  # kept: undeclared when collected
        self._publisher: zenoh.Publisher | None = None
        self.log: TickLog | None = None
        self.schedule: Schedule | None = None
        self.controller: Controller | None = None
        self.ready = False
        self.holding = False
        self._timeout = 0.0  # s, the sense timeout in use (set when the loop starts)
        #: Sense replies this agent refused, by reason: a ``ProtocolError`` reason of the
        #: decoder, ``error-reply`` (the world answered with an error), ``not-mine`` (a valid
        #: reply for another robot or another seq); ``WorldInfo`` replies refused while it
        #: waits for the world as ``info/<reason>``. Only the loop's thread writes it.
        self.rejected: Counter[str] = Counter()

    def __enter__(self) -> Agent:
        rid = self.options.robot_id
        deadline = time.monotonic() + self.options.connect_wait
        waiting = False
        while self._session is None:
            try:
                self._session = zenoh.open(self._config)
            except Exception as exc:  # zenoh raises ZError with the cause
                if time.monotonic() >= deadline:
                    raise LaunchError(f"agent {rid}: cannot open a zenoh session: {exc}") from None
                if not waiting:
                    self._say(f"agent {rid}: no router yet, holding still and retrying for up "
                              f"to {self.options.connect_wait:g} s")
                    waiting = True
                if self._stop.wait(CONNECT_RETRY):
                    return self  # stopped before the world appeared: run() returns at once
        self._publisher = self._session.declare_publisher(self.keys.cmd(rid))
        self._token = self._session.liveliness().declare_token(self.keys.alive(rid))
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Undeclares the token and closes the session; safe to call twice."""
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._session is not None:
            self._session.close()
            self._session = None

    def _require(self) -> zenoh.Session:
        if self._session is None:
            raise LaunchError("agent used outside its 'with' block")
        return self._session

    def config_from_world(self, stop: threading.Event) -> RobotConfig | None:
        """Queries ``Keys.info`` until the world answers with a valid ``WorldInfo``.

        Returns:
            The robot's config from the world's scenario, or None when ``stop`` was set first.

        Raises:
            ConfigError: when the world's scenario text is not a valid scenario.
        """
        session = self._require()
        while not stop.is_set():
            for reply in session.get(self.keys.info, timeout=1.0):
                if reply.ok is None:
                    self.rejected["info/error-reply"] += 1
                    continue
                try:
                    info = WorldInfo.decode(reply.ok.payload.to_bytes())
                except ProtocolError as exc:
                    self.rejected[f"info/{exc.reason}"] += 1
                    continue
                assert self.options.read_config is not None
                return self.options.read_config(info.scenario,
                                                f"WorldInfo of swarm {info.swarm!r}")
            stop.wait(INFO_RETRY)
        return None

    def _sense(self, querier: zenoh.Querier, seq: int, now: float, request_bytes: RequestBytes,
               decode: Callable[[bytes], Sensed]) -> Sensed | None:
        rid = self.options.robot_id
        request = request_bytes(seq, now)
        try:
            for reply in querier.get(payload=request):
                if reply.ok is None:
                    self.rejected["error-reply"] += 1
                    continue
                try:
                    sensed = decode(reply.ok.payload.to_bytes())
                except ProtocolError as exc:
                    self.rejected[exc.reason] += 1
                    continue
                if sensed.id == rid and sensed.seq == seq:
                    return sensed
                self.rejected["not-mine"] += 1
        except Exception:  # zenoh errors (session closing, no route): the world is not there
            return None
        return None

    def run(self, stop: threading.Event) -> TickLog | None:
        """Runs the loop until ``stop`` is set.

        Returns:
            The per-tick timing, or None when stopped before the parameters were known.
        """
        if self._session is None and self._stop.is_set():
            return None  # stopped while waiting for the router
        session = self._require()
        opts = self.options
        config = opts.config or self.config_from_world(stop)
        if config is None:
            return None
        self.schedule = sched = Schedule.draw(config.rate_hz, config.rate_spread, config.jitter,
                                              opts.seed, opts.robot_id, time.monotonic())
        self.controller = law = config.controller(sched.period)
        moving = law.spec.uses_velocities
        decode, decide = law_of_reply(law)
        request, command = RequestBytes(opts.robot_id, moving), CommandBytes(opts.robot_id)
        self.log = log = TickLog(period=sched.period)
        timeout = opts.sense_timeout or DEFAULT_TIMEOUT_FRACTION * sched.period
        self._timeout = timeout
        querier = session.declare_querier(self.keys.sense(opts.robot_id), timeout=timeout)
        publisher = self._publisher
        assert publisher is not None
        k = seq = 0
        try:
            while True:
                due = sched.due(k)
                wait = due - time.monotonic()
                if stop.wait(wait) if wait > 0 else stop.is_set():
                    break
                seq += 1
                started = time.monotonic()
                sensed = self._sense(querier, seq, started, request, decode)
                vel = (0.0, 0.0) if sensed is None else decide(sensed)
                try:  # noqa: SIM105 (contextlib.suppress makes an object a tick)
                    publisher.put(command(seq, time.monotonic(), vel))
                except Exception:  # no router: the command is lost
                    pass
                commanded = time.monotonic()
                log.add(due, started, commanded, sensed is not None)
                self._note(sensed is not None)
                nxt = sched.next_index(k + 1, time.monotonic())
                for j in range(k + 1, nxt):
                    log.skip(sched.nominal(j))
                k = nxt
        finally:
            querier.undeclare()
        return log

    def _note(self, answered: bool) -> None:
        rid = self.options.robot_id
        if answered and not self.ready:
            self.ready = True
            self._say(f"READY agent id={rid}")
        if answered and self.holding:
            self.holding = False
            self._say(f"agent id={rid}: world answers again, resuming")
        elif not answered and not self.holding:
            self.holding = True
            self._say(f"agent id={rid}: no sense reply, holding still (none within the "
                      f"{self._timeout * 1e3:.0f} ms sense timeout: the world is gone or slow; "
                      "for a link with a longer round trip, raise --sense-timeout)")
