"""Field checks shared by every message decoder.

Rules:
1. Each check takes the raw decoded value and the field name, and returns the clean value or
   raises ``ProtocolError`` with a reason from ``REASONS`` and a detail naming the field.
2. No check mutates its input; arrays come back as read-only numpy copies.
3. Types are checked exactly, never with ``==`` or ``isinstance`` alone: an int field takes only
   ``int`` (not ``bool``, whose ``True == 1``, nor ``1.0``, nor an int subclass), a float field
   takes ``float`` or ``int`` (never ``bool``) and hands back a ``float``, a string ``str``. So
   what the protocol says about msgpack types holds for maps built in Python as well.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import msgpack
import numpy as np

from protocol.errors import ProtocolError

#: Every rejection reason a decoder can give; receivers count rejections by these.
REASONS = (
    "not-msgpack",
    "too-large",
    "not-a-map",
    "bad-type",
    "bad-version",
    "missing-field",
    "unknown-field",
    "bad-field",
    "not-finite",
    "out-of-range",
    "too-many",
    "bad-id",
    "bad-key",
    "bad-swarm",
    "id-mismatch",
)

#: Largest absolute coordinate (length units) or velocity component accepted on the wire.
MAX_ABS_COORD = 1e6
MAX_ABS_SPEED = 1e3
#: Largest |t| of a message's clock field, s.
MAX_ABS_TIME = 1e12
#: Largest integer field (seq, tick) accepted on the wire: msgpack's signed 64-bit range.
MAX_INT = 2**63 - 1


def shown(value: Any, width: int = 40) -> str:
    """A short ``repr`` for error details; safe for any value (an int of 5,000 digits has none)."""
    if type(value) is int and value.bit_length() > 64:
        return f"an integer of {value.bit_length()} bits"
    try:
        text = repr(value)
    except Exception:  # a hostile __repr__, or a repr Python refuses
        text = f"<{type(value).__name__}>"
    return text if len(text) <= width else text[:width - 3] + "..."


def unpack(payload: bytes | bytearray | memoryview, max_bytes: int,
           max_array: int) -> dict[str, Any]:
    """The msgpack map of ``payload``: the first check of every decoder, sizes capped.

    Args:
        payload: The bytes received.
        max_bytes: Largest message, and largest bin or str in it, bytes.
        max_array: Largest msgpack array in it (entries).
    """
    data = bytes(payload)
    if len(data) > max_bytes:
        raise ProtocolError("too-large", f"message of {len(data)} bytes exceeds {max_bytes}")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True,
                              max_bin_len=max_bytes, max_str_len=max_bytes,
                              max_array_len=max_array, max_map_len=64, max_ext_len=0)
    except Exception as exc:  # msgpack raises many types (ValueError, ExtraData, ...)
        raise ProtocolError("not-msgpack", f"{type(exc).__name__}: {exc}") from None
    if type(obj) is not dict:
        raise ProtocolError("not-a-map", f"top level is {type(obj).__name__}, not a map")
    return obj


def is_exactly(value: Any, expected: int | str) -> bool:
    """True when ``value`` has the very type and value of ``expected`` (``True`` is not ``1``)."""
    return type(value) is type(expected) and value == expected


def as_version(value: Any, known: tuple[int, ...]) -> int:
    """Checks a message's ``v``: exactly one of the integers ``known`` (``True``, ``1.0`` are not
    ``1``)."""
    if type(value) is not int or value not in known:  # so True and 1.0 are refused
        raise ProtocolError("bad-version", f"version {shown(value)}, this side speaks the "
                                           f"integers {known}")
    return int(value)


def as_int(value: Any, field: str, lo: int = 0, hi: int = MAX_INT) -> int:
    """Checks an integer field: exactly ``int``, within ``[lo, hi]``."""
    if type(value) is not int:
        raise ProtocolError("bad-field", f"{field} must be an integer, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise ProtocolError("out-of-range", f"{field}={shown(value)} outside [{lo}, {hi}]")
    return value


def as_float(value: Any, field: str, limit: float = MAX_ABS_COORD) -> float:
    """Checks a float field: exactly ``float`` or ``int``, finite, ``|value| <= limit``.

    Returns:
        The value as a ``float`` (an integer, however large, is range-checked before that).
    """
    if type(value) is int:
        if abs(value) > limit:
            raise ProtocolError("out-of-range", f"|{field}| is an integer beyond {limit:g}")
        return float(value)
    if type(value) is not float:
        raise ProtocolError("bad-field", f"{field} must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ProtocolError("not-finite", f"{field} is {value}")
    if abs(value) > limit:
        raise ProtocolError("out-of-range", f"|{field}|={abs(value):g} exceeds {limit:g}")
    return value


def as_str(value: Any, field: str, max_len: int = 1 << 20) -> str:
    """Checks a string field: exactly ``str``, at most ``max_len`` characters."""
    if type(value) is not str:
        raise ProtocolError("bad-field", f"{field} must be a string, got {type(value).__name__}")
    if len(value) > max_len:
        raise ProtocolError("too-large", f"{field} has {len(value)} characters, max {max_len}")
    return value


def as_vec2(value: Any, field: str, limit: float = MAX_ABS_COORD) -> tuple[float, float]:
    """Checks a list of 2 float fields; returns them as a tuple of ``float``."""
    if type(value) not in (list, tuple) or len(value) != 2:
        raise ProtocolError("bad-field", f"{field} must be a list of 2 numbers")
    return (as_float(value[0], f"{field}[0]", limit), as_float(value[1], f"{field}[1]", limit))


def _point_rows(value: Any, field: str, max_rows: int, width: int) -> int:
    """The rows of a float64 point array's bin: its type, length and row count checked."""
    if type(value) not in (bytes, bytearray):
        raise ProtocolError("bad-field",
                            f"{field} must be bin (float64 LE), got {type(value).__name__}")
    row = 8 * width
    if len(value) % row:
        raise ProtocolError("bad-field",
                            f"{field} has {len(value)} bytes, not a multiple of {row}")
    rows = len(value) // row
    if rows > max_rows:
        raise ProtocolError("too-many", f"{field} has {rows} rows, max {max_rows}")
    return rows


def as_points(value: Any, field: str, max_rows: int, width: int = 2,
              limit: float = MAX_ABS_COORD) -> np.ndarray:
    """Decodes a float64 little-endian row-major array of shape ``(k, width)`` from msgpack bin.

    Returns:
        A read-only array of shape ``(k, width)``, dtype float64.
    """
    rows = _point_rows(value, field, max_rows, width)
    arr = np.frombuffer(value, dtype="<f8").reshape(rows, width).astype(np.float64)
    if not np.isfinite(arr).all():
        raise ProtocolError("not-finite", f"{field} holds NaN or inf")
    if rows and np.abs(arr).max() > limit:
        raise ProtocolError("out-of-range", f"{field} has a value beyond ±{limit:g}")
    arr.setflags(write=False)
    return arr


def as_point_list(value: Any, field: str, max_rows: int, width: int = 2,
                  limit: float = MAX_ABS_COORD) -> list[list[float]]:
    """``as_points(...).tolist()`` without numpy: the same checks in the same order, the same
    reasons, the same floats (for a one-robot law's few rows, where numpy's calls cost more
    than the work; ``tests/test_protocol_rows.py`` holds the two equal).

    Returns:
        ``k`` lists of ``width`` floats.
    """
    rows = _point_rows(value, field, max_rows, width)
    flat = struct.unpack(f"<{rows * width}d", value)
    # One sum tells whether all are finite, unless finite values overflowed it.
    if not math.isfinite(sum(flat)) and not all(map(math.isfinite, flat)):
        raise ProtocolError("not-finite", f"{field} holds NaN or inf")
    if rows and max(max(flat), -min(flat)) > limit:
        raise ProtocolError("out-of-range", f"{field} has a value beyond ±{limit:g}")
    return [list(flat[i:i + width]) for i in range(0, rows * width, width)]


def as_uint_array(value: Any, field: str, dtype: str, max_rows: int) -> np.ndarray:
    """Decodes a little-endian unsigned integer array (``<u4`` or ``u1``) from msgpack bin."""
    if type(value) not in (bytes, bytearray):
        raise ProtocolError("bad-field",
                            f"{field} must be bin ({dtype}), got {type(value).__name__}")
    size = np.dtype(dtype).itemsize
    if len(value) % size:
        raise ProtocolError("bad-field",
                            f"{field} has {len(value)} bytes, not a multiple of {size}")
    if len(value) // size > max_rows:
        raise ProtocolError("too-many",
                            f"{field} has {len(value) // size} entries, max {max_rows}")
    arr = np.frombuffer(value, dtype=dtype).astype(np.int64)
    arr.setflags(write=False)
    return arr


def points_to_bin(points: np.ndarray, width: int = 2) -> bytes:
    """Encodes an array of shape ``(k, width)`` as float64 little-endian row-major bytes."""
    arr = np.ascontiguousarray(np.asarray(points, dtype="<f8").reshape(-1, width))
    return arr.tobytes()


def check_fields(data: dict[str, Any], required: tuple[str, ...], optional: tuple[str, ...],
                 what: str) -> None:
    """Raises if ``data`` misses a required key or holds a key that is neither."""
    for key in required:
        if key not in data:
            raise ProtocolError("missing-field", f"{what} lacks field {key!r}")
    extra = data.keys() - {*required, *optional}
    if extra:
        raise ProtocolError("unknown-field",
                            f"{what} has unknown field(s) {sorted(shown(k) for k in extra)}")
