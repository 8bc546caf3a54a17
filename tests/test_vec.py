"""``agents.vec``: the fast norm against ``np.hypot``, over the whole range the protocol allows."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.vec import norm, norm_xy

#: The protocol's coordinate bound (units).
BOUND = 1e6


@given(arrays(np.float64, (8, 2), elements=st.floats(-BOUND, BOUND, allow_nan=False)))
def test_norm_is_hypot_to_rounding_or_exactly_zero_when_tiny(v: np.ndarray) -> None:
    got = norm(v)
    want = np.hypot(v[:, 0], v[:, 1])
    tiny = want < 1.5e-154  # squares that would be subnormal
    assert np.all(got[tiny] <= want[tiny])
    assert np.all((got[tiny] == 0.0) | (want[tiny] >= 1.4e-154))
    assert np.allclose(got[~tiny], want[~tiny], rtol=4e-16, atol=0.0)
    assert np.array_equal(norm_xy(v[:, 0], v[:, 1]), got)


def test_norm_keeps_nan_and_inf() -> None:
    got = norm([[np.nan, 0.0], [np.inf, 1.0], [1e-160, 1e-160], [3.0, 4.0]])
    assert np.isnan(got[0]) and got[1] == np.inf and got[2] == 0.0 and got[3] == 5.0
