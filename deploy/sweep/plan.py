"""A sweep's plan: the grid points (scenario overrides) times the seeds, validated up front.

Rules:
1. ``--grid key=v1,v2,...`` values are TOML values, split at top-level commas (a list such as
   ``[30.0, 30.0]`` stays one value). Every grid point is loaded as a scenario and checked for
   the batch runner (``world.runners``) here, before anything runs, so bad input is one
   ``ConfigError`` line.
2. A run is identified by a hash of the scenario text that runs (overrides applied), its seed,
   the duration and the metrics' stride: the same run always has the same id, and a resumed
   sweep finds it.
3. No I/O but reading the scenario file.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

from protocol.errors import ConfigError
from world.runners import check_runner
from world.scenario import Scenario, load


def split_values(text: str) -> list[str]:
    """``'1,[2, 3],"a,b"'`` -> ``['1', '[2, 3]', '"a,b"']``: commas inside [] or quotes stay."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_grid(items: list[str]) -> list[tuple[str, list[str]]]:
    """``["swarm.d_u=2,3"]`` -> ``[("swarm.d_u", ["2", "3"])]``.

    Raises:
        ConfigError: no ``=``, a key given twice, or an empty value list.
    """
    grid: list[tuple[str, list[str]]] = []
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"--grid {item!r}: expected section.key=v1,v2,...")
        if any(key == k for k, _ in grid):
            raise ConfigError(f"--grid {key} is given twice")
        values = split_values(text)
        if not text.strip() or any(not v for v in values):
            raise ConfigError(f"--grid {item!r}: empty grid (give at least one value, "
                              "comma-separated)")
        grid.append((key, values))
    return grid


@dataclass(frozen=True)
class Point:
    """One grid point: its values (key -> TOML text) and the scenario they give."""

    values: tuple[tuple[str, str], ...]
    scenario: Scenario

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.values) or "(no grid)"


@dataclass(frozen=True)
class Task:
    """Work for one worker: one grid point, some of its seeds (picklable, plain data)."""

    point: tuple[tuple[str, str], ...]
    toml: str
    source: str
    seeds: tuple[int, ...]
    ids: tuple[str, ...]
    duration: float | None
    stride: int


def run_id(toml: str, seed: int, duration: float | None, stride: int) -> str:
    """The id of one run (rule 2): 16 hex digits."""
    text = json.dumps([toml, int(seed), duration, int(stride)])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Plan:
    """Every run of a sweep.

    Attributes:
        spec: The scenario name or path.
        grid: ``(key, values)`` per grid key, in command-line order.
        points: The grid points (their product), in order.
        seeds: The seeds of every point.
        duration: Simulated seconds (None: the scenario's).
        stride: Metrics curves evaluated every ``stride`` recorded ticks (``tfa report``).
    """

    spec: str
    grid: tuple[tuple[str, tuple[str, ...]], ...]
    points: tuple[Point, ...]
    seeds: tuple[int, ...]
    duration: float | None
    stride: int

    @property
    def runs(self) -> int:
        return len(self.points) * len(self.seeds)

    def describe(self) -> dict[str, Any]:
        """What identifies the sweep (written to ``sweep.json``; a resume must match it)."""
        return {"scenario": self.spec, "grid": [[k, list(v)] for k, v in self.grid],
                "seeds": list(self.seeds), "duration": self.duration, "stride": self.stride,
                "scenarios": [p.scenario.to_toml() for p in self.points]}

    def tasks(self, chunk: int, done: set[str]) -> list[Task]:
        """The runs not in ``done``, ``chunk`` seeds of one point per task."""
        out = []
        for p in self.points:
            toml = p.scenario.to_toml()
            todo = [(s, run_id(toml, s, self.duration, self.stride)) for s in self.seeds]
            todo = [(s, i) for s, i in todo if i not in done]
            for k in range(0, len(todo), chunk):
                part = todo[k:k + chunk]
                out.append(Task(point=p.values, toml=toml, source=p.scenario.source,
                                seeds=tuple(s for s, _ in part), ids=tuple(i for _, i in part),
                                duration=self.duration, stride=self.stride))
        return out


def make_plan(spec: str, grid_items: list[str], seeds: int, overrides: list[str],
              duration: float | None = None, stride: int = 1, first_seed: int = 0) -> Plan:
    """Validates a sweep (rule 1).

    Args:
        spec: Scenario name or path.
        grid_items: ``--grid`` arguments.
        seeds: Seeds per grid point, ``first_seed .. first_seed + seeds - 1``.
        overrides: ``--set`` overrides applied to every point.
        duration: Simulated seconds per run (None: the scenario's).
        stride: Stride of the metrics' curves (>= 1).
        first_seed: The first seed.

    Raises:
        ConfigError: bad input, naming the key and the value.
    """
    if seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {seeds}")
    if stride < 1:
        raise ConfigError(f"--stride must be >= 1, got {stride}")
    if first_seed < 0:
        raise ConfigError(f"--first-seed must be >= 0, got {first_seed}")
    if duration is not None and not (duration > 0 and duration < float("inf")):
        raise ConfigError(f"--duration must be a finite number > 0, got {duration}")
    grid = parse_grid(grid_items)
    if duration is not None:  # a scenario value, so the rows say what ran
        overrides = [*overrides, f"scenario.duration={duration!r}"]
    points = []
    for combo in itertools.product(*[[(k, v) for v in vals] for k, vals in grid]):
        sets = [f"{k}={v}" for k, v in combo]
        try:
            scen = load(spec, [*overrides, *sets])
        except ConfigError as exc:
            raise ConfigError(f"grid point {', '.join(sets)}: {exc}") from None
        check_runner(scen, "batch")
        points.append(Point(values=tuple(combo), scenario=scen))
    return Plan(spec=spec, grid=tuple((k, tuple(v)) for k, v in grid), points=tuple(points),
                seeds=tuple(range(first_seed, first_seed + seeds)), duration=None,
                stride=stride)
