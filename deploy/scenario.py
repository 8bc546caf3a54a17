"""Scenario files: strict TOML in, frozen dataclasses out.

Rules:
1. ``SCHEMA`` below is the only description of a scenario file; unknown keys, missing required
   keys and bad values raise ``ConfigError`` naming the file, the key and what is wrong.
2. A scenario argument is a path to a ``.toml`` file or the name of a file shipped in
   ``deploy/scenarios/`` (``fig5`` means ``deploy/scenarios/fig5.toml``).
3. ``--set section.key=value`` overrides are applied to the raw table before validation, so
   they are checked exactly like the file; values are read as TOML (``2.5``, ``"flock"``,
   ``[1, 2]``), or as a bare string when they are not TOML.
4. No randomness here: the start positions are drawn by the simulator from its seeded generator.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from agents.controller import MODES, SPEED_MODELS, Params
from agents.tfa import IRREGULAR_RULES
from protocol.errors import ConfigError

REQUIRED = object()


def _number(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
            integer: bool = False) -> Callable[[Any], Any]:
    def check(value: Any) -> Any:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"must be a number, got {value!r}")
        if integer and not isinstance(value, int):
            raise ValueError(f"must be an integer, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"must be finite, got {value!r}")
        if lo is not None and (value < lo or (open_lo and value == lo)):
            raise ValueError(f"must be {'>' if open_lo else '>='} {lo}, got {value!r}")
        if hi is not None and value > hi:
            raise ValueError(f"must be <= {hi}, got {value!r}")
        return int(value) if integer else float(value)
    return check


def _choice(options: Iterable[str]) -> Callable[[Any], str]:
    opts = tuple(options)

    def check(value: Any) -> str:
        if value not in opts:
            raise ValueError(f"must be one of {', '.join(map(repr, opts))}, got {value!r}")
        return str(value)
    return check


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"must be a string, got {value!r}")
    return value


def _vec2(value: Any) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ValueError(f"must be a list of two numbers, got {value!r}")
    num = _number()
    return (num(value[0]), num(value[1]))


def _points(value: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or not value:
        raise ValueError("must be a non-empty list of [x, y] pairs")
    return tuple(_vec2(p) for p in value)


def _optional(check: Callable[[Any], Any]) -> Callable[[Any], Any]:
    return lambda value: None if value is None else check(value)


POSITIVE = _number(0.0, open_lo=True)
FRACTION = _number(0.0, 1.0)

#: section -> key -> (check, default). ``REQUIRED`` marks keys a file must give.
SCHEMA: dict[str, dict[str, tuple[Callable[[Any], Any], Any]]] = {
    "scenario": {
        "name": (_text, REQUIRED),
        "description": (_text, ""),
        "mode": (_choice(MODES), REQUIRED),
        "n": (_number(1, 1_000_000, integer=True), REQUIRED),
        "duration": (POSITIVE, REQUIRED),
        "dt": (_number(0.0, 10.0, open_lo=True), REQUIRED),
        "seed": (_number(0, 2**32 - 1, integer=True), 0),
    },
    "swarm": {
        "sr": (POSITIVE, REQUIRED),
        "d_u": (POSITIVE, REQUIRED),
        "start": (_choice(("box", "positions")), "box"),
        "box_center": (_vec2, (0.0, 0.0)),
        "box_size": (_vec2, REQUIRED),
        "positions": (_optional(_points), None),
    },
    "control": {
        "speed_model": (_choice(SPEED_MODELS), "constant"),
        "v_max": (POSITIVE, 1.0),
        "gain": (POSITIVE, 1.0),
        "margin": (POSITIVE, 3.0),
        "virtual_distance": (_optional(POSITIVE), None),
        "irregular_rule": (_choice(IRREGULAR_RULES), "any_side"),
    },
    "target": {
        "position": (_vec2, REQUIRED),
        "reach_radius": (POSITIVE, 5.0),
    },
    "batch": {
        "update_fraction": (_number(0.0, 1.0, open_lo=True), 1.0),
    },
    "runtime": {
        "agent_rate_hz": (_number(0.1, 1000.0), 10.0),
        "rate_spread": (_number(0.0, 0.5), 0.1),
        "jitter": (_number(0.0, 0.5), 0.1),
        "state_rate_hz": (_number(0.1, 1000.0), 10.0),
        "watchdog": (POSITIVE, 0.5),
        "dead_body": (_choice(("stay", "remove")), "stay"),
    },
    "sensor": {
        "noise_std": (_number(0.0), 0.0),
        "dropout": (_number(0.0, 1.0), 0.0),
        "compass_bias_deg": (_number(-180.0, 180.0), 0.0),
    },
}
OBSTACLE_SCHEMA: dict[str, tuple[Callable[[Any], Any], Any]] = {
    "center": (_vec2, REQUIRED),
    "radius": (POSITIVE, REQUIRED),
}
OPTIONAL_SECTIONS = ("target", "batch", "runtime", "sensor", "control")


@dataclass(frozen=True)
class Obstacle:
    """A closed disc obstacle, world frame, units."""

    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Section:
    """The validated values of one TOML table, by key (read with attribute access)."""

    values: tuple[tuple[str, Any], ...]

    def __getattr__(self, key: str) -> Any:
        for name, value in object.__getattribute__(self, "values"):
            if name == key:
                return value
        raise AttributeError(key)

    def as_dict(self) -> dict[str, Any]:
        return dict(self.values)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        source: Where it came from (a path), for error messages.
        raw: The table after overrides, as TOML would hold it (``to_toml`` writes it back).
        scenario, swarm, control, batch, runtime, sensor: Validated sections.
        target: The ``[target]`` section, or None when the file has none.
        obstacles: Disc obstacles.
    """

    source: str
    raw: dict[str, Any]
    scenario: Section
    swarm: Section
    control: Section
    batch: Section
    runtime: Section
    sensor: Section
    target: Section | None
    obstacles: tuple[Obstacle, ...]

    @property
    def name(self) -> str:
        return str(self.scenario.name)

    @property
    def n(self) -> int:
        return int(self.scenario.n)

    def params(self, period: float | None = None) -> Params:
        """The control parameters of every robot; ``period`` defaults to the physics tick."""
        c = self.control
        return Params(d_u=self.swarm.d_u, mode=self.scenario.mode, speed_model=c.speed_model,
                      v_max=c.v_max, gain=c.gain, period=period or self.scenario.dt,
                      margin=c.margin, virtual_distance=c.virtual_distance,
                      irregular_rule=c.irregular_rule)

    def to_toml(self) -> str:
        """The scenario (with overrides applied) as TOML text; ``parse`` reads it back equal."""
        return to_toml(self.raw)


def _section(raw: Any, name: str, schema: dict[str, tuple[Callable[[Any], Any], Any]],
             where: str) -> Section:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: [{name}] must be a table")
    unknown = sorted(set(raw) - set(schema))
    if unknown:
        raise ConfigError(f"{where}: unknown key {name}.{unknown[0]} "
                          f"(known: {', '.join(sorted(schema))})")
    values = []
    for key, (check, default) in schema.items():
        if key not in raw:
            if default is REQUIRED:
                raise ConfigError(f"{where}: missing required key {name}.{key}")
            values.append((key, default))
            continue
        try:
            values.append((key, check(raw[key])))
        except ValueError as exc:
            raise ConfigError(f"{where}: {name}.{key} {exc}") from None
    return Section(tuple(values))


def parse(text: str, source: str = "<string>", overrides: Iterable[str] = ()) -> Scenario:
    """Parses and validates a scenario.

    Args:
        text: The TOML text.
        source: Its path, used in every error message.
        overrides: ``section.key=value`` strings, applied before validation.

    Raises:
        ConfigError: naming ``source``, the key and what is wrong.
    """
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    for item in overrides:
        _apply_override(raw, item, source)
    unknown = sorted(set(raw) - set(SCHEMA) - {"obstacles"})
    if unknown:
        raise ConfigError(f"{source}: unknown table [{unknown[0]}] "
                          f"(known: {', '.join(sorted([*SCHEMA, 'obstacles']))})")
    for name in SCHEMA:
        if name not in raw and name not in OPTIONAL_SECTIONS:
            raise ConfigError(f"{source}: missing required table [{name}]")
    sections = {name: _section(raw.get(name, {}), name, SCHEMA[name], source)
                for name in SCHEMA if name != "target"}
    target = (_section(raw["target"], "target", SCHEMA["target"], source)
              if "target" in raw else None)
    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise ConfigError(f"{source}: obstacles must be an array of tables ([[obstacles]])")
    obstacles = []
    for i, item in enumerate(obstacles_raw):
        sec = _section(item, f"obstacles[{i}]", OBSTACLE_SCHEMA, source)
        obstacles.append(Obstacle(center=sec.center, radius=sec.radius))
    scen = Scenario(source=source, raw=raw, target=target, obstacles=tuple(obstacles),
                    **sections)
    _cross_check(scen)
    return scen


def _cross_check(s: Scenario) -> None:
    where = s.source
    if s.swarm.d_u >= s.swarm.sr:
        raise ConfigError(f"{where}: swarm.d_u ({s.swarm.d_u}) must be less than swarm.sr "
                          f"({s.swarm.sr}), as the paper requires SR > d_u")
    if s.scenario.mode == "flock" and s.target is None:
        raise ConfigError(f"{where}: scenario.mode = 'flock' needs a [target] table")
    if s.swarm.start == "positions":
        pos = s.swarm.positions
        if pos is None:
            raise ConfigError(f"{where}: swarm.start = 'positions' needs swarm.positions")
        if len(pos) != s.n:
            raise ConfigError(f"{where}: swarm.positions has {len(pos)} entries but "
                              f"scenario.n is {s.n}")
    elif s.swarm.box_size[0] < 0 or s.swarm.box_size[1] < 0:
        raise ConfigError(f"{where}: swarm.box_size must be non-negative")


def _apply_override(raw: dict[str, Any], item: str, source: str) -> None:
    key, sep, value_text = item.partition("=")
    section, dot, name = key.strip().partition(".")
    if not sep or not dot or not name:
        raise ConfigError(f"--set {item!r}: expected section.key=value (e.g. control.v_max=2)")
    if section not in SCHEMA or name not in SCHEMA[section]:
        raise ConfigError(f"--set {item!r}: unknown key {section}.{name} for {source}")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    raw.setdefault(section, {})[name] = value


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {value!r} as TOML")


def to_toml(raw: dict[str, Any]) -> str:
    """Writes a scenario table (scalars, lists, one level of tables, [[obstacles]]) as TOML."""
    lines: list[str] = []
    for name, table in raw.items():
        if name == "obstacles":
            continue
        lines.append(f"[{name}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        lines.append("")
    for item in raw.get("obstacles", []):
        lines.append("[[obstacles]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
        lines.append("")
    return "\n".join(lines)


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in ``deploy/scenarios/``."""
    folder = resources.files("deploy") / "scenarios"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(spec: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Loads a scenario from a path or a shipped name.

    Raises:
        ConfigError: when the file does not exist or is invalid.
    """
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        shipped = resources.files("deploy") / "scenarios" / f"{spec}.toml"
        if not shipped.is_file():
            raise ConfigError(f"no scenario {str(spec)!r}: not a file, and not one of the "
                              f"shipped scenarios ({', '.join(builtin_names())})")
        return parse(shipped.read_text(encoding="utf-8"), f"deploy/scenarios/{spec}.toml",
                     overrides)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    return parse(text, str(path), overrides)
