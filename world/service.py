"""The Zenoh shell of the world: declares the keys of ``protocol/README.md`` over a WorldCore.

Rules:
1. Thin: every decision about a message is ``world.core``'s; this module only moves bytes
   between Zenoh and the core, counts, logs and keeps time.
2. One queryable on ``Keys.sense_all`` answers every robot (the id is parsed from the key);
   a rejected query gets ``reply_err("<reason>: <detail>")``. Nothing a peer sends can raise out
   of a callback: unexpected errors are counted as ``internal`` and logged. ``world/info`` and
   ``world/stats`` take nothing: a query with a payload, an attachment or selector parameters
   is refused here (``bad-query``; a Zenoh-level check, so it lives in the shell).
3. Zenoh callbacks run on Zenoh's threads; the core's lock guards the shared state. The physics
   loop runs on its own thread, ticks scheduled at ``t0 + k * dt`` on the monotonic clock (late
   ticks run at once and are counted, so world time never drifts from the wall). If it fails
   (a bug), the service stops and ``failed`` is True.
4. Commands take no callback: their samples wait in a FIFO channel (``command_queue(n)``
   deep; when it is full, the Zenoh thread delivering the next one waits for the next tick,
   and so may the other traffic that thread carries: nothing is dropped) that the physics
   thread empties at the start of each tick, before it moves the bodies; the tick applies
   each robot's latest. So a command costs no thread wake-up of its own (a callback thread
   took 78 µs of CPU a command in a 20-agent swarm on this 2-core machine). Each command is
   stamped with its arrival: the router's timestamp of the sample (``arrival``), else the
   time of the drain.
5. ``SenseExchange`` is put on ``Keys.served(id)`` only while a subscriber matches
   ``Keys.served_all``: one publisher declared on that wildcard, never put on, whose one
   matching listener keeps a flag; the exchanges are session puts on the concrete keys. So the
   world's threads and declarations do not grow with n (zenoh-python runs each callback on its
   own thread, and declaring a publisher per robot costs time quadratic in n: 8.5 s for 10,000).
6. ``WorldService`` is a context manager: leaving it stops the loop, undeclares the command
   channel (a full one holds a Zenoh thread, and the session would not close) and closes the
   session.
"""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, TextIO

import zenoh

from protocol.errors import LaunchError, ProtocolError
from world.core import WorldCore
from world.counters import Counters, encode_stats
from world.files import write_atomic
from world.scenario import Scenario
from world.snapshot import snapshot_toml


def command_queue(n: int) -> int:
    """How many commands the channel holds between two physics ticks (rule 4): 8 a robot,
    at least 256 and at most 4,096. Enough for every robot's commands of a tick many times
    over (a tick of 0.05 s empties up to 80,000 a second), and few enough that a flood of
    hostile payloads queued there stays a few MiB (the RSS bound of ``tests/test_hostile``)."""
    return min(4096, max(256, 8 * n))


def arrival(stamp_ns: int | None, wall_ns: int, now: float, since: float) -> float:
    """When a drained command arrived, on the monotonic clock (rule 4), s.

    Args:
        stamp_ns: The sample's Zenoh timestamp (the wall clock of the router that received
            it), ns since the Unix epoch, or None when it has none.
        wall_ns: The wall clock at the drain, ns since the Unix epoch.
        now: The monotonic clock at the drain, s.
        since: The monotonic time of the previous drain, s: a command drained now arrived
            after it started, so a stamp is clamped to ``[since, now]`` (a wall clock that
            stepped, or another host's router, cannot make a command older or newer than that).
    """
    if stamp_ns is None:
        return now
    return min(now, max(since, now - (wall_ns - stamp_ns) * 1e-9))


class WorldService:
    """A running world: a Zenoh session, its declarations, and the physics thread.

    Args:
        scenario: The validated scenario.
        swarm: The swarm name (second chunk of every key).
        seed: Seed of start positions and sensor model.
        conf: The zenoh session config, built by the command that starts the world.
        status_every: Seconds between status log lines; 0 disables them.
        log: Where log lines go (stderr by default).
        snapshot: A file to write snapshots to (``world.snapshot``), or None.
        snapshot_every: Seconds between snapshots (one more is written on exit); 0 = exit only.
    """

    def __init__(self, scenario: Scenario, swarm: str, seed: int, conf: zenoh.Config,
                 status_every: float = 5.0, log: TextIO | None = None,
                 snapshot: Path | None = None, snapshot_every: float = 0.0) -> None:
        self.log = log or sys.stderr
        print(f"world: starting swarm={swarm} n={scenario.n}", file=self.log, flush=True)
        self._snapshot = snapshot
        self._snapshot_every = snapshot_every
        self.core = WorldCore(scenario, swarm, seed)
        self.keys = self.core.keys
        self.counters = Counters(self.log)
        self._conf = conf
        self._status_every = status_every
        self._state_period = 1.0 / float(scenario.runtime.state_rate_hz)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="world-physics", daemon=True)
        self._session: zenoh.Session | None = None
        self._held: list[Any] = []          # declarations kept alive (tokens undeclare on GC)
        self._recorded = False              # a subscriber matches Keys.served_all
        self._state_pub: zenoh.Publisher | None = None
        self._late = 0
        self._started = time.monotonic()
        self._commands: zenoh.Subscriber[Any] | None = None
        self._drained = -math.inf
        self._take_command = self._guard("cmd", self._on_cmd)  # rule 2, on the physics thread
        self.failed = False                 # the physics loop stopped on an error (rule 3)

    # ------------------------------------------------------------------------- lifecycle
    def __enter__(self) -> WorldService:
        try:
            self._session = zenoh.open(self._conf)
        except Exception as exc:  # zenoh.ZError: endpoint in use, unreachable router, ...
            raise LaunchError(f"cannot open the zenoh session: {exc}") from None
        try:
            self._prepare(self._session)
            self._declare(self._session)
        except BaseException:
            self._session.close()
            raise
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(10)
        if self._commands is not None:  # before the session closes (rule 6)
            commands, self._commands = self._commands, None
            commands.undeclare()
        if self._session is not None:
            self._before_close()
        self.write_snapshot()
        if self._session is not None:
            self._held.clear()
            self._session.close()
            self._session = None

    def stop(self) -> None:
        """Asks the physics loop to end (safe from a signal handler)."""
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Blocks until ``stop`` was called (or ``timeout``); returns True if stopped."""
        return self._stop.wait(timeout)

    def _prepare(self, s: zenoh.Session) -> None:
        """Hook: runs on the open session before the protocol is declared (bridges wait for
        their robots here). The world service needs nothing."""

    def _before_close(self) -> None:
        """Hook: runs after the physics loop stopped, before the session closes (bridges
        send their robots a last zero command here). The world service needs nothing."""

    def _declare(self, s: zenoh.Session) -> None:
        k = self.keys
        self._state_pub = s.declare_publisher(k.state)
        served = s.declare_publisher(k.served_all)  # for its matching status only
        self._held += [served, served.declare_matching_listener(self._on_matching)]
        # matching_status is a MatchingStatus object in zenoh-python 1.10 (a bool in the stubs)
        status = served.matching_status
        self._recorded = self._recorded or bool(getattr(status, "matching", status))
        queue: zenoh.handlers.FifoChannel[zenoh.Sample] = zenoh.handlers.FifoChannel(
            command_queue(self.core.n))
        self._commands = s.declare_subscriber(k.cmd_all, queue)  # undeclared first (rule 6)
        self._held += [
            s.liveliness().declare_subscriber(k.alive_all, self._guard("alive", self._on_alive),
                                              history=True),
            s.declare_queryable(k.sense_all, self._guard("sense", self._on_sense)),
            s.declare_queryable(k.info, self._guard("info", self._on_info)),
            s.declare_queryable(k.stats, self._guard("stats", self._on_stats)),
            s.liveliness().declare_token(k.world_alive),
        ]

    # ------------------------------------------------------------------------- callbacks
    def _guard(self, channel: str, fn: Any) -> Any:
        """Wraps a callback so that nothing escapes into Zenoh's thread."""
        def run(*item: Any) -> None:
            try:
                fn(*item)
            except Exception as exc:  # the world never crashes on input
                if self.counters.reject(channel, ProtocolError("internal", repr(exc))):
                    traceback.print_exc(file=self.log)  # rate-limited like the line above
        return run

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._recorded = bool(status.matching)

    def _take_commands(self, now: float) -> None:
        """Empties the command channel at monotonic time ``now`` (rule 4)."""
        commands = self._commands
        if commands is None:
            return
        wall, since, self._drained = time.time_ns(), self._drained, now
        while (sample := commands.try_recv()) is not None:
            stamp = sample.timestamp
            at = arrival(None if stamp is None else stamp.get_time_as_ntp64().as_nanos(),
                         wall, now, since)
            self._take_command(sample, at)

    def _on_cmd(self, sample: zenoh.Sample, at: float) -> None:
        key = str(sample.key_expr)
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            self.core.handle_command(key, sample.payload.to_bytes(), at)
        except ProtocolError as exc:
            self.counters.reject("cmd", exc, key)
            return
        self.counters.count("commands")

    def _on_alive(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        present = sample.kind == zenoh.SampleKind.PUT
        try:
            i = self.core.set_liveliness(key, present)
        except ProtocolError as exc:
            self.counters.reject("alive", exc, key)
            return
        self.counters.count("tokens_up" if present else "tokens_down")
        if not present:
            print(f"world: robot {i} is gone (liveliness token vanished)", file=self.log,
                  flush=True)

    def _on_sense(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        payload = query.payload
        try:
            answer = self.core.answer_sense(key, None if payload is None else payload.to_bytes())
        except ProtocolError as exc:
            self.counters.reject("sense", exc, key)
            query.reply_err(str(exc).encode())
            return
        # The core checked that the key is the concrete tfa/<swarm>/sense/<id> of the robot, so
        # the query's own key expression is the reply's key (no string to parse again).
        query.reply(query.key_expr, answer.reply)
        self.counters.count("served")
        if self._recorded and self._session is not None:
            self._session.put(self.keys.served(answer.robot), self.core.exchange(answer))
            self.counters.count("exchanges_published")

    def _plain(self, channel: str, query: zenoh.Query) -> bool:
        """True when ``query`` carries nothing; else rejects it (``bad-query``) and says False."""
        extras = [what for what, present in (("a payload", query.payload is not None),
                                             ("an attachment", query.attachment is not None),
                                             ("selector parameters", bool(str(query.parameters))))
                  if present]
        if not extras:
            return True
        exc = ProtocolError("bad-query", f"world/{channel} takes no payload, attachment or "
                                         f"parameters; got {' and '.join(extras)}")
        self.counters.reject(channel, exc, str(query.key_expr))
        query.reply_err(str(exc).encode())
        return False

    def _on_info(self, query: zenoh.Query) -> None:
        if self._plain("info", query):
            query.reply(self.keys.info, self.core.info_bytes())
            self.counters.count("info_answered")

    def _on_stats(self, query: zenoh.Query) -> None:
        if self._plain("stats", query):
            self.counters.count("stats_answered")
            query.reply(self.keys.stats, encode_stats(self.counters.snapshot(),
                                                      self.extra_stats()))

    def extra_stats(self) -> dict[str, Any]:
        """Stats beyond the counters: time, tick, census, late ticks, matched recorders."""
        with self.core.lock:
            t, tick = self.core.t, self.core.tick
        return {"t": t, "tick": tick, "n": self.core.n, **self.core.census(),
                "late_ticks": self._late, "served_matched": int(self._recorded)}

    # --------------------------------------------------------------------------- physics
    def _publish_state(self) -> None:
        assert self._state_pub is not None
        self._state_pub.put(self.core.state().encode())
        self.counters.count("states")

    def _loop(self) -> None:
        try:
            self._run_loop()
        except Exception:  # a bug, not input: log it and stop the service visibly
            traceback.print_exc(file=self.log)
            print("world: physics loop failed; stopping", file=self.log, flush=True)
            self.failed = True
            self._stop.set()

    def _run_loop(self) -> None:
        dt = self.core.dt
        t0 = time.monotonic()
        # The first multiple of the state period after now: a resumed world starts at t > 0.
        next_state = math.floor(self.core.t / self._state_period + 1e-9) * self._state_period
        next_status = t0 + self._status_every
        next_snapshot = t0 + self._snapshot_every
        k = 0
        self._publish_state()
        next_state += self._state_period
        while not self._stop.is_set():
            k += 1
            wait = t0 + k * dt - time.monotonic()
            if wait > 0:
                if self._stop.wait(wait):
                    break
            else:
                self._late += 1
            now = time.monotonic()
            self._take_commands(now)
            self.core.step(now)
            if self.core.t >= next_state - 1e-9:
                self._publish_state()
                while next_state <= self.core.t + 1e-9:
                    next_state += self._state_period
            if self._snapshot_every > 0 and now >= next_snapshot:
                next_snapshot += self._snapshot_every
                self.write_snapshot()
            if self._status_every > 0 and now >= next_status:
                next_status += self._status_every
                print(f"world: status {self.status_line()}", file=self.log, flush=True)

    def write_snapshot(self) -> None:
        """Writes the snapshot file now (if one was asked for); a failure is logged, counted."""
        if self._snapshot is None:
            return
        with self.core.lock:
            text = snapshot_toml(self.core.scenario, self.core.pos, self.core.t, self.core.tick)
        try:
            write_atomic(self._snapshot, text, durable=False)  # on the physics thread
        except OSError as exc:
            self.counters.count("snapshot_errors")
            print(f"world: cannot write snapshot {self._snapshot}: {exc}", file=self.log,
                  flush=True)
            return
        self.counters.count("snapshots")

    def status_line(self) -> str:
        """``t=.. tick=.. alive=a waiting=w gone=g late_ticks=..; traffic...; rejected...``."""
        e = self.extra_stats()
        return (f"t={e['t']:.2f} tick={e['tick']} alive={e['alive']} waiting={e['waiting']} "
                f"gone={e['gone']} late_ticks={e['late_ticks']} "
                f"served_matched={e['served_matched']}; {self.counters.summary()}")
