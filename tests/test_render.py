"""``tfa render``: frame timing, track alignment, the overlay's numbers, and real files."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as hs
from PIL import Image

from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder, RecordedMessage
from deploy.view.render import Renderer, frame_indices, frame_metrics, load, load_track
from protocol.messages import WorldState
from world import metrics
from world.scenario import load as load_scenario


def _state(t: float, ids: list[int], pos: np.ndarray, alive: list[bool] | None = None,
           vel: np.ndarray | None = None) -> WorldState:
    n = len(ids)
    return WorldState(t=t, tick=round(t * 20), ids=np.array(ids), pos=np.asarray(pos, float),
                      vel=np.ones((n, 2)) if vel is None else vel,
                      alive=np.array(alive if alive is not None else [True] * n))


def _msg(st: WorldState) -> RecordedMessage:
    t = round(st.t * 1e9)
    return RecordedMessage("tfa/s/world/state", "world_state", t, t, st.encode())


def test_frame_indices_show_the_last_state_at_or_before_each_frame_time() -> None:
    times = np.round(np.arange(0, 41) * 0.05, 10)  # 0 .. 2 s at 20 Hz
    np.testing.assert_array_equal(frame_indices(times, 10, 1), np.arange(0, 41, 2))
    np.testing.assert_array_equal(frame_indices(times, 10, 2), np.arange(0, 41, 4))
    uneven = np.array([0.0, 0.31, 0.32, 0.9])
    np.testing.assert_array_equal(frame_indices(uneven, 5, 1), [0, 0, 2, 2, 2, 3])
    assert len(frame_indices(np.zeros(0), 10, 1)) == 0


def test_track_aligns_robots_that_come_and_go() -> None:
    msgs = [_msg(_state(0.0, [5, 2], [[0, 0], [1, 1]])),
            _msg(_state(0.1, [2, 9], [[2, 2], [3, 3]], alive=[False, True])),
            RecordedMessage("tfa/s/cmd/1", "command", 1, 1, b"x"),
            RecordedMessage("tfa/s/world/state", "world_state", 2, 2, b"\x00garbage")]
    tr = load_track(msgs)
    np.testing.assert_array_equal(tr.ids, [2, 5, 9])
    np.testing.assert_array_equal(tr.times, [0.0, 0.1])
    np.testing.assert_array_equal(tr.pos[0], [[1, 1], [0, 0], [np.nan, np.nan]])
    np.testing.assert_array_equal(tr.pos[1], [[2, 2], [np.nan, np.nan], [3, 3]])
    np.testing.assert_array_equal(tr.alive, [[True, True, False], [False, False, True]])


def test_overlay_numbers_are_world_metrics() -> None:
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 12, (15, 2))
    pos[3] = np.nan  # an absent robot is ignored
    overlay, edges = frame_metrics(pos, 20.0, 4.0, 1.5)
    live = pos[np.isfinite(pos).all(axis=1)]
    i1, i2 = metrics.select_neighbours(live, 20.0)
    assert overlay.n == 14 and overlay.t == 1.5
    assert overlay.edges_within == metrics.edge_fraction_within(live, i1, i2, 4.0)
    assert overlay.aggregations == metrics.aggregations(live, 20.0, 4.0)  # tfa report's rule
    np.testing.assert_array_equal(edges, metrics.edge_pairs(i1, i2))


def _recording(path: Path, seconds: float = 2.0, scenario: bool = True) -> None:
    scen = load_scenario("flock20")
    rng = np.random.default_rng(3)
    pos = rng.uniform(-5, 5, (10, 2))
    with McapRecorder(path, scene=False) as rec:
        if scenario:
            rec.scenario(scen.to_toml(), scen.name, 1)
            rec.run_info("sim", "s")
        for k in range(round(seconds / 0.05) + 1):
            vel = np.tile([2.0, 0.3], (10, 1))
            pos = pos + vel * 0.05
            st = _state(k * 0.05, list(range(10)), pos, vel=vel,
                        alive=[True] * 9 + [k < 20])
            rec.write("tfa/s/world/state", "world_state", st.encode(), round(k * 0.05e9))


def test_robots_are_drawn_where_they_are(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    _recording(path)
    track, scen, title = load(path)
    r = Renderer(track, scen, title, dpi=100)
    robot = np.array([31, 119, 180])

    def near(rgba: np.ndarray, xy: np.ndarray) -> int:
        """Smallest colour distance to the robot fill in the 3x3 pixels around ``xy``."""
        x, y = r.ax.transData.transform(xy)
        row, col = round(rgba.shape[0] - y), round(x)
        patch = rgba[row - 1:row + 2, col - 1:col + 2, :3].astype(int).reshape(-1, 3)
        return int(np.abs(patch - robot).max(axis=1).min())

    for k in (0, len(track.times) - 1):
        _overlay, rgba = r.frame(k)
        for j in range(9):  # alive robots: filled with the robot colour at their position
            assert near(rgba, track.pos[k, j]) < 30, (k, j)
        assert near(rgba, scen.geometry().obstacles[0, :2]) > 100  # no robot there
    w, h = r.size_px
    assert w % 2 == 0 and h % 2 == 0


def test_cli_writes_gif_and_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _recording(path)
    gif, png = tmp_path / "run.gif", tmp_path / "f.png"
    assert main(["render", str(path), "--out", str(gif), "--fps", "5", "--dpi", "50",
                 "--frame-png", str(png), "--frame-at", "1.0"]) == 0
    out = capsys.readouterr().out
    assert "11 frames at 5 fps" in out and "robots 10" in out
    with Image.open(gif) as im:
        assert im.n_frames == 11 and im.info["duration"] == 200
        size = im.size
    with Image.open(png) as im:
        assert im.size == size
    # --max-frames speeds a long run up instead of writing thousands of frames.
    assert main(["render", str(path), "--out", str(gif), "--fps", "10", "--dpi", "40",
                 "--max-frames", "6"]) == 0
    assert "speed" in capsys.readouterr().out
    with Image.open(gif) as im:
        assert im.n_frames <= 6


def test_progress_lines_when_not_on_a_terminal(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """stderr is not a terminal under pytest: a line per PROGRESS_EVERY s (0: every frame)."""
    import deploy.commands.render as command

    monkeypatch.setattr(command, "PROGRESS_EVERY", 0.0)
    path = tmp_path / "run.mcap"
    _recording(path)
    assert main(["render", str(path), "--out", str(tmp_path / "p.gif"), "--fps", "5",
                 "--dpi", "40"]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines == [f"tfa render: frame {k}/11 ({100 * k / 11:.0f}%), wall {w}"
                     for k, w in ((k, line.rsplit("wall ", 1)[1])
                                  for k, line in enumerate(lines, start=1))]
    assert len(lines) == 11


def test_mp4_needs_ffmpeg_or_is_written(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _recording(path, seconds=0.5)
    mp4 = tmp_path / "run.mp4"
    code = main(["render", str(path), "--out", str(mp4), "--fps", "5", "--dpi", "40"])
    if shutil.which("ffmpeg") is None:
        assert code == 2 and "needs ffmpeg" in capsys.readouterr().err
        assert not mp4.exists()
    else:
        assert code == 0 and mp4.stat().st_size > 0


def test_user_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    _recording(good, seconds=0.2)
    noscen = tmp_path / "noscen.mcap"
    _recording(noscen, seconds=0.2, scenario=False)
    empty = tmp_path / "empty.mcap"
    with McapRecorder(empty) as rec:
        rec.scenario(load_scenario("flock20").to_toml(), "flock20", 1)
    for argv, needle in [
        ([str(tmp_path / "none.mcap"), "--out", str(tmp_path / "a.gif")], "does not exist"),
        ([str(noscen), "--out", str(tmp_path / "a.gif")], "no scenario metadata"),
        ([str(empty), "--out", str(tmp_path / "a.gif")], "no world_state"),
        ([str(good), "--out", str(tmp_path / "a.avi")], "unknown animation format"),
        ([str(good)], "nothing to write"),
        ([str(good), "--out", str(tmp_path / "no" / "a.gif")], "does not exist"),
        ([str(good), "--out", str(tmp_path / "a.gif"), "--fps", "0"], "--fps"),
    ]:
        assert main(["render", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err


@given(steps=hs.lists(hs.floats(0.0, 0.5), min_size=0, max_size=40),
       fps=hs.floats(1.0, 30.0), speed=hs.floats(0.1, 10.0))
def test_frame_indices_properties(steps: list[float], fps: float, speed: float) -> None:
    times = np.cumsum([0.0, *steps])
    idx = frame_indices(times, fps, speed)
    assert times[idx[0]] <= times[0] + 1e-9 and idx[-1] == len(times) - 1  # start to end
    assert np.all(np.diff(idx) >= 0)  # never back in time
    grid = times[0] + np.arange(len(idx)) * speed / fps
    for k, i in enumerate(idx[:-1]):  # frame k: the last state at or before its time
        assert times[i] <= grid[k] + 1e-9
        assert i == len(times) - 1 or times[i + 1] > grid[k] + 1e-9  # and the last such
