"""``tfa report`` on recordings written here with McapRecorder; metrics derived by hand."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.analysis.report import load_recording, summarise
from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder
from protocol import Keys
from protocol.messages import Command, WorldState
from world.scenario import parse

H = math.sqrt(3.0) / 2.0
SCENARIO = """
[scenario]
name = "hand"
mode = "flock"
n = 3
duration = 10.0
dt = 0.5
seed = 7

[swarm]
sr = 30.0
d_u = 10.0
box_size = [5.0, 5.0]

[control]
margin = 2.0

[target]
position = [40.0, 0.0]
reach_radius = 5.0

[[obstacles]]
center = [20.0, 30.0]
radius = 3.0
"""
TRIANGLE = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 10.0 * H]])


def write_run(path: Path, frames: list[tuple[float, np.ndarray, np.ndarray]],
              scenario: str | None = SCENARIO, seed: int = 7) -> Path:
    """Writes (t, ids, positions) frames as world_state messages, plus the scenario metadata."""
    key = Keys("test").state
    with McapRecorder(path) as rec:
        if scenario is not None:
            rec.scenario(scenario, "hand", seed)
        rec.run_info("spawn", "test")
        for k, (t, ids, pos) in enumerate(frames):
            state = WorldState(t=t, tick=k, ids=np.asarray(ids, dtype=np.uint32), pos=pos,
                               vel=np.zeros_like(pos), alive=np.ones(len(ids), bool))
            rec.write(key, "world_state", state.encode(), int(t * 1e9))
    return path


def translating_run() -> list[tuple[float, np.ndarray, np.ndarray]]:
    """A perfect triangle that starts squashed (t=0..1) then translates 2 units/s east."""
    frames = []
    squashed = TRIANGLE * [1.0, 0.1]
    for k in range(21):
        t = 0.5 * k
        pos = (squashed if t < 1.0 else TRIANGLE) + np.array([2.0 * t, 0.0])
        frames.append((t, np.arange(3), pos))
    return frames


def test_summary_of_a_hand_built_run(tmp_path: Path) -> None:
    rec = load_recording(write_run(tmp_path / "run.mcap", translating_run()))
    assert rec.positions.shape == (21, 3, 2) and rec.seed == 7 and rec.source == "spawn"
    summary, curves = summarise(rec.times, rec.positions, rec.scenario, window=3.0)
    assert summary["final_edges_within_tol"] == 1.0
    assert summary["final_max_side_error"] == pytest.approx(0.0, abs=1e-9)
    assert summary["time_to_converge_s"] == pytest.approx(1.0)  # first perfect frame
    assert summary["final_aggregations"] == 1
    assert summary["min_pair_distance"] == pytest.approx(math.hypot(5.0, H))  # squashed frame
    # Centroid ends at (5 + 20, 10H/3); target (40, 0).
    assert summary["final_target_distance"] == pytest.approx(math.hypot(15.0, 10 * H / 3))
    assert summary["reached_target"] is False
    # Nearest approach to the disc (20, 30, r=3): apex (5 + 2t, 8.66) at t=7.5 → 30 - 8.66 - 3.
    assert summary["min_obstacle_clearance"] == pytest.approx(30.0 - 10 * H - 3.0)
    assert summary["penetration"] is False
    assert curves.edges_within[0] < 1.0


def test_robots_are_matched_by_id_and_absent_rows_ignored(tmp_path: Path) -> None:
    frames = [(0.0, np.array([5, 9, 2]), TRIANGLE[[1, 2, 0]]),  # ids out of order
              (1.0, np.array([2, 5]), TRIANGLE[[0, 1]]),          # robot 9 absent
              (2.0, np.array([9, 2, 5]), TRIANGLE[[2, 0, 1]])]
    rec = load_recording(write_run(tmp_path / "ids.mcap", frames))
    assert list(rec.ids) == [2, 5, 9]
    assert np.array_equal(rec.positions[0], TRIANGLE)
    assert np.isnan(rec.positions[1, 2]).all()
    assert np.array_equal(rec.positions[2], TRIANGLE)
    summary, curves = summarise(rec.times, rec.positions, rec.scenario, window=0.0)
    assert summary["robots"] == 3 and summary["min_pair_distance"] == pytest.approx(10.0)
    # Two robots at d_u: each has its s1 exactly at d_u, but nobody has a triangle.
    assert curves.neighbour_error[1] == pytest.approx(0.0)
    assert np.isnan(curves.max_side_error[1]) and curves.max_side_error[2] < 1e-9


def test_penetration_is_reported(tmp_path: Path) -> None:
    # Apex at (20, 28.66): 1.34 from the centre of the r=3 disc, i.e. inside.
    frames = [(0.0, np.arange(3), TRIANGLE + np.array([15.0, 20.0])),
              (1.0, np.arange(3), TRIANGLE)]
    path = write_run(tmp_path / "hit.mcap", frames)
    summary, _ = summarise(*_times_pos(path))
    assert summary["min_obstacle_clearance"] == pytest.approx(30.0 - 20.0 - 10 * H - 3.0)
    assert summary["penetration"] is True


def _times_pos(path: Path) -> tuple[np.ndarray, np.ndarray, object]:
    rec = load_recording(path)
    return rec.times, rec.positions, rec.scenario


def test_cli_json_and_png_as_a_real_process(tmp_path: Path) -> None:
    a = write_run(tmp_path / "a.mcap", translating_run())
    b = write_run(tmp_path / "b.mcap", translating_run()[:4], seed=8)
    png = tmp_path / "out.png"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "report", str(a), str(b),
                           "--json", "--png", str(png)], capture_output=True, text=True,
                          timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    assert [d["seed"] for d in doc] == [7, 8]
    assert doc[0]["final_edges_within_tol"] == 1.0
    assert doc[1]["frames"] == 4 and doc[1]["time_to_converge_s"] is None  # 0.5 s < window
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_table_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_run(tmp_path / "t.mcap", translating_run())
    assert main(["report", str(path)]) == 0
    out = capsys.readouterr().out
    assert "final edges within tol" in out and "100.0%" in out and "t.mcap" in out


def _error_of(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("tfa report: error:") and "Traceback" not in err
    return err


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert "does not exist" in _error_of(["report", str(tmp_path / "nope.mcap")], capsys)


def test_not_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fake.mcap"
    path.write_text("hello, not a recording\n")
    assert "not an MCAP file" in _error_of(["report", str(path)], capsys)


def test_truncated_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    full = write_run(tmp_path / "full.mcap", translating_run()).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[: len(full) // 2])
    _error_of(["report", str(cut)], capsys)


def test_mcap_without_world_state(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "cmds.mcap"
    with McapRecorder(path) as rec:
        rec.scenario(SCENARIO, "hand", 7)
        rec.write(Keys("test").cmd(0), "command",
                  Command(id=0, seq=1, t=0.0, vel=(1.0, 0.0)).encode(), 0)
    assert "no world_state messages" in _error_of(["report", str(path)], capsys)


def test_mcap_without_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_run(tmp_path / "bare.mcap", translating_run(), scenario=None)
    assert "no scenario metadata" in _error_of(["report", str(path)], capsys)


def test_bad_png_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_run(tmp_path / "ok.mcap", translating_run())
    err = _error_of(["report", str(path), "--png", str(tmp_path / "no" / "x.png")], capsys)
    assert "cannot write" in err


def test_scenario_text_parses() -> None:
    assert parse(SCENARIO).target is not None


def test_swarm_metrics_of_a_hand_built_crash(tmp_path: Path) -> None:
    """Bodies of radius 4: the squashed triangle (sides 5.0 and 5.2 for two pairs, t < 1) has
    two colliding pairs of three in frames 0 and 1; from t = 1 the sides are 10 (none)."""
    text = SCENARIO + "\n[body]\nradius = 4.0\n"
    rec = load_recording(write_run(tmp_path / "crash.mcap", translating_run(), text))
    summary, _ = summarise(rec.times, rec.positions, rec.scenario, window=3.0,
                           velocities=rec.velocities)
    squashed = TRIANGLE * [1.0, 0.1]
    sides = [np.hypot(*(squashed[a] - squashed[b])) for a, b in ((0, 1), (0, 2), (1, 2))]
    assert sorted(s < 8.0 for s in sides) == [False, True, True]
    assert summary["body_radius"] == 4.0
    assert summary["collisions"] == 2 and summary["collision_time_s"] == 0.5
    assert summary["safety_min"] == pytest.approx(1 / 3)
    assert summary["min_pair_distance"] == pytest.approx(min(sides))
    assert summary["union_final"] == 1.0 and summary["deviation_energy_final"] == 0.0
    assert summary["order_mean"] is None  # every velocity recorded is zero: no angle


def test_help_defines_the_swarm_metrics(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        main(["report", "--help"])
    assert exited.value.code == 0
    out = capsys.readouterr().out
    for word in ("collisions", "SwarmLab", "order", "union", "connectivity", "Olfati-Saber",
                 "min pair dist"):
        assert word in out
