"""``tfa sim``: the recording it writes, reproducibility, and clear errors for bad input."""

from __future__ import annotations

import hashlib
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.cli import main
from deploy.recording.mcap_io import iter_messages, read_metadata
from deploy.recording.output import partial_path
from deploy.recording.simulation import DEFAULT_START_NS
from protocol.messages import WorldState
from tests.procs import free_port
from world.batch import simulate
from world.scenario import load, parse

REPO = Path(__file__).resolve().parent.parent


def tfa(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True,
                          text=True, cwd=REPO, timeout=120)


def states(path: Path) -> list[tuple[int, WorldState]]:
    out = []
    for msg in iter_messages(path, types=["world_state"]):
        assert msg.topic == "tfa/sim/world/state"
        out.append((msg.log_time, WorldState.decode(msg.data, WorldState.MAX_BYTES)))
    return out


def test_a_real_run_writes_every_tick_with_metadata(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    proc = tfa("sim", "fig9b", "--seed", "3", "--duration", "2.5", "--set",
               "control.margin=2.5", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no progress bar when stderr is not a terminal
    assert proc.stdout.count("\n") == 1 and "fig9b" in proc.stdout and "seed=3" in proc.stdout
    meta = read_metadata(out)
    assert meta["scenario"]["name"] == "fig9b" and meta["scenario"]["seed"] == "3"
    recorded = parse(meta["scenario"]["toml"])
    assert recorded.control.margin == 2.5 and recorded.scenario.duration == 2.5
    assert meta["run"]["source"] == "sim" and meta["run"]["n"] == "20"
    assert float(meta["run"]["dt"]) == 0.1
    got = states(out)
    assert [s.tick for _, s in got] == list(range(26))
    # Log time: ns since the Unix epoch, world time after the fixed default start.
    assert meta["run"]["start_unix_ns"] == str(DEFAULT_START_NS)
    assert [t for t, _ in got] == [DEFAULT_START_NS + round(s.t * 1e9) for _, s in got]
    expected = simulate(load("fig9b", ["control.margin=2.5"]), 3, duration=2.5)
    np.testing.assert_array_equal(np.stack([s.pos for _, s in got]), expected.positions)
    np.testing.assert_array_equal(np.stack([s.vel for _, s in got]), expected.velocities)


def run_positions(tmp_path: Path, name: str, *args: str) -> np.ndarray:
    out = tmp_path / name
    assert main(["sim", *args, "--quiet", "--out", str(out)]) == 0
    return np.stack([s.pos for _, s in states(out)])


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_same_seed_same_bytes_other_seed_differs(tmp_path: Path) -> None:
    args = ("fig6", "--duration", "3", "--set", "batch.update_fraction=0.6")
    a = run_positions(tmp_path, "a.mcap", *args, "--seed", "5")
    b = run_positions(tmp_path, "b.mcap", *args, "--seed", "5")
    c = run_positions(tmp_path, "c.mcap", *args, "--seed", "6")
    assert a.tobytes() == b.tobytes()
    assert a.shape == c.shape and not np.array_equal(a, c)
    # The whole file, not only the states: chunks close on size and log time, not the clock.
    assert sha256(tmp_path / "a.mcap") == sha256(tmp_path / "b.mcap")


def test_two_processes_write_the_same_file(tmp_path: Path) -> None:
    """fig9b's 120 s with a scene per state: many chunks, closed on log time alone."""
    for name in ("p.mcap", "q.mcap"):
        proc = tfa("sim", "fig9b", "--seed", "8", "--out", str(tmp_path / name))
        assert proc.returncode == 0, proc.stderr
    assert sha256(tmp_path / "p.mcap") == sha256(tmp_path / "q.mcap")


def test_start_sets_the_epoch_of_log_time(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.mcap"
    assert main(["sim", "fig4", "--duration", "1", "--quiet", "--start",
                 "2026-03-01T12:00:00.5Z", "--out", str(out)]) == 0
    start = 1_772_366_400_500_000_000  # 2026-03-01T12:00:00.5Z
    got = states(out)
    assert [t for t, _ in got] == [start + round(s.t * 1e9) for _, s in got]
    assert read_metadata(out)["run"]["start_unix_ns"] == str(start)
    with pytest.raises(SystemExit) as exit_:
        main(["sim", "fig4", "--start", "yesterday", "--out", str(out)])
    assert exit_.value.code == 2
    assert "not an ISO 8601 time" in capsys.readouterr().err


def test_busy_live_port_leaves_the_existing_output_untouched(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"the previous run, 1.7 MB of it")
    port = free_port()
    with socket.create_server(("127.0.0.1", port)):  # the port is taken
        proc = tfa("sim", "fig9b", "--live", str(port), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert "cannot serve Foxglove" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_bytes() == b"the previous run, 1.7 MB of it"
    assert not partial_path(out).exists()


def test_an_existing_output_is_replaced_once_finished(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"old")
    assert main(["sim", "fig4", "--duration", "1", "--quiet", "--out", str(out)]) == 0
    assert len(states(out)) == 11 and not partial_path(out).exists()  # dt = 0.1 s
    # What a killed run left is never overwritten: it may be all there is of that run.
    partial_path(out).write_bytes(b"a killed run's partial file")
    assert main(["sim", "fig4", "--duration", "1", "--quiet", "--out", str(out)]) == 2
    assert partial_path(out).read_bytes() == b"a killed run's partial file"
    assert len(states(out)) == 11


def test_progress_lines_when_not_on_a_terminal(tmp_path: Path) -> None:
    """No terminal: progress is a line every PROGRESS_EVERY s (0 here: one per state)."""
    code = ("import sys; import deploy.commands.sim as s; s.PROGRESS_EVERY = 0.0; "
            "from deploy.cli import main; sys.exit(main(sys.argv[1:]))")
    proc = subprocess.run([sys.executable, "-c", code, "sim", "fig4", "--duration", "1",
                           "--out", str(tmp_path / "p.mcap")], capture_output=True, text=True,
                          cwd=REPO, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert lines and all(line.startswith("tfa sim: t=") for line in lines), proc.stderr
    assert lines[-1].startswith("tfa sim: t=1.0/1 s (100%)")


def test_n_and_record_every(tmp_path: Path) -> None:
    pos = run_positions(tmp_path, "n.mcap", "fig7", "--n", "300", "--duration", "1.05",
                        "--record-every", "4")
    assert pos.shape == (len([0, 4, 8, 11]), 300, 2)


@pytest.mark.parametrize(("args", "needle"), [
    (["nosuch"], "no scenario 'nosuch'"),
    (["fig5", "--set", "control.vmax=2"], "unknown key control.vmax"),
    (["fig5", "--set", "novalue"], "expected section.key=value"),
    (["fig5", "--set", "control.v_max=fast"], "control.v_max must be a number"),
    (["fig5", "--set", "control.v_max=nan"], "control.v_max must be finite"),
    (["flock20", "--n", "0"], "scenario.n must be >= 1"),
    (["fig3a", "--n", "4"], "scenario.n is 4"),
    (["fig5", "--duration", "-1"], "scenario.duration must be > 0"),
    (["fig5", "--duration", "nan"], "--duration must be a finite number"),
    (["fig5", "--record-every", "0"], "--record-every must be >= 1"),
])
def test_bad_input_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    args: list[str], needle: str) -> None:
    out = tmp_path / "x.mcap"
    assert main(["sim", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()  # nothing half-written


@pytest.mark.parametrize(("edit", "needle"), [
    (("v_max = 1.0", "v_max = 1.0\nturbo = true"), "unknown key control.turbo"),
    (("\nsr = 20.0\n", "\n"), "missing required key swarm.sr"),
    (("\nd_u = 5.0", "\nd_u = -5.0"), "swarm.d_u must be > 0"),
])
def test_bad_scenario_files_through_the_real_command(tmp_path: Path, edit: tuple[str, str],
                                                     needle: str) -> None:
    text = (REPO / "world" / "scenario" / "shipped" / "fig5.toml").read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    proc = tfa("sim", str(bad), "--out", str(tmp_path / "x.mcap"))
    assert proc.returncode == 2
    assert str(bad) in proc.stderr and needle in proc.stderr
    assert "Traceback" not in proc.stderr
