"""deploy.bench.sim: the baseline is a faithful per-robot paper loop, and the report prints.

No speed is asserted here (speed targets live in the benchmark's printed figures).
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from deploy.bench import sim as bench_sim
from world.batch import BatchSim


def test_literal_baseline_commands_equal_the_batch_law() -> None:
    sim = BatchSim(bench_sim.bench_scenario(120, 20.0), seed=4)
    sim.step()
    vel = bench_sim.literal_step(sim.positions, bench_sim.SR, bench_sim.D_U,
                                 float(sim.scenario.control.v_max), bench_sim.DT)
    np.testing.assert_allclose(vel, sim.decide_all().velocity, rtol=1e-12, atol=1e-12)
    assert np.count_nonzero(np.hypot(*vel.T)) > 100  # the robots really move


def test_bench_scenario_has_the_stated_density() -> None:
    sim = BatchSim(bench_sim.bench_scenario(4000, 20.0), seed=0)
    inner = np.flatnonzero(np.all(np.abs(sim.positions) < 0.3 * np.ptp(sim.positions), axis=1))
    counts = [len(sim.sense(int(i)).neighbours) for i in inner[:300]]
    assert 16 < np.mean(counts) < 24


def test_report_prints_every_size_and_the_breakdown(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser()
    bench_sim.add_arguments(parser)
    args = parser.parse_args(["--sizes", "60", "200", "--steps", "2", "--repeat", "1",
                              "--baseline-n", "30"])
    assert bench_sim.run(args) == 0
    out = capsys.readouterr().out
    assert "baseline: literal per-robot Python" in out
    rows = [line.split() for line in out.splitlines() if line.strip().startswith(("60", "200"))]
    assert [(r[0], r[1]) for r in rows] == [("60", "numpy"), ("60", "compiled"),
                                            ("200", "numpy"), ("200", "compiled")]
    assert all(float(r[3].replace(",", "")) > 0 for r in rows)
    assert "index" in out and "fallback" in out and "grid" in out
    assert "numpy: cost per tick grew" in out and "compiled: cost per tick grew" in out
    assert "compiled over numpy, same run" in out and "first ticks" in out


def test_warm_ticks_are_untimed_and_leave_the_first_list_build_out(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Without ``--warm`` the first timed tick gives every robot its first list (full = 100%
    of one of the two ticks at least); after warm ticks most robots keep theirs."""
    parser = argparse.ArgumentParser()
    bench_sim.add_arguments(parser)
    full = {}
    for warm in ("0", "3"):
        args = parser.parse_args(["--sizes", "400", "--steps", "2", "--repeat", "1",
                                  "--baseline-n", "30", "--paths", "compiled", "--warm", warm])
        assert bench_sim.run(args) == 0
        out = capsys.readouterr().out
        assert ("timed after 3 untimed ticks" in out) == (warm == "3")
        row = next(line.split() for line in out.splitlines() if line.strip().startswith("400"))
        full[warm] = float(row[9].rstrip("%"))
    assert full["0"] >= 50.0 > full["3"]


def test_negative_warm_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    from deploy.cli import main

    assert main(["bench", "sim", "--warm", "-1", "--sizes", "10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tfa bench: error: --warm must be >= 0, got -1"]
