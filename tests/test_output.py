"""The one rule for outputs (``deploy.recording.output``), on every writer: a partial file in the
same folder renamed into place once finished; what a failure or a killed run leaves."""

from __future__ import annotations

import json
import os
import stat
import threading
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder, iter_messages
from deploy.recording.output import atomic_output, partial_path, staging_path, write_text
from deploy.view import plots
from protocol.errors import RecordingError
from protocol.messages import WorldState
from tests.procs import start_agents, start_world
from world.scenario import load

KEY = "tfa/o/world/state"


def _state(k: int) -> WorldState:
    rng = np.random.default_rng(k)
    return WorldState(t=k * 0.1, tick=k, ids=np.arange(4), pos=rng.uniform(-5, 5, (4, 2)),
                      vel=np.zeros((4, 2)), alive=np.ones(4, bool))


def test_partial_names_keep_the_suffix() -> None:
    assert partial_path(Path("/x/run.mcap")) == Path("/x/run.part.mcap")
    assert partial_path(Path("a.gif")) == Path("a.part.gif")


def test_the_existing_file_stays_until_the_new_one_is_finished(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old run")
    with McapRecorder(out) as rec:
        rec.write(KEY, "world_state", _state(0).encode(), 1)
        assert out.read_bytes() == b"old run"  # untouched while the new one is written
        assert rec.partial == partial_path(out) and rec.partial.exists()
    assert [m.log_time for m in iter_messages(out)] == [1]
    assert not partial_path(out).exists()


def test_an_error_discards_the_partial_file_and_keeps_the_old(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old run")
    with pytest.raises(ValueError, match="boom"), McapRecorder(out) as rec:
        rec.write(KEY, "world_state", _state(0).encode(), 1)
        raise ValueError("boom")
    assert out.read_bytes() == b"old run" and not partial_path(out).exists()


def test_ctrl_c_finishes_the_file(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with pytest.raises(KeyboardInterrupt), McapRecorder(out) as rec:
        rec.write(KEY, "world_state", _state(0).encode(), 1)
        raise KeyboardInterrupt
    assert len(list(iter_messages(out))) == 1  # the run up to the stop


def test_ctrl_c_before_any_message_keeps_the_old_file(tmp_path: Path) -> None:
    """E.g. ``tfa sim --live-wait`` stopped while no viewer came: nothing was recorded."""
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old run")
    with pytest.raises(KeyboardInterrupt), McapRecorder(out) as rec:
        rec.run_info("sim", "sim")
        raise KeyboardInterrupt
    assert out.read_bytes() == b"old run" and not partial_path(out).exists()


def test_a_killed_runs_partial_file_is_never_overwritten(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    partial_path(out).write_bytes(b"all that is left of a killed run")
    with pytest.raises(RecordingError, match=r"tfa recover .*run\.part\.mcap"):
        McapRecorder(out).__enter__()
    assert partial_path(out).read_bytes() == b"all that is left of a killed run"
    assert not out.exists()


def test_a_pipe_is_written_in_place(tmp_path: Path) -> None:
    """Not a regular file (a FIFO here, as /dev/full or /dev/null): written in place, never
    renamed over."""
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    assert staging_path(fifo) == fifo
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()))
    reader.start()
    with atomic_output(fifo) as part:
        assert part == fifo
        part.write_bytes(b"through the pipe")
    reader.join(10)
    assert got == [b"through the pipe"]
    assert stat.S_ISFIFO(fifo.stat().st_mode) and not partial_path(fifo).exists()


def test_a_symlink_is_followed(tmp_path: Path) -> None:
    real = tmp_path / "real.mcap"
    real.write_bytes(b"old")
    link = tmp_path / "link.mcap"
    link.symlink_to(real)
    with McapRecorder(link) as rec:
        rec.write(KEY, "world_state", _state(0).encode(), 1)
    assert link.is_symlink() and len(list(iter_messages(real))) == 1


def test_atomic_output_by_path(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    out.write_bytes(b"old")
    with pytest.raises(OSError), atomic_output(out) as part:
        part.write_bytes(b"half")
        raise OSError("disk full")
    assert out.read_bytes() == b"old" and not partial_path(out).exists()
    with atomic_output(out) as part:
        part.write_bytes(b"new")
    assert out.read_bytes() == b"new" and not partial_path(out).exists()


def test_png_writer_replaces_atomically(tmp_path: Path) -> None:
    """``plots.save``: what ``tfa report --png`` and ``tfa reproduce`` write."""
    from matplotlib.figure import Figure

    out = tmp_path / "r.png"
    out.write_bytes(b"old")
    plots.save(Figure(), out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.png"]


def test_render_replaces_its_outputs_atomically(tmp_path: Path) -> None:
    scen = load("fig4")
    rec_path = tmp_path / "run.mcap"
    with McapRecorder(rec_path, scene=False) as rec:
        rec.scenario(scen.to_toml(), scen.name, 1)
        for k in range(5):
            rec.write(KEY, "world_state", _state(k).encode(), k * 100_000_000)
    gif, png = tmp_path / "a.gif", tmp_path / "a.png"
    gif.write_bytes(b"old")
    png.write_bytes(b"old")
    assert main(["render", str(rec_path), "--out", str(gif), "--frame-png", str(png),
                 "--dpi", "20"]) == 0
    assert gif.read_bytes()[:6] == b"GIF89a" and png.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "a.png", "run.mcap"]


def test_small_text_outputs_follow_the_rule(tmp_path: Path) -> None:
    """``write_text``: ``tfa audit --json``, ``tfa agent --timing``, ``tfa reproduce``'s
    checks.md."""
    out = tmp_path / "a.json"
    out.write_text("old")
    write_text(out, "{}")
    assert out.read_text() == "{}" and not partial_path(out).exists()
    partial_path(out).write_text("killed")
    with pytest.raises(RecordingError, match="unfinished output"):
        write_text(out, "[]")
    assert out.read_text() == "{}"


def test_audit_json_through_the_real_command(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from tests.test_audit import make_recording

    rec = tmp_path / "run.mcap"
    make_recording(rec, seconds=1.0)
    out = tmp_path / "audit.json"
    out.write_text("old")
    assert main(["audit", str(rec), "--json", str(out)]) == 0
    assert isinstance(json.loads(out.read_text()), list)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["audit.json", "run.mcap"]
    partial_path(out).write_text("killed")
    assert main(["audit", str(rec), "--json", str(out)]) == 2
    assert "unfinished output" in capsys.readouterr().err


@pytest.mark.integration
def test_agent_timing_replaces_its_file(tmp_path: Path) -> None:
    """``tfa agent --timing FILE``, a real agent against a real world."""
    timing = tmp_path / "agent-0.json"
    timing.write_text("old")
    world, ep = start_world("fig5", "ot", n=1)
    with world:
        (agent,) = start_agents("ot", [0], ep, "--timing", str(timing))
        with agent:
            agent.wait_for(r"READY agent id=0")
            assert timing.read_text() == "old"  # untouched while it runs
            assert agent.stop() == 0, agent.output
        assert world.stop() == 0
    report = json.loads(timing.read_text())
    assert report["id"] == 0 and report["ticks"] > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["agent-0.json"]
