"""Small vector helpers of the pure core.

Rules:
1. Pure numpy, broadcasting over leading axes; no clock, no RNG, no I/O.
2. ``norm`` is sqrt(x² + y²), not ``np.hypot``: about 6× faster on large batches, and exact
   enough here because every coordinate is bounded (the protocol caps |x| at 1e6, so x² cannot
   overflow or lose the smaller component). At the other end, a squared length below the
   smallest normal float (2.2e-308) is subnormal and has lost precision (a length of 2.6e-159
   came out 6e-8 too long, found by hypothesis), so it is read as 0: lengths under ~1.5e-154
   units are exactly 0, far below any sensor.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Squared lengths below this (the smallest normal float64) are subnormal: read as 0.
_TINY = np.finfo(np.float64).tiny


def norm(v: ArrayLike) -> NDArray[np.float64]:
    """Euclidean length of 2-D vectors.

    Args:
        v: Shape ``(..., 2)``.

    Returns:
        Shape ``(...)``.

    Examples:
        >>> norm([[3.0, 4.0], [0.0, 0.0]])
        array([5., 0.])
    """
    a = np.asarray(v, dtype=np.float64)
    return norm_xy(a[..., 0], a[..., 1])


def unit(v: ArrayLike) -> NDArray[np.float64]:
    """Unit vectors along 2-D vectors, (0, 0) for a zero vector.

    Args:
        v: Shape ``(..., 2)``.

    Returns:
        Shape ``(..., 2)``, unitless.

    Examples:
        >>> unit([[3.0, 4.0], [0.0, 0.0]])
        array([[0.6, 0.8],
               [0. , 0. ]])
    """
    a = np.asarray(v, dtype=np.float64)
    length = norm(a)
    out: NDArray[np.float64] = a / np.where(length > 0, length, 1.0)[..., None]
    return out


def norm_xy(x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Euclidean length from separate components, shape of the broadcast of ``x`` and ``y``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    sq = x * x + y * y
    out: NDArray[np.float64] = np.sqrt(sq)
    small = sq < _TINY  # NaN is not small: it stays NaN
    if small.any():  # rare, so the common case costs one compare, not a full np.where copy
        out = np.where(small, 0.0, out)[()]  # [()]: a 0-d result stays a scalar
    return out
