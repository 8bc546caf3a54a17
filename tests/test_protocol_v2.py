"""Protocol version 2: measured velocities in the sense exchange; version 1 keeps working."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import ProtocolError, SenseExchange, SenseReply, SenseRequest
from protocol.messages import decode_any
from world.sensor_model import SensorModel

_REPLY = SenseReply(id=3, seq=42, t=8.25, neighbours=np.array([[4.0, 0.0], [-1.5, 2.0]]),
                    obstacles=np.zeros((0, 2)), target=(96.0, -3.0))
_V2 = dataclasses.replace(_REPLY, velocity=(0.5, 0.0),
                          neighbour_velocities=np.array([[-0.5, 0.25], [0.0, -1.0]]))
vel = st.floats(-1e3, 1e3, allow_nan=False)


def _map(msg: SenseReply | SenseRequest, **change: object) -> bytes:
    data = msgpack.unpackb(msg.encode(), raw=False)
    data.update(change)
    return msgpack.packb({k: v for k, v in data.items() if v is not None}, use_bin_type=True)


@given(st.lists(st.tuples(vel, vel), max_size=20), st.tuples(vel, vel))
def test_a_v2_reply_round_trips_with_its_velocities(rows: list, own: tuple) -> None:
    rel = np.array(rows, dtype=np.float64).reshape(-1, 2)
    reply = SenseReply(id=1, seq=2, t=0.5, neighbours=np.ones((len(rel), 2)),
                       velocity=own, neighbour_velocities=rel)
    back = SenseReply.decode(reply.encode())
    assert back.version() == 2 and back.velocity == own
    assert back.neighbour_velocities is not None
    assert np.array_equal(back.neighbour_velocities, rel)
    assert back.encode() == reply.encode()


def test_messages_without_v2_fields_are_written_and_read_as_version_1() -> None:
    assert msgpack.unpackb(_REPLY.encode())["v"] == 1
    back = SenseReply.decode(_REPLY.encode())
    assert back.velocity is None and back.neighbour_velocities is None
    assert msgpack.unpackb(SenseRequest(id=1, seq=1, t=0.0).encode())["v"] == 1
    assert SenseRequest.decode(SenseRequest(id=1, seq=1, t=0.0, velocities=True).encode()
                               ).velocities
    ex = SenseExchange(request=SenseRequest(id=3, seq=42, t=0.0, velocities=True), reply=_V2)
    assert ex.version() == 2 and msgpack.unpackb(ex.encode())["v"] == 2
    v1 = SenseExchange(request=SenseRequest(id=3, seq=42, t=0.0), reply=_REPLY)
    assert v1.version() == 1 and msgpack.unpackb(v1.encode())["v"] == 1
    back_ex = decode_any(ex.encode())
    assert isinstance(back_ex, SenseExchange) and back_ex.reply.velocity == (0.5, 0.0)


@pytest.mark.parametrize(("case", "payload", "reason"), [
    ("v2 field in a v1 reply", _map(_V2, v=1), "unknown-field"),
    ("v2 field in a v1 request", _map(SenseRequest(id=1, seq=1, t=0.0, velocities=True), v=1),
     "unknown-field"),
    ("rows differ", _map(_V2, neighbour_velocities=np.zeros((3, 2)).tobytes()), "bad-field"),
    ("velocities not a bool", _map(SenseRequest(id=1, seq=1, t=0.0, velocities=True),
                                   velocities=1), "bad-field"),
    ("bool version", _map(_V2, v=True), "bad-version"),
    ("version 3", _map(_V2, v=3), "bad-version"),
    ("fast own velocity", _map(_V2, velocity=[2e3, 0.0]), "out-of-range"),
    ("nan relative velocity", _map(_V2, neighbour_velocities=np.array(
        [[np.nan, 0.0], [0.0, 0.0]]).tobytes()), "not-finite"),
])
def test_v2_rejections(case: str, payload: bytes, reason: str) -> None:
    kind = SenseRequest if b"sense_request" in payload else SenseReply
    with pytest.raises(ProtocolError) as err:
        kind.decode(payload)
    assert err.value.reason == reason, case


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 0.9), st.floats(-180.0, 180.0))
def test_the_sensor_model_keeps_velocity_rows_with_their_neighbours(
        seed: int, dropout: float, bias: float) -> None:
    model = SensorModel(noise_std=0.1, dropout=dropout, compass_bias_deg=bias)
    nb = np.arange(20.0).reshape(10, 2)
    rel = nb * 0.5                                   # a row's velocity is half its position
    plain = model.apply(np.random.default_rng(seed), nb, np.ones((2, 2)), np.array([1.0, 0.0]))
    got = model.apply_moving(np.random.default_rng(seed), nb, np.ones((2, 2)),
                             np.array([1.0, 0.0]), rel, np.array([1.0, 2.0]))
    assert np.array_equal(plain[0], got[0]) and np.array_equal(plain[1], got[1])
    assert got[3] is not None and got[4] is not None and len(got[3]) == len(got[0])
    a = np.radians(bias)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    assert np.allclose(np.hypot(*got[4]), np.hypot(1.0, 2.0))
    assert np.allclose(got[4], rot @ [1.0, 2.0])
