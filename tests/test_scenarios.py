"""The shipped scenarios: they load, match the paper's captions, and do what their figure shows."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from protocol.errors import ConfigError
from world.batch import simulate
from world.scenario import builtin_names, load, parse

FIGURES = ["fig3a", "fig3b", "fig3c", "fig3d", "fig4", "fig5", "fig6", "fig7", "fig9a", "fig9b",
           "fig10a", "fig10b"]
FLOCKING = [name for name in builtin_names() if load(name).scenario.mode == "flock"]


def test_every_figure_is_shipped_and_every_shipped_scenario_loads() -> None:
    names = builtin_names()
    assert set(FIGURES) <= set(names)
    for name in names:
        scen = load(name)
        assert scen.name == name
        again = parse(scen.to_toml(), f"{name} (round trip)")
        assert again.raw == scen.raw


@pytest.mark.parametrize(("name", "n", "sr", "d_u", "box"), [
    ("fig4", 3, 20.0, 10.0, (5.0, 5.0)), ("fig5", 5, 20.0, 5.0, (15.0, 15.0)),
    ("fig6", 10, 20.0, 3.0, (15.0, 15.0)), ("fig9a", 20, 20.0, 2.0, (5.0, 5.0)),
    ("fig9b", 20, 20.0, 2.0, (5.0, 5.0)), ("fig10a", 10, 20.0, 10.0, (5.0, 5.0)),
    ("fig10b", 10, 20.0, 10.0, (5.0, 5.0))])
def test_captions(name: str, n: int, sr: float, d_u: float, box: tuple[float, float]) -> None:
    scen = load(name)
    assert (scen.n, scen.swarm.sr, scen.swarm.d_u, tuple(scen.swarm.box_size)) == (n, sr, d_u, box)
    assert scen.swarm.start == "box"
    if name.startswith(("fig9", "fig10")):
        assert scen.obstacles and all(o.radius == 3.0 for o in scen.obstacles)  # size 6
        assert (len(scen.obstacles) == 1) == name.endswith("a")


@pytest.mark.parametrize(("name", "long_sides"), [("fig3a", 0), ("fig3b", 1), ("fig3c", 2),
                                                  ("fig3d", 3)])
def test_fig3_starts_with_k_long_sides_and_converges_to_d_u(name: str, long_sides: int) -> None:
    scen = load(name)
    pos = np.array(scen.swarm.positions)
    sides = [np.hypot(*(pos[i] - pos[j])) for i, j in combinations(range(3), 2)]
    assert scen.swarm.d_u == 10.0 and scen.n == 3
    assert sum(s > 2 * scen.swarm.d_u for s in sides) == long_sides
    run = simulate(scen, 0)
    # SR covers every side at every tick: the three always sense each other.
    for a, b in combinations(range(3), 2):
        assert np.hypot(*(run.positions[:, a] - run.positions[:, b]).T).max() < scen.swarm.sr
    final = run.positions[-1]
    sides = [np.hypot(*(final[i] - final[j])) for i, j in combinations(range(3), 2)]
    np.testing.assert_allclose(sides, 10.0, rtol=0.01)  # E_i, up to the constant-speed wobble


@pytest.mark.parametrize("name", ["fig4", "fig5"])
def test_small_swarms_aggregate_into_one(name: str) -> None:
    scen = load(name)
    for seed in (0, 1):
        final = simulate(scen, seed).positions[-1]
        d = np.hypot(*(final[:, None] - final[None]).transpose(2, 0, 1))
        nearest = np.sort(d, axis=1)[:, 1]
        np.testing.assert_allclose(nearest, scen.swarm.d_u, rtol=0.05)
        assert d.max() < 2.5 * scen.swarm.d_u  # one aggregation, not several


@pytest.mark.parametrize("name", FLOCKING)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flocking_reaches_the_target_without_touching_obstacles(name: str, seed: int) -> None:
    scen = load(name)
    run = simulate(scen, seed)
    geometry = scen.geometry()
    target, reach = geometry.target, geometry.reach_radius
    centroid = run.positions.mean(axis=1)
    gap = np.hypot(*(centroid - target).T)
    assert gap[-1] <= reach, f"centroid ends {gap[-1]:.1f} from the target"
    assert gap[0] > 3 * reach  # it started far away: the trip is real
    lead = np.hypot(*(run.positions[-1] - target).T).min()
    assert lead < scen.swarm.d_u  # the first robot in arrives at the target itself
    for cx, cy, radius in geometry.obstacles.tolist():
        dist = np.hypot(run.positions[..., 0] - cx, run.positions[..., 1] - cy)
        assert dist.min() > radius, f"a robot entered the disc at ({cx}, {cy})"
        # Nobody is left pinned against a disc: the settled swarm is clear of every margin.
        assert dist[-1].min() > radius + scen.control.margin


@pytest.mark.parametrize(("edit", "needle"), [
    (("v_max = 1.0", "v_max = 1.0\nspeed = 3"), "unknown key control.speed"),
    (("\nd_u = 2.0\n", "\n"), "missing required key swarm.d_u"),
    (("\nn = 20", "\nn = -4"), "scenario.n must be >= 1"),
    (("dt = 0.1 ", 'dt = "fast" '), "scenario.dt must be a number"),
])
def test_bad_files_are_refused_naming_file_and_key(tmp_path: Path, edit: tuple[str, str],
                                                   needle: str) -> None:
    shipped = Path(__file__).parent.parent / "world" / "scenario" / "shipped"
    text = (shipped / "fig9a.toml").read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as err:
        load(bad)
    assert str(bad) in str(err.value) and needle in str(err.value)
