"""The paper's claims (issue section 7), checked on the batch simulator, sized for CI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.analysis import reproduction as rp
from world.batch import simulate
from world.ensemble import ensemble_runs, simulate_many
from world.scenario import load

SEEDS = list(range(100))


@pytest.mark.parametrize(("name", "n", "seeds", "duration"), [
    ("fig4", None, [0, 1, 2, 3], None),
    ("fig5", 4, [7, 8], None),
    ("fig6", None, [0, 5, 9], None),          # n = 10 > K0: the simulator's kNN path
    ("fig10b", None, [0, 1], 20.0),           # flocking with obstacles
])
def test_ensemble_equals_independent_runs_bit_for_bit(name: str, n: int | None,
                                                      seeds: list[int],
                                                      duration: float | None) -> None:
    sc = load(name)
    times, pos = ensemble_runs(sc, seeds, n, duration)
    for k, seed in enumerate(seeds):
        run = simulate(sc, seed, n=n, duration=duration)
        assert np.array_equal(run.times, times)
        assert np.array_equal(run.positions, pos[k])
    assert not simulate_many(sc, seeds, n=n, duration=duration).looped


def test_fig3_constant_reaches_band_and_proportional_is_tighter() -> None:
    runs = rp.fig3_runs()
    checks = rp.check_fig3(runs, float(load("fig3a").swarm.d_u))
    assert len(checks) == 4
    failed = [c.measured for c in checks if not c.passed]
    assert not failed, failed


def test_small_swarms_make_one_aggregation() -> None:
    checks = rp.check_small_swarms(SEEDS)
    assert [c.claim.split(" ")[0] for c in checks] == ["n=3", "n=4", "n=5"] * 2
    failed = [(c.claim, c.measured) for c in checks if not c.passed]
    assert not failed, failed


def test_fig6_aggregation_count_stays_within_n_over_3() -> None:
    counts = rp.fig6_counts(SEEDS)
    check = rp.check_fig6(SEEDS, counts)
    assert check.passed, check.measured
    assert len(counts) == len(SEEDS)


@pytest.mark.parametrize("name", rp.FLOCKING)
def test_flocking_reaches_target_without_penetration(name: str) -> None:
    check = rp.check_flocking(name, list(range(10)))  # the seeds of `tfa reproduce`
    assert check.passed, check.measured


def test_failing_claims_are_written_as_fail(tmp_path: Path) -> None:
    bad = rp.check_fig6([0, 1, 2], [1, 4, 0])  # 4 > floor(10/3), 0 < 1
    assert not bad.passed and "0: 1" in bad.measured and "4: 1" in bad.measured
    good = rp.check_fig6([0, 1], [1, 3])
    assert good.passed
    text = rp.write_checks(tmp_path, [bad, good], "tfa reproduce fig6").read_text()
    assert text.count("**FAIL**") == 1 and text.count("| PASS |") == 1
    assert "1/2 checks pass" in text


def test_cli_writes_pngs_and_checks(tmp_path: Path) -> None:
    out = tmp_path / "repro"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "reproduce", "fig4", "fig7",
                           "--out", str(out), "--seeds", "4", "--flock-seeds", "1"],
                          capture_output=True, text=True, timeout=200, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    for png in ("fig4.png", "fig7.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (out / "checks.md").read_text()
    assert text.count("| PASS |") == 4  # n = 3, 4, 5 with fig4 settings, and fig7
    assert f"tfa reproduce fig7 --out {out} --flock-seeds 1" in text


def test_cli_refuses_unknown_figure(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "reproduce", "fig8",
                           "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert done.returncode == 2
    assert "unknown figure 'fig8'" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("name", rp.SAFE_CHECKS)
def test_safe_variants_keep_bodies_apart_and_arrive(name: str) -> None:
    """Sized down: two seeds no default was tuned on (`tfa reproduce safe` runs ten)."""
    check = rp.check_safe(name, [3000, 3001])
    assert check.passed, check.measured
    assert "closest pair" in check.measured and check.figure == f"{name} (safe)"


@pytest.mark.parametrize("name", rp.SAFE_CHECKS)
def test_ensemble_equals_independent_runs_with_safety_on(name: str) -> None:
    """Safety (and flock20's settle) run in the ensemble's all-candidates law exactly as in
    the batch simulator's pair-then-nearby (or full-set) path."""
    from deploy.analysis.safe_variants import variant

    sc = variant(name, True)
    times, pos = ensemble_runs(sc, [4, 5], None, 15.0)
    for k, seed in enumerate((4, 5)):
        run = simulate(sc, seed, duration=15.0)
        assert np.array_equal(run.times, times) and np.array_equal(run.positions, pos[k])
