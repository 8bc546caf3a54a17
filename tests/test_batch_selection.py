"""world.batch / world.neighbour_search: the batch selection is the exact full-SR selection.

The scenarios here pin ``batch.kernel = "numpy"`` (the cached K-nearest lists under test); the
last test runs the same checks on the compiled path.

Every robot's (s1, s2) from ``BatchSim.decide_all`` must equal ``agents.neighbours.select_pair``
applied to that robot's full sensed set (``BatchSim.sense``), filtered to SA_d in flocking, and its
velocity must equal ``agents.controller.decide`` on that same reply.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.controller import Observation, decide
from agents.neighbours import select_pair
from world.batch import BatchSim
from world.scenario import parse


def scenario_text(positions: np.ndarray, *, mode: str = "aggregate", sr: float = 20.0,
                  d_u: float = 5.0, target: tuple[float, float] = (100.0, 30.0),
                  obstacles: tuple[tuple[float, float, float], ...] = (),
                  kernel: str = "numpy") -> str:
    pts = ", ".join(f"[{float(x)!r}, {float(y)!r}]" for x, y in positions)
    text = f"""
[scenario]
name = "t"
mode = "{mode}"
n = {len(positions)}
duration = 1.0
dt = 0.1
[swarm]
sr = {sr!r}
d_u = {d_u!r}
start = "positions"
box_size = [1.0, 1.0]
positions = [{pts}]
[target]
position = [{target[0]!r}, {target[1]!r}]
[batch]
kernel = "{kernel}"
"""
    for cx, cy, r in obstacles:
        text += f"[[obstacles]]\ncenter = [{cx!r}, {cy!r}]\nradius = {r!r}\n"
    return text


def make_sim(positions: np.ndarray, **kw: object) -> BatchSim:
    return BatchSim(parse(scenario_text(np.asarray(positions, float), **kw)), seed=0)


def reference(sim: BatchSim, i: int) -> tuple[int, int]:
    """(s1, s2) robot ids by the scalar rule on the full sensed set; -1 virtual/absent."""
    reply = sim.sense(i)
    nb = reply.neighbours
    rel = sim.positions - sim.positions[i]
    ids = np.flatnonzero(np.hypot(rel[:, 0], rel[:, 1]) <= sim.sr)
    ids = ids[ids != i]
    assert len(ids) == len(nb)
    np.testing.assert_array_equal(sim.positions[ids] - sim.positions[i] if len(ids) else nb, nb)
    if sim.params.mode == "flock":
        tdist = np.hypot(*reply.target)
        u = np.asarray(reply.target) / (tdist if tdist > 0 else 1.0)
        ahead = np.einsum("kd,d->k", nb, u) > 0.0 if len(nb) else np.zeros(0, bool)
        nb, ids = nb[ahead], ids[ahead]
        if len(nb) == 1:
            return -1, int(ids[0])
    pair = select_pair(nb)
    if pair is None:
        return -1, -1
    return int(ids[pair[0]]), int(ids[pair[1]])


def check_all(sim: BatchSim) -> None:
    dec = sim.decide_all()
    for i in range(sim.n):
        assert (int(dec.i1[i]), int(dec.i2[i])) == reference(sim, i), f"robot {i}"
        reply = sim.sense(i)
        obs = Observation(neighbours=reply.neighbours, obstacles=reply.obstacles,
                          target=None if reply.target is None else np.asarray(reply.target))
        np.testing.assert_allclose(dec.velocity[i], decide(obs, sim.params), rtol=1e-12,
                                   atol=1e-12)


@pytest.mark.parametrize("mode", ["aggregate", "flock"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("k0", [1, 8])
def test_random_swarms_match_full_sr_selection(mode: str, seed: int, k0: int) -> None:
    rng = np.random.default_rng(seed)
    # 300 robots in a 60 x 60 box with SR = 12: ~37 robots within SR each, so K = 8 is a cut.
    sim = make_sim(rng.uniform(0, 60, (300, 2)), mode=mode, sr=12.0, target=(30.0, 200.0),
                   obstacles=((20.0, 20.0, 3.0),))
    sim.k0 = k0
    check_all(sim)
    if k0 == 1:
        assert sim.last_stats.full > 0  # the cut bit: some robots needed their full SR set


def test_adversarial_s2_far_down_the_distance_order() -> None:
    # Robot 0 at the origin, s1 = robot 1 at (1, 0). Ten robots at distance 1.5 on the far side
    # (path 1.5 + ~2.5 = ~4) come before the winner, robot 12 at (1.9, 0.2) (path ~2.85).
    angles = np.linspace(2.3, 4.0, 10)
    far = np.c_[1.5 * np.cos(angles), 1.5 * np.sin(angles)]
    pts = np.vstack([[0.0, 0.0], [1.0, 0.0], far, [1.9, 0.2], [30.0, 30.0]])
    sim = make_sim(pts, sr=10.0, d_u=2.0)
    sim.k0 = 2
    dec = sim.decide_all()
    assert (dec.i1[0], dec.i2[0]) == (1, 12)
    assert sim.last_stats.full > 0  # K = 2 could not certify robot 0
    check_all(sim)


def test_adversarial_flock_s2_behind_many_robots() -> None:
    # Flocking east: many robots close behind (x < 0, not in SA_d) and the only ones ahead
    # farther out; with K = 4 the SA_d set is empty, which must not be taken as "none ahead".
    behind = np.c_[-np.linspace(0.5, 1.5, 12), np.linspace(-1, 1, 12)]
    pts = np.vstack([[0.0, 0.0], behind, [4.0, 0.5], [5.0, -1.0]])
    sim = make_sim(pts, mode="flock", sr=10.0, d_u=2.0, target=(100.0, 0.0))
    sim.k0 = 4
    dec = sim.decide_all()
    assert (dec.i1[0], dec.i2[0]) == (13, 14)
    check_all(sim)


def test_lone_robot_ahead_gets_the_virtual_s1() -> None:
    behind = np.c_[-np.linspace(0.5, 1.5, 10), np.linspace(-1, 1, 10)]
    pts = np.vstack([[0.0, 0.0], behind, [6.0, 0.0]])
    sim = make_sim(pts, mode="flock", sr=10.0, d_u=2.0, target=(100.0, 0.0))
    sim.k0 = 2
    dec = sim.decide_all()
    assert (dec.i1[0], dec.i2[0]) == (-1, 11)
    check_all(sim)


def test_sr_boundary_is_inclusive_and_exact_ties_take_lowest_index() -> None:
    # Robots exactly at SR (on the axes) are sensed; 1 and 2 tie for s1 (distance 3); 2, 3 and
    # 4 tie for s2 (paths 3 + 6 = 4 + 5 = 9, exact in floating point); the lowest index wins.
    pts = [[0.0, 0.0], [3.0, 0.0], [-3.0, 0.0], [0.0, 4.0], [0.0, -4.0], [10.0, 0.0],
           [0.0, -10.0], [10.000001, 5.0]]
    sim = make_sim(pts, sr=10.0, d_u=2.0)
    sim.k0 = 1
    assert len(sim.sense(0).neighbours) == 6
    dec = sim.decide_all()
    assert dec.i1[0] == 1 and dec.i2[0] == 2
    check_all(sim)


def test_coincident_robots_are_handled() -> None:
    pts = np.vstack([np.zeros((12, 2)), [[1.0, 0.0], [0.0, 1.0]]])
    sim = make_sim(pts, sr=5.0, d_u=2.0)
    sim.k0 = 2
    check_all(sim)


coords = st.floats(-30.0, 30.0, allow_nan=False, allow_infinity=False)
grid = st.integers(-8, 8).map(float)  # exact ties and exact SR distances


@settings(max_examples=60, deadline=None)
@given(pts=st.lists(st.tuples(st.one_of(coords, grid), st.one_of(coords, grid)),
                    min_size=1, max_size=40),
       mode=st.sampled_from(["aggregate", "flock"]), sr=st.sampled_from([4.0, 8.0, 25.0]),
       k0=st.integers(1, 8))
def test_property_batch_equals_scalar_selection(pts, mode, sr, k0) -> None:
    sim = make_sim(np.array(pts), mode=mode, sr=sr, d_u=2.0, target=(7.0, 3.0))
    sim.k0 = k0
    check_all(sim)


@pytest.mark.parametrize("mode", ["aggregate", "flock"])
def test_cached_lists_stay_exact_while_robots_move(mode: str) -> None:
    # The K-nearest lists are reused across ticks; every tick's selection must still be exact,
    # on ticks that rebuilt the lists and on ticks that did not.
    rng = np.random.default_rng(7)
    sim = make_sim(rng.uniform(0, 50, (250, 2)), mode=mode, sr=10.0, d_u=3.0,
                   target=(25.0, 300.0))
    # ~30 robots within SR (half in SA_d): some robots need their full set, most do not.
    sim.k0 = 16 if mode == "aggregate" else 32
    reused = 0
    for tick in range(24):
        if tick % 3 == 0:
            check_all(sim)
            reused += not sim.last_stats.rebuilt
        sim.step()
    assert reused >= 4
    sim.positions[::7] += rng.normal(0, 4.0, sim.positions[::7].shape)  # teleport some robots
    check_all(sim)


def test_result_does_not_depend_on_block_size(monkeypatch: pytest.MonkeyPatch) -> None:
    import world.neighbour_search as ns

    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 60, (300, 2))
    whole = make_sim(pts, mode="flock", sr=12.0, target=(30.0, 200.0))
    whole.k0 = 8
    ref = whole.decide_all()
    monkeypatch.setattr(ns, "BLOCK", 37)
    blocks = make_sim(pts, mode="flock", sr=12.0, target=(30.0, 200.0))
    blocks.k0 = 8
    got = blocks.decide_all()
    assert got.velocity.tobytes() == ref.velocity.tobytes()
    np.testing.assert_array_equal(got.i1, ref.i1)
    np.testing.assert_array_equal(got.i2, ref.i2)


def test_groups_beyond_the_cached_reach_are_seen_when_they_close_in() -> None:
    # Two pairs 24 apart (beyond SR + skin = 22.5 at build) drive toward each other. Alone, a
    # robot of a pair senses one robot and holds; once the pairs are within SR it senses three
    # and moves. They close in before any robot has moved a skin, so the cached lists (built
    # when the other pair was out of reach) must not be trusted to be complete.
    sim = make_sim(np.array([[0.0, 0.0], [1.0, 0.0], [24.0, 0.5], [25.0, 0.5]]), sr=20.0,
                   d_u=3.0)
    push = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    assert not sim.decide_all().velocity.any()  # nobody has two neighbours yet
    for _ in range(24):  # 2.4 units each: the pairs close by 4.8, less than 2 skins
        sim.step(push)
        check_all(sim)
    assert np.hypot(*(sim.positions[1] - sim.positions[2])) < 20.0
    assert sim.decide_all().velocity.any()  # now they sense each other
    assert not sim.last_stats.rebuilt


def test_fallback_chunks_do_not_change_the_result(monkeypatch: pytest.MonkeyPatch) -> None:
    import world.neighbour_search as ns

    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 40, (400, 2))
    ref_sim = make_sim(pts, sr=12.0)
    ref_sim.k0 = 2  # nearly everyone falls back to the full SR set
    ref = ref_sim.decide_all()
    assert ref_sim.last_stats.full > 300
    monkeypatch.setattr(ns, "CHUNK_CELLS", 64)  # a handful of robots per fallback query
    sim = make_sim(pts, sr=12.0)
    sim.k0 = 2
    got = sim.decide_all()
    assert got.velocity.tobytes() == ref.velocity.tobytes()
    np.testing.assert_array_equal(got.i2, ref.i2)
    check_all(sim)


@pytest.mark.parametrize("mode", ["aggregate", "flock"])
def test_the_compiled_path_is_exact_while_robots_move(mode: str) -> None:
    rng = np.random.default_rng(11)
    sim = make_sim(rng.uniform(0, 50, (250, 2)), mode=mode, sr=10.0, d_u=3.0,
                   target=(25.0, 300.0), obstacles=((20.0, 20.0, 3.0),), kernel="compiled")
    assert sim.kernel == "compiled"
    for tick in range(12):
        if tick % 3 == 0:
            check_all(sim)
        sim.step()
    sim.positions[40:45] = sim.positions[40]  # five robots on one spot
    check_all(sim)
