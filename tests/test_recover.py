"""``tfa recover``: files cut at any byte give back a prefix; a SIGKILLed writer loses <= 1 s."""

from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder, iter_messages, read_metadata
from deploy.recording.output import partial_path
from deploy.recording.recover import recover
from protocol.messages import Command, WorldState
from tests.procs import Proc
from world.scenario import load


def _all_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as stream:
        return [(c.topic, m.log_time, m.sequence, m.data)
                for _s, c, m in make_reader(stream).iter_messages(log_time_order=False)]


def _make(path: Path, frames: int = 40, chunk_size: int = 600) -> None:
    scen = load("flock20")
    rng = np.random.default_rng(7)
    with McapRecorder(path, chunk_size=chunk_size) as rec:
        rec.scenario(scen.to_toml(), scen.name, 1)
        rec.run_info("spawn", "r1")
        for k in range(frames):
            t = k * 50_000_000
            st = WorldState(t=k * 0.05, tick=k, ids=np.arange(6), pos=rng.uniform(-9, 9, (6, 2)),
                            vel=rng.normal(size=(6, 2)), alive=np.ones(6, bool))
            rec.write("tfa/r1/world/state", "world_state", st.encode(), t)
            cmd = Command(id=k % 6, seq=k, t=k * 0.05, vel=(0.5, -0.25))
            rec.write(f"tfa/r1/cmd/{k % 6}", "command", cmd.encode(), t + 1)


def test_intact_file_round_trips(tmp_path: Path) -> None:
    src, dst = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _make(src)
    result = recover(src, dst)
    assert result.complete and result.stop_reason == ""
    assert _all_messages(dst) == _all_messages(src)
    assert read_metadata(dst) == read_metadata(src)
    with open(dst, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count == result.messages
    assert {c.topic for c in summary.channels.values()} >= {"/scene", "tfa/r1/world/state"}


def test_cut_at_any_byte_recovers_a_prefix(tmp_path: Path) -> None:
    src = tmp_path / "full.mcap"
    _make(src)
    data = src.read_bytes()
    want = _all_messages(src)
    got_counts = []
    for cut in np.linspace(8, len(data) - 1, 45).astype(int):
        broken = tmp_path / "cut.mcap"
        broken.write_bytes(data[:cut])
        fixed = tmp_path / "fixed.mcap"
        result = recover(broken, fixed)  # replaces the previous cut's output
        got = _all_messages(fixed)
        assert got == want[:len(got)], f"cut at {cut}: not a prefix"
        assert result.messages == len(got)
        with open(fixed, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics.message_count == len(got)
        if got:
            assert result.last_log_time == max(m[1] for m in got)
        got_counts.append(len(got))
    assert got_counts == sorted(got_counts)  # later cuts never keep less
    assert got_counts[0] == 0 and got_counts[-1] > 0.8 * len(want)


def test_user_errors_exit_2_without_traceback(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    _make(good, frames=3)
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    (tmp_path / "taken.mcap").write_bytes(b"x")
    (tmp_path / "killed.part.mcap").write_bytes(b"what a killed run left")
    cases = [
        ([str(tmp_path / "nope.mcap"), str(tmp_path / "o.mcap")], "does not exist"),
        ([str(text), str(tmp_path / "o.mcap")], "not an MCAP file"),
        ([str(empty), str(tmp_path / "o.mcap")], "is empty"),
        ([str(good), str(good)], "is the input itself"),
        ([str(good), str(tmp_path / "killed.mcap")], "unfinished output of an earlier run"),
    ]
    for argv, needle in cases:
        assert main(["recover", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err
    assert (tmp_path / "killed.part.mcap").read_bytes() == b"what a killed run left"
    assert not (tmp_path / "o.mcap").exists() and not (tmp_path / "o.part.mcap").exists()
    # An existing output is replaced (atomically: the rebuilt file is renamed over it).
    assert main(["recover", str(good), str(tmp_path / "taken.mcap")]) == 0
    assert "was complete" in capsys.readouterr().out
    assert _all_messages(tmp_path / "taken.mcap") == _all_messages(good)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "empty.mcap", "good.mcap", "killed.part.mcap", "notes.txt", "taken.mcap"]


WRITER = r"""
import sys, time
import numpy as np
from deploy.recording.mcap_io import McapRecorder
from world.scenario import load
from protocol.messages import WorldState
scen = load("flock20")
rng = np.random.default_rng(0)
with McapRecorder(sys.argv[1]) as rec:
    rec.scenario(scen.to_toml(), scen.name, 1)
    print("READY writer", flush=True)
    last_print = time.monotonic()
    start = time.monotonic_ns()
    tick = 0
    while True:
        st = WorldState(t=tick * 0.01, tick=tick, ids=np.arange(20),
                        pos=rng.uniform(-10, 10, (20, 2)), vel=rng.normal(size=(20, 2)),
                        alive=np.ones(20, bool))
        now = time.monotonic_ns()  # the recorder clock: immune to wall-clock steps
        rec.write("tfa/w/world/state", "world_state", st.encode(), now)
        tick += 1
        if time.monotonic() - last_print >= 0.2:
            print(f"WROTE {now} {tick} wall={time.time_ns()}", flush=True)
            if now - start >= 2_000_000_000:
                print("TWO SECONDS WRITTEN", flush=True)
            last_print = time.monotonic()
        time.sleep(0.01)
"""


@pytest.mark.integration
def test_sigkilled_writer_loses_at_most_one_second(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    path.write_bytes(b"an earlier run's file")  # a killed writer must leave it as it was
    proc = Proc([sys.executable, "-c", WRITER, str(path)], raw=True)
    try:
        proc.wait_for(r"READY writer", timeout=60)
        proc.wait_for(r"TWO SECONDS WRITTEN", timeout=60)  # then crash while it keeps writing
        proc.signal(signal.SIGKILL)
        assert proc.popen.wait(10) == -signal.SIGKILL
    finally:
        proc.stop()
    reported = max(int(m.group(1)) for m in re.finditer(r"WROTE (\d+)", proc.output))
    assert path.read_bytes() == b"an earlier run's file"
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(partial_path(path)), str(fixed)]) == 0  # what the kill left
    states = list(iter_messages(fixed, types=["world_state"]))
    assert states, "nothing recovered"
    ticks = [WorldState.decode(m.data).tick for m in states]
    assert ticks == list(range(len(ticks)))  # a gap-free prefix
    lost = reported - states[-1].log_time
    assert lost <= 1_000_000_000, (f"lost {lost / 1e9:.3f} s of messages; recovered "
                                   f"{len(states)} states, writer said:\n{proc.output}")
    assert read_metadata(fixed)["scenario"]["name"] == "flock20"
    with open(fixed, "rb") as stream:
        topics = {c.topic for c in make_reader(stream).get_summary().channels.values()}
    assert "/scene" in topics


def test_progress_lines_when_not_on_a_terminal(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """stderr is not a terminal under pytest: a line per PROGRESS_EVERY s (0: every record)."""
    import deploy.commands.recover as command

    monkeypatch.setattr(command, "PROGRESS_EVERY", 0.0)
    src = tmp_path / "a.mcap"
    _make(src)
    assert main(["recover", str(src), str(tmp_path / "b.mcap")]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) > 3 and all(x.startswith("tfa recover: ") for x in lines)
    assert lines[-1].endswith("bytes read (100%)")
