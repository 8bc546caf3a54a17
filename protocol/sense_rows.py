"""A sense reply decoded to Python lists, for a one-robot law that never touches numpy.

Rules:
1. ``decode_rows`` accepts exactly the payloads ``SenseReply.decode`` accepts and refuses the
   others with the same reason: the same header check, the same ``SenseReply.fields_of``, with
   ``protocol.validate.as_point_list`` for the point arrays (``as_points``' checks in the same
   order). ``tests/test_protocol_rows.py`` holds the two equal with hypothesis.
2. Its point arrays are lists of ``[x, y]`` floats equal to ``SenseReply``'s arrays'
   ``tolist()``. An agent decodes a reply of a few rows every tick; numpy's calls there cost
   more than the checks (about 0.2–0.4 ms of CPU a tick among 20 agent processes on 2 cores).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol import validate as v
from protocol.messages import MAX_ROBOTS, SenseReply


@dataclass(frozen=True)
class SenseRows:
    """``SenseReply`` with lists for arrays (its attributes, units and frames).

    Attributes:
        id: The robot the reply is for.
        seq: Echo of the request's ``seq``.
        t: World time of the sensing, s.
        neighbours: ``k`` rows ``[x, y]``, compass frame, units.
        obstacles: ``m`` rows ``[x, y]``, compass frame, units.
        target: Relative target, or None.
        velocity: Version 2: own measured velocity, units/s, or None.
        neighbour_velocities: Version 2: ``k`` rows ``[vx, vy]`` (v_j − v_i), or None.
    """

    id: int
    seq: int
    t: float
    neighbours: list[list[float]]
    obstacles: list[list[float]]
    target: tuple[float, float] | None = None
    velocity: tuple[float, float] | None = None
    neighbour_velocities: list[list[float]] | None = None


def decode_rows(payload: bytes | bytearray | memoryview) -> SenseRows:
    """``SenseReply.decode(payload)`` as lists (rule 1).

    Raises:
        ProtocolError: with the reason ``SenseReply.decode`` gives, for anything it refuses.
    """
    data = SenseReply.check_header(v.unpack(payload, SenseReply.MAX_BYTES, MAX_ROBOTS))
    return SenseRows(**SenseReply.fields_of(data, v.as_point_list))
