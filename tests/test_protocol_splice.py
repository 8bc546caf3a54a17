"""``protocol.splice``: the spliced request and command are ``encode()``'s bytes (hypothesis)."""

from __future__ import annotations

import struct
from typing import Any

import msgpack
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from protocol import Command, SenseRequest
from protocol.errors import ProtocolError
from protocol.keys import MAX_ROBOT_ID
from protocol.splice import (
    CommandBytes,
    RequestBytes,
    Spliced,
    awaits,
    read_command,
    read_request,
    request_head,
)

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


# --- reading back (rule 3) ---------------------------------------------------------------

seq_ok = st.integers(0, 2**63 - 1)
times = st.floats(-1e12, 1e12, allow_subnormal=True)
speeds = st.floats(-1e3, 1e3, allow_subnormal=True)


def _decoded(kind: type[SenseRequest] | type[Command], payload: bytes) -> Any:
    try:
        return kind.decode(payload)
    except ProtocolError:
        return None


@given(rid=ids, seq=seq_ok, t=times)
@example(rid=MAX_ROBOT_ID, seq=2**63 - 1, t=-1e12)
@example(rid=0, seq=0, t=-0.0)
def test_a_request_reads_back_to_its_values(rid: int, seq: int, t: float) -> None:
    got = read_request(SenseRequest(id=rid, seq=seq, t=t).encode())
    assert got is not None and got[:2] == (rid, seq) and struct.pack(">d", got[2]) == \
        struct.pack(">d", t)


@given(rid=ids, seq=seq_ok, t=times, vx=speeds, vy=speeds)
@example(rid=0, seq=127, t=0.0, vx=-1e3, vy=1e3)
def test_a_command_reads_back_to_its_values(rid: int, seq: int, t: float, vx: float,
                                            vy: float) -> None:
    assert read_command(Command(id=rid, seq=seq, t=t, vel=(vx, vy)).encode()) == \
        (rid, seq, t, vx, vy)


@pytest.mark.parametrize("payload", [
    SenseRequest(id=1, seq=2**63, t=0.0).encode(),            # seq beyond the protocol's
    SenseRequest(id=1, seq=-1, t=0.0).encode(),               # negative seq
    SenseRequest(id=1, seq=1, t=1e12 * 1.0000001).encode(),   # t beyond MAX_ABS_TIME
    SenseRequest(id=1, seq=1, t=float("nan")).encode(),
    SenseRequest(id=1, seq=1, t=float("-inf")).encode(),
    SenseRequest(id=1, seq=1, t=0.0, velocities=True).encode(),  # version 2: not this layout
    SenseRequest(id=1, seq=1, t=0.0).encode()[:-1],
    SenseRequest(id=1, seq=1, t=0.0).encode() + b"\x00",
    msgpack.packb({"type": "sense_request", "v": 1, "id": 1, "seq": 1, "t": 1}),  # int t
    msgpack.packb({"type": "sense_request", "v": 1, "id": 1, "t": 0.0, "seq": 1}),  # order
    b"\x85\xa4type\xadsense_request\xa1v\x01\xa2id\x01\xa3seq\xcd\x00\x05\xa1t" +
    struct.pack(">Bd", 0xCB, 0.0),                            # seq 5 not in its shortest form
    b"",
])
def test_a_request_outside_the_layout_or_the_ranges_is_left_to_decode(payload: bytes) -> None:
    assert read_request(payload) is None


@pytest.mark.parametrize(("seq", "t", "vel"), [
    (1, 0.0, (1e3 * 1.0000001, 0.0)), (1, 0.0, (0.0, float("nan"))), (1, 0.0, (float("inf"), 0.0)),
    (1, -1e12 * 1.0000001, (0.0, 0.0)), (1, float("nan"), (0.0, 0.0)), (2**63, 0.0, (0.0, 0.0))])
def test_a_command_beyond_the_ranges_is_left_to_decode(seq: int, t: float,
                                                        vel: tuple[float, float]) -> None:
    payload = Command(id=1, seq=seq, t=t, vel=vel).encode()
    assert read_command(payload) is None and _decoded(Command, payload) is None


def _mutations() -> st.SearchStrategy[tuple[bytes, int, int, int]]:
    """A valid request or command (as its bytes) with one byte set, inserted or dropped, or
    cut: (payload, where, what, how)."""
    msg = st.one_of(
        st.builds(lambda i, s, t: SenseRequest(id=i, seq=s, t=t).encode(), ids, seq_ok, times),
        st.builds(lambda i, s, t, x, y: Command(id=i, seq=s, t=t, vel=(x, y)).encode(),
                  ids, seq_ok, times, speeds, speeds))
    return st.tuples(msg, st.integers(0, 80), st.integers(0, 255), st.integers(0, 3))


def _mutate(payload: bytes, where: int, what: int, how: int) -> bytes:
    at = where % (len(payload) + 1)
    if how == 0 and at < len(payload):
        return payload[:at] + bytes([what]) + payload[at + 1:]
    if how == 1:
        return payload[:at] + bytes([what]) + payload[at:]
    if how == 2:
        return payload[:at] + payload[at + 1:]
    return payload[:at]


@given(case=_mutations())
def test_whatever_is_read_decode_accepts_with_the_same_values_and_bytes(
        case: tuple[bytes, int, int, int]) -> None:
    payload = _mutate(*case)
    request, command = read_request(payload), read_command(payload)
    assert request is None or command is None
    if request is not None:
        msg = _decoded(SenseRequest, payload)
        assert msg is not None and (msg.id, msg.seq, msg.t, msg.velocities) == \
            (*request, False)
        assert msg.encode() == payload
    if command is not None:
        cmd = _decoded(Command, payload)
        assert cmd is not None and (cmd.id, cmd.seq, cmd.t, *cmd.vel) == command
        assert cmd.encode() == payload


@pytest.mark.parametrize("payload", [
    SenseRequest(id=300, seq=70000, t=-2.5).encode(),
    Command(id=70000, seq=2**33, t=1.5, vel=(0.25, -1e3)).encode()])
def test_every_byte_set_or_cut_reads_only_what_decode_accepts(payload: bytes) -> None:
    """Each byte of a request and a command set to each tag class of msgpack, and the
    payload cut at each length: a value read is decode's, and the payload its encode()."""
    kind = SenseRequest if payload.startswith(b"\x85") else Command
    read = read_request if kind is SenseRequest else read_command
    variants = [payload[:at] for at in range(len(payload))]
    variants += [payload[:at] + bytes([what]) + payload[at + 1:] for at in range(len(payload))
                 for what in (0x00, 0x01, 0x7F, 0x80, 0x85, 0x86, 0x91, 0x92, 0x93, 0xA1,
                              0xC0, 0xC2, 0xCA, 0xCB, 0xCC, 0xCD, 0xCE, 0xCF, 0xD0, 0xFF)]
    read_some = 0
    for variant in variants:
        got = read(variant)
        if got is None:
            continue
        read_some += 1
        msg = _decoded(kind, variant)
        assert msg is not None and msg.encode() == variant
        values = (msg.id, msg.seq, msg.t) if kind is SenseRequest else (msg.id, msg.seq, msg.t,
                                                                         *msg.vel)
        assert values == got
    assert read_some > 0  # some set bytes are still valid (a value's own bytes)


@given(rid=ids, seq=seq_ok, t=floats, other=seq_ok)
@example(rid=0, seq=127, t=1e12, other=128)
@example(rid=0, seq=128, t=float("nan"), other=128)
def test_an_awaited_request_is_its_head_and_an_accepted_time(rid: int, seq: int, t: float,
                                                             other: int) -> None:
    """Rule 4: a request awaits its head, with any t the protocol takes and no other."""
    head = request_head(rid, seq)
    payload = SenseRequest(id=rid, seq=seq, t=t).encode()
    assert payload.startswith(head) and len(payload) == len(head) + 8
    assert awaits(payload, head) == (_decoded(SenseRequest, payload) is not None)
    assert awaits(payload, request_head(rid, other)) == (other == seq and awaits(payload, head))
    assert not awaits(payload[:-1], head) and not awaits(payload + b"\x00", head)
    assert not awaits(SenseRequest(id=rid, seq=seq, t=0.0, velocities=True).encode(), head)
