"""Small vector helpers of the pure core.

Rules:
1. Pure numpy, broadcasting over leading axes; no clock, no RNG, no I/O.
2. ``norm`` is sqrt(x² + y²), not ``np.hypot``: about 6× faster on large batches, and exact
   enough here because every coordinate is bounded (the protocol caps |x| at 1e6, so x² cannot
   overflow or lose the smaller component). At the other end, components below ~1e-154 units
   square to zero, so lengths under ~1e-150 units read as 0: far below any sensor.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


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
    x = a[..., 0]
    y = a[..., 1]
    return np.sqrt(x * x + y * y)


def norm_xy(x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Euclidean length from separate components, shape of the broadcast of ``x`` and ``y``."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    return np.sqrt(x * x + y * y)
