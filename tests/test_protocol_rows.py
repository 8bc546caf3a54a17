"""``protocol.sense_rows.decode_rows`` against ``SenseReply.decode``: the same verdict on every
payload (the same reason when refused) and the same floats, bit for bit, when accepted."""

from __future__ import annotations

import math
import struct
from typing import Any

import msgpack
import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from protocol import ProtocolError, SenseReply
from protocol.sense_rows import SenseRows, decode_rows
from protocol.validate import MAX_ABS_COORD, as_point_list, as_points
from tests.test_protocol import EXAMPLES, REJECTS

#: Floats around every edge the checks have: NaN, ±inf, ±0, the coordinate limit and past it.
edgy = st.floats(width=64) | st.sampled_from(
    [math.nan, math.inf, -math.inf, -0.0, 0.0, MAX_ABS_COORD, -MAX_ABS_COORD,
     math.nextafter(MAX_ABS_COORD, math.inf), 2 * MAX_ABS_COORD, 1e308, -1e308, 5e-324])
#: A point array's bin: packed floats (whole rows or not), or any bytes.
point_bin = (st.lists(edgy, max_size=13).map(lambda xs: struct.pack(f"<{len(xs)}d", *xs))
             | st.binary(max_size=50))
#: A field's value: mostly what the protocol expects, sometimes anything msgpack holds.
anything = (st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | edgy
            | st.text(max_size=4) | st.lists(edgy, max_size=3))


def _verdict(decode: Any, payload: bytes) -> tuple[str, Any]:
    try:
        return "ok", decode(payload)
    except ProtocolError as exc:
        return exc.reason, None


def _bits(rows: list[list[float]] | np.ndarray | None) -> bytes | None:
    return None if rows is None else np.asarray(rows, dtype="<f8").reshape(-1).tobytes()


def _same(payload: bytes) -> None:
    (want, reply), (got, rows) = _verdict(SenseReply.decode, payload), \
        _verdict(decode_rows, payload)
    assert got == want
    if reply is None:
        return
    assert isinstance(rows, SenseRows)
    assert (rows.id, rows.seq, rows.t, rows.target, rows.velocity) == \
        (reply.id, reply.seq, reply.t, reply.target, reply.velocity)
    for name in ("neighbours", "obstacles", "neighbour_velocities"):
        mine, theirs = getattr(rows, name), getattr(reply, name)
        assert _bits(mine) == _bits(theirs), name
        if theirs is not None:
            assert mine == theirs.tolist()
            assert all(type(x) is float for row in mine for x in row)


@given(fields=st.fixed_dictionaries(
    {"neighbours": point_bin, "obstacles": point_bin},
    optional={"target": st.tuples(edgy, edgy).map(list) | anything,
              "velocity": st.tuples(edgy, edgy).map(list) | anything,
              "neighbour_velocities": point_bin | anything,
              "seq": st.integers(0, 2**63 - 1) | anything, "t": edgy | anything}),
       v=st.sampled_from([1, 2]), drop=st.sampled_from([None, "id", "seq", "neighbours"]))
@example(fields={"neighbours": b"", "obstacles": b""}, v=1, drop=None)
def test_rows_and_reply_agree_on_every_map(fields: dict[str, Any], v: int,
                                           drop: str | None) -> None:
    body = {"type": "sense_reply", "v": v, "id": 3, "seq": 1, "t": 0.5, **fields}
    if drop is not None:
        body.pop(drop)
    _same(msgpack.packb(body, use_bin_type=True))


@given(st.binary(max_size=120))
def test_rows_and_reply_agree_on_any_bytes(payload: bytes) -> None:
    _same(payload)


def test_rows_and_reply_agree_on_the_examples_and_every_documented_reject() -> None:
    for name in ("sense_reply", "sense_reply_v2"):
        _same(EXAMPLES[name].encode())
    rejects = [payload for _, kind, payload, _ in REJECTS if kind is SenseReply]
    assert len(rejects) >= 6
    for payload in rejects:
        _same(payload)


@given(value=st.lists(edgy, max_size=9).map(lambda xs: struct.pack(f"<{len(xs)}d", *xs)),
       width=st.sampled_from([2, 3]), limit=st.sampled_from([MAX_ABS_COORD, 2e3]))
@example(value=struct.pack("<2d", MAX_ABS_COORD, -MAX_ABS_COORD), width=2, limit=MAX_ABS_COORD)
@example(value=struct.pack("<2d", 1e308, 1e308), width=2, limit=MAX_ABS_COORD)  # sum overflows
@example(value=struct.pack("<2d", -0.0, math.inf), width=2, limit=MAX_ABS_COORD)
def test_point_list_is_as_points_tolist(value: bytes, width: int, limit: float) -> None:
    (want, arr), (got, rows) = (_verdict(lambda b: as_points(b, "p", 4, width, limit), value),
                                _verdict(lambda b: as_point_list(b, "p", 4, width, limit), value))
    assert got == want
    if arr is not None:
        assert rows == arr.tolist() and _bits(rows) == _bits(arr)
