"""The world's ground truth and its rules, without Zenoh: what ``tfa world`` serves.

Rules:
1. ``WorldCore`` owns the bodies (positions, applied velocities, latest commands, liveliness)
   under one lock; Zenoh callbacks and the physics thread call its methods concurrently.
2. Input comes in as ``(key, payload bytes)``, exactly as it came off the wire, and is fully
   checked here: a bad message raises ``ProtocolError`` (reason as in ``protocol/README.md``)
   and changes nothing. Nothing here raises anything else on input.
3. The spatial index is rebuilt once per physics tick, never per query; a sense query reads the
   snapshot of the last tick (``SenseReply.t`` is that tick's world time). With an exact
   sensor, a version-1 query is answered from the tick's ``world.replies.TickReplies`` (its
   sensing built for a block of robots at once, served as encoded bytes): ``step`` builds the
   replies of the robots whose query is due in it (each agent asks about once a period, on
   its own clock: due one gap of ticks after its last query, the gap between its last two),
   a query of any other robot builds its own;
   a sensor model that draws noise or dropout (in query order, from the run's generator) and
   a velocity request take the per-query path. Both give the same bytes for an exact sensor.
   A due robot's reply is also built for its next seq (its last one + 1: an agent counts its
   ticks), with that request's head (``protocol.splice.request_head``); a query that is
   that head and a valid t (``awaits``) is answered with it on one comparison, else as above.
4. Time comes in as arguments (``now``: the caller's monotonic seconds); no clock, no I/O here.
   The sensor model's generator is seeded from the run's seed.
5. Liveliness: a robot is ``waiting`` until its token is first seen, ``alive`` while it is
   present, ``gone`` after it vanishes (and alive again if it comes back). Only ``gone`` bodies
   count as not alive; a ``gone`` body never moves. With ``runtime.dead_body = "remove"`` a gone
   body is also left out of sensing and of ``WorldState``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from protocol.errors import ProtocolError
from protocol.keys import Keys
from protocol.messages import (
    MAX_OBSTACLES,
    MAX_SENSED,
    Command,
    SenseReply,
    SenseRequest,
    WorldInfo,
    WorldState,
)
from protocol.splice import awaits, read_command, read_request, request_head
from protocol.validate import MAX_INT
from world import physics
from world.batch import BatchSim
from world.replies import TickReplies, exchange_bytes, nearest_rows
from world.runners import check_runner
from world.scenario import Scenario
from world.sensed import sensor_rng
from world.sensing import SpatialIndex, relative_velocities, sense_one_rows
from world.sensor_model import SensorModel

WAITING, ALIVE, GONE = 0, 1, 2
#: Reasons the world adds to the decoders' (``protocol.validate.REASONS``); ``bad-query`` is
#: given by the service shell (``world.service``), the others by the core.
WORLD_REASONS = ("unknown-robot", "internal", "bad-query")


class Awaited(NamedTuple):
    """A reply built ahead for a robot's next query (rule 3): the robot, the seq, the head of
    the request it answers (``protocol.splice.request_head``), the reply, and the tick's set
    of robots served, to note it in."""

    robot: int
    seq: int
    head: bytes
    reply: bytes
    served: set[int]


class Answer(NamedTuple):
    """An answered sense query (``WorldCore.answer_sense``): the robot, its request as
    ``SenseRequest.encode`` gives it, the version of the exchange (a v2 request, a v2
    reply) and the encoded reply. A tuple: one is made for every query."""

    robot: int
    request: bytes
    version: int
    reply: bytes


def start_positions(scenario: Scenario, seed: int, n: int) -> NDArray[np.float64]:
    """The start positions of a run: exactly those of ``world.batch.BatchSim`` for that seed.

    Returns:
        Shape ``(n, 2)``, world frame, units.
    """
    return np.array(BatchSim(scenario, seed, n).positions, dtype=np.float64).reshape(n, 2)


class WorldCore:
    """Ground truth of one simulated swarm.

    Args:
        scenario: The validated scenario (its ``scenario.n`` is the number of robots).
        swarm: The swarm name.
        seed: Seed of the start positions and of the sensor model.

    Raises:
        ConfigError: a scenario key the world cannot apply (``world.runners``).
    """

    def __init__(self, scenario: Scenario, swarm: str, seed: int) -> None:
        check_runner(scenario, "world")
        self.scenario = scenario
        self.keys = Keys(swarm)
        self._sense_prefix, self._cmd_prefix = self.keys.head("sense"), self.keys.head("cmd")
        self.seed = seed
        self.n = scenario.n
        self.sr = float(scenario.swarm.sr)
        self.dt = float(scenario.scenario.dt)
        self.v_max = float(scenario.control.v_max)
        self.watchdog = float(scenario.runtime.watchdog)
        self.remove_dead = scenario.runtime.dead_body == "remove"
        geometry = scenario.geometry()
        self.obstacles = geometry.obstacles
        self.target = geometry.target
        self.sensor = SensorModel(**dataclasses.asdict(scenario.sensor))
        self._rng = sensor_rng(seed)  # the sensor stream, apart from the start positions
        self.lock = threading.RLock()
        self.pos = start_positions(scenario, seed, self.n)
        self.vel = np.zeros((self.n, 2))
        self.cmd_vel = np.zeros((self.n, 2))
        self.cmd_at = np.full(self.n, -math.inf)
        self.status = np.full(self.n, WAITING, dtype=np.int8)
        self.tick = int(scenario.runtime.start_tick)  # 0, or a snapshot's tick
        self._info = self._make_info().encode()
        self._replies: TickReplies | None = None  # this tick's (rule 3)
        #: Per robot served: the tick of its last query and the ticks between its last two
        #: (0 until it asked twice), to build its reply on the tick it is due (rule 3).
        self._asked: dict[int, tuple[int, int]] = {}
        self._seqs: dict[int, int] = {}  # per robot served: the seq of its last query
        self._awaited: dict[str, Awaited] = {}  # by sense key: this tick's (rule 3)
        self._index = self._make_index()  # (which clears the replies, on every rebuild)

    # ----------------------------------------------------------------------------- queries
    @property
    def t(self) -> float:
        """World time, s: ``tick * dt`` (a resumed world's ticks go on from its snapshot's)."""
        return self.tick * self.dt

    def present(self) -> NDArray[np.bool_]:
        """Shape ``(n,)``: bodies that exist for sensing and state."""
        if self.remove_dead:
            alive: NDArray[np.bool_] = self.status != GONE
            return alive
        return np.ones(self.n, dtype=bool)

    def _make_index(self) -> SpatialIndex:
        self._replies = None  # the index changes: so do the replies
        self._awaited = {}
        return SpatialIndex(self.pos.copy(), self.present())

    def _make_info(self) -> WorldInfo:
        target = None if self.target is None else (float(self.target[0]), float(self.target[1]))
        return WorldInfo(swarm=self.keys.swarm, scenario=self.scenario.to_toml(), sr=self.sr,
                         tick=self.dt, speed_limit=self.v_max, ids=tuple(range(self.n)),
                         obstacles=self.obstacles, target=target)

    def info_bytes(self) -> bytes:
        """The encoded ``WorldInfo`` (constant for the run)."""
        return self._info

    def state(self) -> WorldState:
        """The current ground truth (present bodies only)."""
        with self.lock:
            keep = self.present()
            return WorldState(t=self.t, tick=self.tick, ids=np.flatnonzero(keep),
                              pos=self.pos[keep].copy(), vel=self.vel[keep].copy(),
                              alive=(self.status != GONE)[keep])

    def census(self) -> dict[str, int]:
        """How many robots are waiting, alive and gone."""
        with self.lock:
            return {"waiting": int((self.status == WAITING).sum()),
                    "alive": int((self.status == ALIVE).sum()),
                    "gone": int((self.status == GONE).sum())}

    # ------------------------------------------------------------------------------- input
    def _known(self, robot_id: int) -> int:
        if robot_id >= self.n:
            raise ProtocolError("unknown-robot", f"robot {robot_id} is not in this world "
                                                 f"(ids 0..{self.n - 1})")
        return robot_id

    def handle_command(self, key: str, payload: bytes, now: float) -> None:
        """Takes a ``Command`` put on ``tfa/<swarm>/cmd/<id>`` as the robot's latest.

        A payload in the layout ``Command.encode`` writes is read by ``protocol.splice``
        (rule 2: the same values, for less work); any other is decoded.

        Raises:
            ProtocolError: bad-key, any decode reason, id-mismatch or unknown-robot.
        """
        read = read_command(payload)
        if read is not None and read[0] < self.n and key == f"{self._cmd_prefix}{read[0]}":
            i, vel = read[0], read[3:]
        else:
            key_id = self.keys.robot_id_of(key, "cmd")
            cmd = Command.decode(payload)
            if cmd.id != key_id:
                raise ProtocolError("id-mismatch", f"command for robot {cmd.id} on key {key}")
            i, vel = self._known(key_id), cmd.vel
        with self.lock:
            self.cmd_vel[i] = vel
            self.cmd_at[i] = now

    def _request(self, key: str, payload: bytes | None) -> tuple[SenseRequest, int]:
        key_id = self.keys.robot_id_of(key, "sense")
        req = SenseRequest.decode(payload if payload is not None else b"")
        if req.id != key_id:
            raise ProtocolError("id-mismatch", f"sense request of robot {req.id} on key {key}")
        return req, self._known(key_id)

    def handle_sense(self, key: str, payload: bytes | None) -> tuple[SenseRequest, SenseReply]:
        """Answers a sense query on ``tfa/<swarm>/sense/<id>`` (the per-query path).

        Raises:
            ProtocolError: bad-key, any decode reason, id-mismatch or unknown-robot.
        """
        req, i = self._request(key, payload)
        return req, self._sense(req, i)

    def answer_sense(self, key: str, payload: bytes | None) -> Answer:
        """``handle_sense`` with the reply encoded (rule 3).

        A version-1 request in the layout ``SenseRequest.encode`` writes is read by
        ``protocol.splice`` (rule 2: the same values, for less work); any other is decoded.

        Raises:
            ProtocolError: as ``handle_sense``.
        """
        awaited = self._awaited.get(key)  # one read: the tick swaps the whole table
        if awaited is not None and payload is not None and awaits(payload, awaited.head):
            awaited.served.add(awaited.robot)
            self._seqs[awaited.robot] = awaited.seq
            return Answer(awaited.robot, payload, 1, awaited.reply)
        read = None if payload is None or not self.sensor.ideal else read_request(payload)
        if read is not None and read[0] < self.n and key == f"{self._sense_prefix}{read[0]}":
            assert payload is not None  # read
            i, seq, request = read[0], read[1], payload
        else:
            req, i = self._request(key, payload)
            if req.velocities or not self.sensor.ideal:
                return Answer(i, req.encode(), req.version(), self._sense(req, i).encode())
            seq, request = req.seq, req.encode()
        with self.lock:  # a version-1 request of an exact sensor: the tick's replies
            reply = self._tick_replies().reply(i, seq)
        self._seqs[i] = seq
        return Answer(i, request, 1, reply)

    def _tick_replies(self) -> TickReplies:
        """This tick's replies (rule 3), made on first use; the caller holds the lock."""
        if self._replies is None:
            self._replies = TickReplies(self._index, self.t, self.sr, self.obstacles,
                                        self.target)
        return self._replies

    @staticmethod
    def exchange(answer: Answer) -> bytes:
        """The encoded ``SenseExchange`` of an answered query."""
        return exchange_bytes(answer.request, answer.reply, answer.version)

    def _sense(self, req: SenseRequest, i: int) -> SenseReply:
        with self.lock:
            index, t = self._index, self.t
            seen, nb, ob, tg = sense_one_rows(index, i, self.sr, self.obstacles, self.target)
            if not req.velocities:
                nb, ob, tg = self.sensor.apply(self._rng, nb, ob, tg)
                rel = own = None
            else:  # version 2: what the world measures of the bodies' velocities
                rel = relative_velocities(self.vel, i, seen)
                nb, ob, tg, rel, own = self.sensor.apply_moving(self._rng, nb, ob, tg, rel,
                                                                self.vel[i].copy())
        if rel is not None and len(nb) > MAX_SENSED:
            keep = nearest_rows(np.column_stack([nb, np.arange(len(nb))]), MAX_SENSED)
            rel = rel[keep[:, 2].astype(np.intp)]
        nb, ob = nearest_rows(nb, MAX_SENSED), nearest_rows(ob, MAX_OBSTACLES)
        target = None if tg is None else (float(tg[0]), float(tg[1]))
        return SenseReply(id=i, seq=req.seq, t=t, neighbours=nb, obstacles=ob, target=target,
                          velocity=None if own is None else (float(own[0]), float(own[1])),
                          neighbour_velocities=rel)

    def set_liveliness(self, key: str, present: bool) -> int:
        """Marks a robot alive (its token appeared) or gone (it vanished); returns its id.

        Raises:
            ProtocolError: bad-key or unknown-robot.
        """
        i = self._known(self.keys.robot_id_of(key, "alive"))
        with self.lock:
            self.status[i] = ALIVE if present else GONE
            if not present:
                self.cmd_vel[i] = 0.0
                self.cmd_at[i] = -math.inf
                self.vel[i] = 0.0
                self._index = self._make_index()
        return i

    # ----------------------------------------------------------------------------- physics
    def step(self, now: float) -> None:
        """One physics tick at monotonic time ``now``: move, then rebuild the index."""
        with self.lock:
            self.vel = physics.applied_velocity(self.cmd_vel, now - self.cmd_at,
                                                self.status != GONE, self.v_max, self.watchdog)
            self.pos = physics.advance(self.pos, self.vel, self.dt)
            self.tick += 1
            due = self._due(set() if self._replies is None else self._replies.served)
            self._index = self._make_index()
            if due:
                self._await(due)

    def _await(self, due: list[int]) -> None:
        """Builds the replies of the robots ``due`` in this tick, and for those whose last
        seq is known, the reply to their next one (rule 3); the caller holds the lock."""
        replies = self._tick_replies()  # due robots were served from it: an exact sensor
        replies.prepare(due)
        awaited = {}
        for i in due:
            seq = self._seqs.get(i, -1) + 1
            if 0 < seq <= MAX_INT:
                awaited[f"{self._sense_prefix}{i}"] = Awaited(
                    i, seq, request_head(i, seq), replies.encoded(i, seq), replies.served)
        self._awaited = awaited

    def _due(self, served: set[int]) -> list[int]:
        """The robots whose query is due in the tick just begun (rule 3), having noted those
        ``served`` in the tick before it: a robot asked twice is due one gap after its last
        query; a robot asked once, in each of the two ticks after it."""
        now, asked = self.tick, self._asked
        for i in tuple(served):  # a copy: an awaited reply notes its robot without the lock
            last = asked.get(i)
            asked[i] = (now - 1, 0 if last is None else now - 1 - last[0])
        due = [i for i, (last, gap) in asked.items()
               if (now - last == gap if gap else now - last <= 2)]
        for i in [i for i, (last, gap) in asked.items() if now - last > max(gap, 2)]:
            del asked[i]  # stopped asking (or slower than this): built on its own query
        return sorted(due)
