"""``protocol.splice``: the spliced request and command are ``encode()``'s bytes (hypothesis)."""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol import Command, ProtocolError, SenseRequest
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


def _outcome(read: object) -> object:
    try:
        return ("ok", read())  # type: ignore[operator]
    except ProtocolError as exc:
        return ("refused", exc.reason, str(exc))


@settings(max_examples=300)
@given(rid=ids, seq=seqs, t=floats, velocities=st.booleans(), data=st.data())
@example(rid=4, seq=5, t=1.0, velocities=False, data=None)
def test_reading_request_bytes_back_is_decoding_them(rid: int, seq: int, t: float,
                                                     velocities: bool, data: Any) -> None:
    reader = RequestBytes(rid, velocities)
    payload = reader(seq, t)
    if data is not None:  # a byte changed, some cut off or added, or a wider seq
        payload = data.draw(st.one_of(
            st.just(payload),
            st.builds(lambda k, b: payload[:k] + bytes([b]) + payload[k + 1:],
                      st.integers(0, len(payload) - 1), st.integers(0, 255)),
            st.builds(lambda k: payload[:k], st.integers(0, len(payload))),
            st.builds(lambda extra: payload + extra, st.binary(min_size=1, max_size=3)),
            st.just(payload.replace(b"\xa3seq" + msgpack.packb(seq), b"\xa3seq\xcf"
                                    + struct.pack(">Q", seq)) if 0 <= seq < 2**64 else payload)))

    def fast() -> SenseRequest:
        got = reader.read(payload)
        return got if got is not None else SenseRequest.decode(payload)

    assert _outcome(fast) == _outcome(lambda: SenseRequest.decode(payload))
    if payload == reader(seq, t) and 0 <= seq < 2**63 and abs(t) <= 1e12:
        assert reader.read(payload) is not None  # the agent's own bytes take the short way


@given(payload=st.binary(max_size=80), rid=st.integers(0, 300))
def test_reading_any_bytes_is_decoding_them(payload: bytes, rid: int) -> None:
    reader = RequestBytes(rid)

    def fast() -> SenseRequest:
        got = reader.read(payload)
        return got if got is not None else SenseRequest.decode(payload)

    assert _outcome(fast) == _outcome(lambda: SenseRequest.decode(payload))


@pytest.mark.parametrize("velocities", [False, True])
def test_every_first_byte_of_the_seq_reads_as_the_decoder_does(velocities: bool) -> None:
    reader = RequestBytes(7, velocities)
    good = reader(1, 2.5)
    at = good.index(b"\xa3seq") + 4  # seq 1 is one byte there
    for first in range(256):
        for body in (b"", b"\x01", b"\x00\x02", b"\x00\x00\x00\x03", b"\x00" * 7 + b"\x04"):
            payload = good[:at] + bytes([first]) + body + good[at + 1:]

            def fast(p: bytes = payload) -> SenseRequest:
                got = reader.read(p)
                return got if got is not None else SenseRequest.decode(p)

            assert _outcome(fast) == _outcome(lambda p=payload: SenseRequest.decode(p)), \
                (hex(first), body)
