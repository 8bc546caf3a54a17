"""``tfa sweep``: bad input refused before any run, the tables it writes, resuming a killed sweep,
and a real Dask cluster (scheduler and workers as processes on loopback) losing a worker."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from deploy.cli import main
from deploy.sweep.plan import make_plan, split_values
from deploy.sweep.work import run_task
from tests.procs import free_port
from world.batch import simulate
from world.scenario import load

REPO = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def test_grid_values_split_at_top_level_commas() -> None:
    assert split_values('1, [2.0, 3.0],"a,b", 4') == ["1", "[2.0, 3.0]", '"a,b"', "4"]


@pytest.mark.parametrize(("grid", "says"), [
    ("swarm.nope=1,2", "unknown key swarm.nope"),
    ("swarm.d_u=", "empty grid"),
    ("swarm.d_u=2,-1", "swarm.d_u must be > 0.0"),
    ("runtime.jitter=0.2", "cannot be applied by the batch simulator"),
])
def test_bad_input_is_one_line_and_exit_2_before_any_run(grid: str, says: str, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    out = tmp_path / "sweep"
    assert main(["sweep", "fig6", "--seeds", "2", "--grid", grid, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and err.startswith("tfa sweep: error:")
    assert not out.exists()


@pytest.mark.parametrize(("options", "says"), [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "give one or the other"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--every", "0"], "--every must be a finite number of seconds > 0"),
    (["--every", "nan"], "--every must be a finite number of seconds > 0"),
    (["--scheduler", "127.0.0.1:8786"], "--scheduler must be tcp://HOST:PORT"),
])
def test_bad_options_are_one_line_and_exit_2_before_any_run(options: list[str], says: str,
                                                            tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    out = tmp_path / "sweep"
    assert main(["sweep", "fig6", "--seeds", "2", "--out", str(out), *options]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and err.startswith("tfa sweep: error:")
    assert not out.exists()


def test_a_run_row_has_the_scenario_values_the_seed_and_reports_metrics() -> None:
    plan = make_plan("fig6", ["swarm.d_u=2.5"], 2, [], duration=3.0, first_seed=5)
    rows = run_task(plan.tasks(chunk=2, done=set())[0])
    assert [r["seed"] for r in rows] == [5, 6]
    run = simulate(load("fig6", ["swarm.d_u=2.5", "scenario.duration=3.0"]), 6)
    from deploy.analysis.report import summarise

    want, _ = summarise(run.times, run.positions, plan.points[0].scenario)
    assert rows[1]["swarm.d_u"] == 2.5 and rows[1]["scenario.duration"] == 3.0
    for key, value in want.items():
        assert rows[1][key] == value, key


def sweep_cmd(out: Path, *extra: str) -> list[str]:
    return [str(BIN / "tfa"), "sweep", "fig6", "--seeds", "4", "--grid", "swarm.d_u=2,3",
            "--duration", "4", "--chunk", "1", "--out", str(out), "--every", "0.2", *extra]


def table(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_a_killed_sweep_resumes_without_redoing_or_losing_a_run(tmp_path: Path) -> None:
    killed = tmp_path / "killed"
    proc = subprocess.Popen(sweep_cmd(killed, "--workers", "1"), cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    runs = killed / "runs"
    deadline = time.monotonic() + 60
    while not (runs.is_dir() and len(list(runs.glob("*.json"))) >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    before = {f.name: f.stat().st_mtime_ns for f in runs.glob("*.json")}
    assert 2 <= len(before) < 8
    again = subprocess.run(sweep_cmd(killed, "--workers", "2"), cwd=REPO, capture_output=True,
                           text=True, timeout=120)
    assert again.returncode == 0, again.stderr
    assert f"8 runs ({8 - len(before)} new)" in again.stdout
    assert {f.name: f.stat().st_mtime_ns for f in runs.glob("*.json")
            if f.name in before} == before  # none redone
    assert "sweep: 8/8 runs (100%)" in again.stderr  # periodic lines off a terminal
    whole = tmp_path / "whole"
    assert subprocess.run(sweep_cmd(whole), cwd=REPO, capture_output=True,
                          timeout=120).returncode == 0
    assert table(killed / "runs.csv") == table(whole / "runs.csv")
    assert len(table(whole / "runs.csv")) == 8
    summary = (whole / "summary.md").read_text()
    assert "| 2 | final_aggregations | 4 |" in summary and "| 3 | converged | 4 |" in summary
    assert (whole / "plots" / "final_aggregations--swarm.d_u.png").stat().st_size > 1000
    other = subprocess.run([*sweep_cmd(whole)[:-2], "--seeds", "5"], cwd=REPO,
                           capture_output=True, text=True, timeout=60)
    assert other.returncode == 2 and "holds another sweep" in other.stderr


def _started(proc: subprocess.Popen[str], needle: str, timeout: float = 60.0) -> None:
    """Waits for a line holding ``needle`` (its readiness), then drains the rest in a thread."""
    assert proc.stdout is not None
    stream = proc.stdout
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        line = stream.readline()
        if not line:
            break
        seen.append(line)
        if needle in line:
            threading.Thread(target=stream.read, daemon=True).start()
            return
    raise AssertionError(f"no {needle!r} in:\n{''.join(seen)}")


@pytest.mark.integration
def test_dask_cluster_loses_a_worker_and_no_run(tmp_path: Path) -> None:
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[str]] = []
    sweep: subprocess.Popen[str] | None = None
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}

    def start(*args: str) -> subprocess.Popen[str]:
        p = subprocess.Popen([str(BIN / "dask"), *args], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, cwd=REPO, env=env,
                             start_new_session=True)
        procs.append(p)
        return p

    try:
        scheduler = start("scheduler", "--host", "127.0.0.1", "--port", str(port),
                          "--no-dashboard")
        _started(scheduler, "Scheduler at:")
        workers = [start("worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                         "--worker-port", str(free_port()), "--nanny-port", str(free_port()),
                         "--no-dashboard", "--memory-limit", "0") for _ in range(2)]
        for w in workers:
            _started(w, "Registered to:")
        with Client(address, timeout="20s") as client:
            assert len(client.scheduler_info()["workers"]) == 2
        out = tmp_path / "dask"
        sweep = subprocess.Popen(sweep_cmd(out, "--scheduler", address), cwd=REPO, text=True,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        runs = out / "runs"
        deadline = time.monotonic() + 90
        while not (runs.is_dir() and len(list(runs.glob("*.json"))) >= 2):
            assert sweep.poll() is None and time.monotonic() < deadline, sweep.communicate()
            time.sleep(0.05)
        os.killpg(workers[0].pid, signal.SIGKILL)  # the nanny and its worker, mid-sweep
        assert len(list(runs.glob("*.json"))) < 8
        stdout, stderr = sweep.communicate(timeout=120)
        assert sweep.returncode == 0, stderr
        assert len(list(runs.glob("*.json"))) == 8 and "8 runs (8 new)" in stdout
        seeds = sorted((r["swarm.d_u"], r["seed"]) for r in table(out / "runs.csv"))
        assert seeds == sorted((str(d), str(s)) for d in (2, 3) for s in range(4))
        # teardown is part of the test: SIGINT, then every part exits cleanly
        for p in (workers[1], scheduler):
            os.killpg(p.pid, signal.SIGINT)
            assert p.wait(timeout=30) == 0, p.args
        assert workers[0].wait(timeout=30) == -signal.SIGKILL
    finally:
        if sweep is not None and sweep.poll() is None:  # a failed test: the sweep first
            sweep.kill()
            sweep.communicate()
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            if p.stdout is not None:
                p.stdout.close()
