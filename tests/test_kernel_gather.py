"""world.kernel.gather: a new list placed by rank is the list that insertion gives, entry for
entry (ties in scan order), with the same bounds and radius, on lattices full of ties,
coincident robots, crowds beyond the list's capacity and beyond the scratch space."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from world.kernel import grid
from world.kernel.gather import gather, gather_sorted


@given(st.lists(st.tuples(st.integers(-6, 6), st.integers(-6, 6)), min_size=1, max_size=120),
       st.integers(0, 119), st.sampled_from([0.0, 1.0, 2.5, 4.0, 30.0]),
       st.sampled_from([1, 4, 32]), st.sampled_from([1, 8, 32, 128]),
       st.sampled_from([0.5, 1.0, 1e-3]))
def test_ranks_give_the_list_insertion_gives(cells: list[tuple[int, int]], who: int,
                                             reach: float, cap: int, room: int,
                                             scale: float) -> None:
    pos = np.array(cells, dtype=np.float64) * scale
    i = who % len(pos)
    g = grid(np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), 3.0 * scale)
    sx, sy = pos[g.order, 0].copy(), pos[g.order, 1].copy()
    slot = int(np.flatnonzero(g.order == i)[0])
    xi, yi = float(pos[i, 0]), float(pos[i, 1])
    ti, tj = (xi - g.x0) * g.inv, (yi - g.y0) * g.inv
    args = (slot, xi, yi, ti, tj, reach * scale, g.start, g.order, sx, sy, g.nx, g.ny, g.h,
            g.inv, g.slack)
    out, dist = np.full(cap, -7, np.int32), np.full(cap, -7.0, np.float32)
    keys, ids = np.empty(max(room, cap)), np.empty(max(room, cap), np.int64)
    count, radius = gather(*args, out, dist, keys, ids)
    want_out, want_dist = np.full(cap, -7, np.int32), np.full(cap, -7.0, np.float32)
    want_count, want_radius = gather_sorted(*args, want_out, want_dist, np.empty(cap))
    assert (count, radius) == (want_count, want_radius)
    assert out[:count].tolist() == want_out[:count].tolist()
    assert dist[:count].tobytes() == want_dist[:count].tobytes()
    # and it is what it says: every other robot within reach, nearest first, up to cap
    d2 = ((pos - pos[i]) ** 2).sum(axis=1)
    within = [j for j in range(len(pos)) if j != i and d2[j] <= (reach * scale) ** 2]
    listed = out[:count].tolist()  # entries of g.order: robot indices here
    assert count == min(len(within), cap) and len(set(listed)) == count
    assert set(listed) <= set(within)
    assert all(d2[a] <= d2[b] for a, b in itertools.pairwise(listed))
    left = [j for j in within if j not in listed]
    assert not left or max(d2[listed]) <= min(d2[left])
    # the radius is below every robot left out (0 when one on the spot is)
    assert all(np.sqrt(d2[j]) > radius or d2[j] == 0.0 == radius for j in left)
