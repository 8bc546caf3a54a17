"""Running a sweep's plan: local processes or a Dask cluster, every finished run on disk at once.

Rules:
1. The output folder holds ``sweep.json`` (what the sweep is: a resume must ask for the same)
   and ``runs/<run_id>.json``, one file per finished run, written atomically (a temporary file
   in the same folder, then ``os.replace``). A run is done exactly when its file exists, so a
   sweep killed at any moment resumes from the folder without redoing or losing a run.
2. Only this process writes: workers return rows, and rows are written as their task ends.
   Locally the tasks run in a ``ProcessPoolExecutor`` (one process per core by default, or in
   this process with one worker); with a scheduler address they run on that Dask distributed
   cluster, which runs again elsewhere any task whose worker died.
3. Progress: a bar with ETA on a terminal, else one line every ``every`` seconds and at the end.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from deploy.sweep.plan import Plan, Task
from deploy.sweep.work import run_task
from protocol.errors import ConfigError
from world.files import write_atomic

RUNS = "runs"


def finished(out: Path) -> dict[str, dict[str, Any]]:
    """Run id -> row of every run written in ``out`` (temporary files are not runs)."""
    rows = {}
    for f in sorted((out / RUNS).glob("*.json")):
        rows[f.stem] = json.loads(f.read_text(encoding="utf-8"))
    return rows


def prepare(plan: Plan, out: Path) -> set[str]:
    """Creates or checks the folder (rule 1); returns the ids already done.

    Raises:
        ConfigError: ``out`` holds another sweep, or cannot be written.
    """
    desc = json.dumps(plan.describe(), indent=1, sort_keys=True)
    try:
        (out / RUNS).mkdir(parents=True, exist_ok=True)
        meta = out / "sweep.json"
        if meta.exists():
            if meta.read_text(encoding="utf-8") != desc:
                raise ConfigError(f"{out} holds another sweep (its sweep.json differs); give a "
                                  "new --out, or the same scenario, grid, seeds and duration")
        else:
            write_atomic(meta, desc)
    except OSError as exc:
        raise ConfigError(f"cannot write the sweep folder {out}: {exc}") from None
    return set(finished(out))


class Progress:
    """Runs done out of the total, with an ETA (rule 3)."""

    def __init__(self, total: int, done: int, tty: bool, say: Callable[[str], None],
                 every: float = 10.0) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.say, self.every, self.started = say, every, time.monotonic()
        self._last = self.started
        self._bar: Any = None
        if tty:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as Bar

            self._bar = Bar("sweep", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                            "ETA", TimeRemainingColumn(), console=Console(stderr=True))
            self._bar.start()
            self._task = self._bar.add_task("sweep", total=total, completed=done)

    def line(self) -> str:
        elapsed = time.monotonic() - self.started
        new = self.done - self.start_done
        left = self.total - self.done
        eta = f"{elapsed / new * left:.0f} s" if new else "?"
        return (f"sweep: {self.done}/{self.total} runs ({100 * self.done / self.total:.0f}%), "
                f"{elapsed:.0f} s elapsed, ETA {eta}")

    def advance(self, k: int) -> None:
        self.done += k
        if self._bar is not None:
            self._bar.update(self._task, completed=self.done)
        elif time.monotonic() - self._last >= self.every:
            self._last = time.monotonic()
            self.say(self.line())

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
        self.say(self.line())


def _local(tasks: list[Task], workers: int) -> Iterator[list[dict[str, Any]]]:
    if workers == 1:
        for task in tasks:
            yield run_task(task)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_task, t) for t in tasks]
        for fut in as_completed(futures):
            yield fut.result()


def _dask(tasks: list[Task], address: str) -> Iterator[list[dict[str, Any]]]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    try:
        client = Client(address, timeout="20s")
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot reach the Dask scheduler: "
                          f"{exc}") from None
    with client:
        futures = client.map(run_task, tasks, pure=False)
        for fut in dask_completed(futures):
            yield fut.result()


def execute(plan: Plan, out: Path, *, workers: int | None = None, scheduler: str | None = None,
            chunk: int = 10, tty: bool = False, say: Callable[[str], None] = print,
            every: float = 10.0) -> int:
    """Runs every run of ``plan`` not yet in ``out`` (rules 1–3).

    Args:
        plan: The validated plan.
        out: The sweep folder.
        workers: Local processes (None: one per core); ignored with ``scheduler``.
        scheduler: A Dask scheduler address (``tcp://HOST:PORT``), or None for local cores.
        chunk: Seeds of one grid point per task (one vectorised ensemble).
        tty: Draw a progress bar (else progress lines).
        say: Where progress lines go.
        every: Seconds between progress lines.

    Returns:
        The number of runs done by this call.
    """
    if chunk < 1:
        raise ConfigError(f"--chunk must be >= 1, got {chunk}")
    done = prepare(plan, out)
    tasks = plan.tasks(chunk, done)
    progress = Progress(plan.runs, plan.runs - sum(len(t.seeds) for t in tasks), tty, say, every)
    ran = 0
    try:
        source = (_dask(tasks, scheduler) if scheduler else
                  _local(tasks, workers or os.cpu_count() or 1))
        for rows in source:
            for row in rows:
                write_atomic(out / RUNS / f"{row['run_id']}.json", json.dumps(row))
            ran += len(rows)
            progress.advance(len(rows))
    finally:
        progress.close()
    return ran
