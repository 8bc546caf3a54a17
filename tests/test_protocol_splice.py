"""``protocol.splice``: the spliced request and command are ``encode()``'s bytes (hypothesis)."""

from __future__ import annotations

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from protocol import Command, SenseRequest
from protocol.keys import MAX_ROBOT_ID
from protocol.splice import CommandBytes, RequestBytes, Spliced

ids = st.integers(0, MAX_ROBOT_ID)
seqs = st.integers(-(2**63), 2**64 - 1)  # every int msgpack packs, each width and sign
floats = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)


@given(rid=ids, seq=seqs, t=floats, velocities=st.booleans())
@example(rid=0, seq=0, t=0.0, velocities=False)
@example(rid=MAX_ROBOT_ID, seq=127, t=-0.0, velocities=True)
@example(rid=5, seq=128, t=1e308, velocities=False)
@example(rid=5, seq=2**32, t=float("nan"), velocities=False)
@example(rid=5, seq=2**63, t=1.0, velocities=False)  # encodes; the protocol refuses it
def test_request_bytes_are_the_encoded_request(rid: int, seq: int, t: float,
                                              velocities: bool) -> None:
    spliced = RequestBytes(rid, velocities)(seq, t)
    assert spliced == SenseRequest(id=rid, seq=seq, t=t, velocities=velocities).encode()
    if 0 <= seq < 2**63 and abs(t) < 1e12:  # a message the protocol accepts reads back
        assert SenseRequest.decode(spliced) == SenseRequest(id=rid, seq=seq, t=t,
                                                            velocities=velocities)


@given(rid=ids, seq=seqs, t=floats, vx=floats, vy=floats)
@example(rid=0, seq=0, t=0.0, vx=-0.0, vy=0.0)
@example(rid=3, seq=-1, t=5e-324, vx=float("inf"), vy=-1.5)
def test_command_bytes_are_the_encoded_command(rid: int, seq: int, t: float, vx: float,
                                              vy: float) -> None:
    assert CommandBytes(rid)(seq, t, (vx, vy)) == Command(id=rid, seq=seq, t=t,
                                                          vel=(vx, vy)).encode()


def test_integer_velocities_are_sent_as_floats_like_encode() -> None:
    assert CommandBytes(2)(7, 1, (1, 0)) == Command(id=2, seq=7, t=1, vel=(1, 0)).encode()


def test_a_field_that_is_not_in_the_map_or_out_of_order_is_refused() -> None:
    probe = SenseRequest(id=1, seq=0, t=0.0)
    with pytest.raises(ValueError, match="not fields"):
        Spliced(probe, ("seq", "velocities"))
    with pytest.raises(ValueError, match="not fields"):
        Spliced(probe, ("t", "seq"))
