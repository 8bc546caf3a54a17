"""Every message of the protocol: a frozen dataclass whose encode and decode sit side by side.

Rules:
1. A message on the wire is one msgpack map with ``"type"`` (the tag below) and ``"v"``
   plus its own fields; unknown fields are rejected. Version 2 only adds the velocities of
   ``V2_FIELDS``; a message is written in the lowest version holding its fields, read in both.
2. Arrays of points are msgpack ``bin``: float64 little-endian, row-major, shape ``(k, 2)``.
3. Lengths in units (the scenario's; metres on hardware), velocities in units/s, times in s.
   Sensed points are in the receiving robot's compass frame: robot at origin, x east, y north.
4. ``decode`` never raises anything but ``ProtocolError`` (with a reason from
   ``protocol.validate.REASONS``), whatever bytes it is given.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

import msgpack
import numpy as np

from protocol import validate as v
from protocol.errors import ProtocolError
from protocol.keys import MAX_ROBOT_ID, check_robot_id, check_swarm

PROTOCOL_VERSION, LATEST_VERSION, VERSIONS = 1, 2, (1, 2)  # base (no v2 field), newest, read

#: Default cap on one encoded message (bytes). WorldState of large swarms may raise it.
MAX_MESSAGE_BYTES = 1 << 20
MAX_SENSED = 4096
MAX_OBSTACLES = 1024
MAX_ROBOTS = 1 << 20


def _empty_points() -> np.ndarray:
    arr = np.zeros((0, 2))
    arr.setflags(write=False)
    return arr


@functools.cache
def _v1_optional(optional: tuple[str, ...], v2_fields: tuple[str, ...]) -> tuple[str, ...]:
    """The optional fields a version-1 map may hold: none of the version-2 ones."""
    return tuple(f for f in optional if f not in v2_fields)


class Message:
    """Mixin: ``encode()`` to bytes and ``decode(bytes)`` with full validation."""

    TYPE: ClassVar[str]
    REQUIRED: ClassVar[tuple[str, ...]]
    OPTIONAL: ClassVar[tuple[str, ...]] = ()
    V2_FIELDS: ClassVar[tuple[str, ...]] = ()  # optional, version 2 only (refused in a v1 map)
    MAX_BYTES: ClassVar[int] = MAX_MESSAGE_BYTES

    def to_map(self) -> dict[str, Any]:
        raise NotImplementedError

    @classmethod
    def from_map(cls, data: dict[str, Any]) -> Self:
        raise NotImplementedError

    def version(self) -> int:  # the lowest version that holds this message's fields
        return self._version_of(self.to_map())

    def _version_of(self, body: dict[str, Any]) -> int:
        return LATEST_VERSION if not body.keys().isdisjoint(self.V2_FIELDS) else PROTOCOL_VERSION

    def to_wire(self) -> dict[str, Any]:  # type, v, then the fields (built once: arrays)
        return {"type": self.TYPE, "v": self._version_of(body := self.to_map()), **body}

    def encode(self) -> bytes:
        """Returns the msgpack bytes of this message."""
        return bytes(msgpack.packb(self.to_wire(), use_bin_type=True))

    @classmethod
    def check_header(cls, data: dict[str, Any]) -> dict[str, Any]:
        """Checks type, version and field names of a decoded map; returns it without header."""
        if not v.is_exactly(data.get("type"), cls.TYPE):
            raise ProtocolError("bad-type",
                                f"expected type {cls.TYPE!r}, got {v.shown(data.get('type'))}")
        version = v.as_version(data.get("v"), VERSIONS)
        body = dict(data)
        del body["type"], body["v"]  # both there: checked above
        optional = cls.OPTIONAL if version > 1 else _v1_optional(cls.OPTIONAL, cls.V2_FIELDS)
        v.check_fields(body, cls.REQUIRED, optional, cls.TYPE)
        return body

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview, max_bytes: int | None = None) -> Self:
        """Parses and validates ``payload``.

        Raises:
            ProtocolError: with a counted reason, for anything that is not a valid message.
        """
        data = v.unpack(payload, max_bytes or cls.MAX_BYTES, MAX_ROBOTS)
        return cls.from_map(cls.check_header(data))


def _id(value: Any) -> int:
    v.as_int(value, "id", 0, MAX_ROBOT_ID)
    return check_robot_id(value)


@dataclass(frozen=True)
class SenseRequest(Message):
    """An agent's query payload on ``tfa/<swarm>/sense/<id>``.

    Attributes:
        id: The asking robot; must equal the ``<id>`` of the key.
        seq: The agent's tick counter, strictly increasing per agent run.
        t: The agent's monotonic clock in seconds (informational, not comparable across hosts).
        velocities: Version 2: ask for the measured velocities in the reply.
    """

    TYPE: ClassVar[str] = "sense_request"
    REQUIRED: ClassVar[tuple[str, ...]] = ("id", "seq", "t")
    OPTIONAL: ClassVar[tuple[str, ...]] = ("velocities",)
    V2_FIELDS: ClassVar[tuple[str, ...]] = ("velocities",)
    id: int
    seq: int
    t: float
    velocities: bool = False

    def to_map(self) -> dict[str, Any]:
        return {"id": self.id, "seq": self.seq, "t": float(self.t),
                **({"velocities": True} if self.velocities else {})}

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        if not isinstance(wants := d.get("velocities", False), bool):
            raise ProtocolError("bad-field", f"velocities must be a boolean, not {wants!r}")
        return cls(id=_id(d["id"]), seq=v.as_int(d["seq"], "seq"),
                   t=v.as_float(d["t"], "t", v.MAX_ABS_TIME), velocities=wants)


@dataclass(frozen=True)
class SenseReply(Message):
    """What robot ``id`` senses, in its compass frame (robot at origin, x east, y north).

    Attributes:
        id: The robot the reply is for.
        seq: Echo of the request's ``seq``.
        t: World time in seconds when the sensing was taken.
        neighbours: Shape ``(k, 2)``, relative positions of the robots within SR (self excluded).
        obstacles: Shape ``(m, 2)``, the nearest point of each obstacle within SR.
        target: Relative position of the flocking target, or None when the scenario has none.
        velocity: Version 2: the robot's own measured velocity, units/s, or None.
        neighbour_velocities: Version 2: shape ``(k, 2)``, v_j − v_i per row of ``neighbours``.
    """

    TYPE: ClassVar[str] = "sense_reply"
    REQUIRED: ClassVar[tuple[str, ...]] = ("id", "seq", "t", "neighbours", "obstacles")
    OPTIONAL: ClassVar[tuple[str, ...]] = ("target", "velocity", "neighbour_velocities")
    V2_FIELDS: ClassVar[tuple[str, ...]] = ("velocity", "neighbour_velocities")
    id: int
    seq: int
    t: float
    neighbours: np.ndarray = field(default_factory=_empty_points)
    obstacles: np.ndarray = field(default_factory=_empty_points)
    target: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    neighbour_velocities: np.ndarray | None = None

    def to_map(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id, "seq": self.seq, "t": float(self.t),
            "neighbours": v.points_to_bin(self.neighbours),
            "obstacles": v.points_to_bin(self.obstacles),
        }
        pairs = {"target": self.target, "velocity": self.velocity}
        out.update({k: [float(x[0]), float(x[1])] for k, x in pairs.items() if x is not None})
        if self.neighbour_velocities is not None:
            out["neighbour_velocities"] = v.points_to_bin(self.neighbour_velocities)
        return out

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        return cls(**cls.fields_of(d, v.as_points))

    @staticmethod
    def fields_of(d: dict[str, Any], points: Any) -> dict[str, Any]:
        """The checked fields of a map past ``check_header``, point arrays decoded by
        ``points`` (``v.as_points``, or ``v.as_point_list`` for ``protocol.sense_rows``)."""
        target, own, rel = d.get("target"), d.get("velocity"), d.get("neighbour_velocities")
        neighbours = points(d["neighbours"], "neighbours", MAX_SENSED)
        rel_vel = None if rel is None else points(rel, "neighbour_velocities", MAX_SENSED,
                                                  limit=2 * v.MAX_ABS_SPEED)
        if rel_vel is not None and len(rel_vel) != len(neighbours):
            raise ProtocolError("bad-field", "neighbour_velocities and neighbours differ in rows")
        return dict(
            id=_id(d["id"]), seq=v.as_int(d["seq"], "seq"),
            t=v.as_float(d["t"], "t", v.MAX_ABS_TIME),
            neighbours=neighbours, obstacles=points(d["obstacles"], "obstacles", MAX_OBSTACLES),
            target=None if target is None else v.as_vec2(target, "target"),
            velocity=None if own is None else v.as_vec2(own, "velocity", v.MAX_ABS_SPEED),
            neighbour_velocities=rel_vel)


@dataclass(frozen=True)
class Command(Message):
    """A velocity command on ``tfa/<swarm>/cmd/<id>``.

    Attributes:
        id: The commanding robot; must equal the ``<id>`` of the key.
        seq: The ``seq`` of the sense reply this command answers (audit pairs them).
        t: The agent's monotonic clock in seconds.
        vel: ``(vx, vy)`` in units/s, compass frame. The world clamps it to its speed limit.
    """

    TYPE: ClassVar[str] = "command"
    REQUIRED: ClassVar[tuple[str, ...]] = ("id", "seq", "t", "vel")
    id: int
    seq: int
    t: float
    vel: tuple[float, float]

    def to_map(self) -> dict[str, Any]:
        return {"id": self.id, "seq": self.seq, "t": float(self.t),
                "vel": [float(self.vel[0]), float(self.vel[1])]}

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        return cls(id=_id(d["id"]), seq=v.as_int(d["seq"], "seq"),
                   t=v.as_float(d["t"], "t", v.MAX_ABS_TIME),
                   vel=v.as_vec2(d["vel"], "vel", v.MAX_ABS_SPEED))


@dataclass(frozen=True)
class WorldState(Message):
    """Ground truth of every body, on ``tfa/<swarm>/world/state`` (and in every recording).

    Attributes:
        t: World time in seconds since the world started.
        tick: Physics tick counter.
        ids: Shape ``(n,)``, robot ids (uint32 on the wire).
        pos: Shape ``(n, 2)``, positions in the world frame (x east, y north), units.
        vel: Shape ``(n, 2)``, applied velocities in units/s.
        alive: Shape ``(n,)``, False for a robot whose agent is gone (its body stays).
    """

    TYPE: ClassVar[str] = "world_state"
    REQUIRED: ClassVar[tuple[str, ...]] = ("t", "tick", "ids", "pos", "vel", "alive")
    MAX_BYTES: ClassVar[int] = 64 << 20
    t: float
    tick: int
    ids: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    alive: np.ndarray

    def to_map(self) -> dict[str, Any]:
        return {
            "t": float(self.t), "tick": int(self.tick),
            "ids": np.asarray(self.ids, dtype="<u4").tobytes(),
            "pos": v.points_to_bin(self.pos), "vel": v.points_to_bin(self.vel),
            "alive": np.asarray(self.alive, dtype="u1").tobytes(),
        }

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        ids = v.as_uint_array(d["ids"], "ids", "<u4", MAX_ROBOTS)
        pos = v.as_points(d["pos"], "pos", MAX_ROBOTS)
        vel = v.as_points(d["vel"], "vel", MAX_ROBOTS, limit=v.MAX_ABS_SPEED)
        alive = v.as_uint_array(d["alive"], "alive", "u1", MAX_ROBOTS).astype(bool)
        if not len(ids) == len(pos) == len(vel) == len(alive):
            raise ProtocolError("bad-field", "ids, pos, vel and alive differ in length")
        if len(np.unique(ids)) != len(ids):
            raise ProtocolError("bad-id", "ids are not unique")
        return cls(t=v.as_float(d["t"], "t", v.MAX_ABS_TIME), tick=v.as_int(d["tick"], "tick"),
                   ids=ids, pos=pos, vel=vel, alive=alive)


@dataclass(frozen=True)
class WorldInfo(Message):
    """Static facts of a world, the reply of ``tfa/<swarm>/world/info``.

    Attributes:
        swarm: The swarm name.
        scenario: The scenario as TOML text (agents read their control parameters from it).
        sr: Sensing range in units.
        tick: Physics tick in seconds.
        speed_limit: Largest applied speed in units/s.
        ids: Robot ids this world simulates (or bridges).
        obstacles: Shape ``(m, 3)``: ``(cx, cy, radius)`` discs in the world frame.
        target: World-frame target, or None.
    """

    TYPE: ClassVar[str] = "world_info"
    REQUIRED: ClassVar[tuple[str, ...]] = ("swarm", "scenario", "sr", "tick", "speed_limit",
                                           "ids", "obstacles")
    OPTIONAL: ClassVar[tuple[str, ...]] = ("target",)
    swarm: str
    scenario: str
    sr: float
    tick: float
    speed_limit: float
    ids: tuple[int, ...]
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    target: tuple[float, float] | None = None

    def to_map(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "swarm": self.swarm, "scenario": self.scenario, "sr": float(self.sr),
            "tick": float(self.tick), "speed_limit": float(self.speed_limit),
            "ids": [int(i) for i in self.ids],
            "obstacles": v.points_to_bin(self.obstacles, width=3),
        }
        if self.target is not None:
            out["target"] = [float(self.target[0]), float(self.target[1])]
        return out

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        ids = d["ids"]
        if type(ids) is not list or len(ids) > MAX_ROBOTS:
            raise ProtocolError("bad-field", "ids must be a list of at most 2**20 robot ids")
        target = d.get("target")
        return cls(
            swarm=check_swarm(d["swarm"]), scenario=v.as_str(d["scenario"], "scenario"),
            sr=v.as_float(d["sr"], "sr"), tick=v.as_float(d["tick"], "tick"),
            speed_limit=v.as_float(d["speed_limit"], "speed_limit", v.MAX_ABS_SPEED),
            ids=tuple(_id(i) for i in ids),
            obstacles=v.as_points(d["obstacles"], "obstacles", MAX_OBSTACLES, width=3),
            target=None if target is None else v.as_vec2(target, "target"),
        )


@dataclass(frozen=True)
class SenseExchange(Message):
    """One served sense query, published on ``tfa/<swarm>/world/served/<id>`` for recorders.

    Queries are invisible to subscribers, so the world re-publishes each one it answered, but
    only while a subscriber (a recorder) is matched.
    """

    TYPE: ClassVar[str] = "sense_exchange"
    REQUIRED: ClassVar[tuple[str, ...]] = ("request", "reply")
    request: SenseRequest
    reply: SenseReply

    def to_map(self) -> dict[str, Any]:
        return {"request": self.request.to_wire(), "reply": self.reply.to_wire()}

    def _version_of(self, body: dict[str, Any]) -> int:  # v2 when a nested message is
        return max(self.request.version(), self.reply.version())  # (each keeps its own "v")

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        for name in ("request", "reply"):
            if type(d[name]) is not dict:
                raise ProtocolError("bad-field", f"{name} must be a map")
        request = SenseRequest.from_map(SenseRequest.check_header(d["request"]))
        reply = SenseReply.from_map(SenseReply.check_header(d["reply"]))
        if request.id != reply.id or request.seq != reply.seq:
            raise ProtocolError("id-mismatch", "request and reply differ in id or seq")
        return cls(request=request, reply=reply)


@dataclass(frozen=True)
class LivelinessEvent(Message):
    """A liveliness token appearing (``put``) or vanishing (``delete``), as a recorder saw it."""

    TYPE: ClassVar[str] = "liveliness"
    REQUIRED: ClassVar[tuple[str, ...]] = ("key", "kind", "t")
    key: str
    kind: str
    t: float

    def to_map(self) -> dict[str, Any]:
        return {"key": self.key, "kind": self.kind, "t": float(self.t)}

    @classmethod
    def from_map(cls, d: dict[str, Any]) -> Self:
        kind = v.as_str(d["kind"], "kind", 8)
        if kind not in ("put", "delete"):
            raise ProtocolError("bad-field", f"kind must be 'put' or 'delete', got {kind!r}")
        return cls(key=v.as_str(d["key"], "key", 1024), kind=kind,
                   t=v.as_float(d["t"], "t", v.MAX_ABS_TIME))


#: Every message class by its wire tag, for recorders and generic tools.
MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (SenseRequest, SenseReply, Command, WorldState, WorldInfo, SenseExchange,
                LivelinessEvent)
}


def decode_any(payload: bytes | bytearray | memoryview) -> Message:
    """Decodes a message of any type by its ``"type"`` tag."""
    data = v.unpack(payload, WorldState.MAX_BYTES, MAX_ROBOTS)
    tag = data.get("type")
    kind = MESSAGE_TYPES.get(tag) if type(tag) is str else None
    if kind is None:
        raise ProtocolError("bad-type", f"unknown message type {v.shown(tag)}")
    return kind.from_map(kind.check_header(data))
