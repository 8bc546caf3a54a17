"""Scenario files: strict TOML in, a frozen ``Scenario`` out.

Rules:
1. The section classes of ``world.scenario.schema`` are the only description of a scenario
   file; unknown keys, missing required keys and bad values raise ``ConfigError`` naming the
   file, the key and what is wrong.
2. A scenario argument is a path to a ``.toml`` file or the name of a file shipped in
   ``world/scenario/shipped/`` (``fig5`` means ``world/scenario/shipped/fig5.toml``).
3. ``--set section.key=value`` overrides are applied to the raw table before validation, so
   they are checked exactly like the file; values are read as TOML (``2.5``, ``"flock"``,
   ``[1, 2]``), or as a bare string when they are not TOML.
4. No randomness here: the start positions are drawn by the simulator from its seeded generator.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from protocol.errors import ConfigError
from world.scenario.model import Scenario
from world.scenario.schema import (
    OPTIONAL_SECTIONS,
    REQUIRED,
    SECTIONS,
    BatchSection,
    BodySection,
    ControlSection,
    Obstacle,
    OlfatiSaberSection,
    ReynoldsSection,
    RuntimeSection,
    ScenarioSection,
    SensorSection,
    SwarmSection,
    TargetSection,
    schema,
)

T = TypeVar("T")
#: Where the shipped scenarios live, and how error messages name them.
SHIPPED = "world/scenario/shipped"
#: Largest world time a run may start at (``runtime.start_tick * scenario.dt``), s: far below
#: the protocol's limit on times (1e12 s).
MAX_START_TIME = 1e9


def _section(raw: Any, name: str, cls: type[T], where: str) -> T:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: [{name}] must be a table")
    table = schema(cls)
    unknown = sorted(set(raw) - set(table))
    if unknown:
        raise ConfigError(f"{where}: unknown key {name}.{unknown[0]} "
                          f"(known: {', '.join(sorted(table))})")
    values: dict[str, Any] = {}
    for key, (check, default) in table.items():
        if key not in raw:
            if default is REQUIRED:
                raise ConfigError(f"{where}: missing required key {name}.{key}")
            values[key] = default
            continue
        try:
            values[key] = check(raw[key])
        except ValueError as exc:
            raise ConfigError(f"{where}: {name}.{key} {exc}") from None
    return cls(**values)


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
    unknown = sorted(set(raw) - set(SECTIONS) - {"obstacles"})
    if unknown:
        raise ConfigError(f"{source}: unknown table [{unknown[0]}] "
                          f"(known: {', '.join(sorted([*SECTIONS, 'obstacles']))})")
    for name in SECTIONS:
        if name not in raw and name not in OPTIONAL_SECTIONS:
            raise ConfigError(f"{source}: missing required table [{name}]")

    def table(name: str, cls: type[T]) -> T:
        return _section(raw.get(name, {}), name, cls, source)

    # Validated in file order, so the first bad key named is the first a reader meets.
    scenario, swarm = table("scenario", ScenarioSection), table("swarm", SwarmSection)
    control, batch = table("control", ControlSection), table("batch", BatchSection)
    runtime, sensor = table("runtime", RuntimeSection), table("sensor", SensorSection)
    body = table("body", BodySection)
    target = table("target", TargetSection) if "target" in raw else None
    olfati_saber = table("olfati_saber", OlfatiSaberSection)
    reynolds = table("reynolds", ReynoldsSection)
    obstacles_raw = raw.get("obstacles", [])
    if not isinstance(obstacles_raw, list):
        raise ConfigError(f"{source}: obstacles must be an array of tables ([[obstacles]])")
    obstacles = []
    for i, item in enumerate(obstacles_raw):
        obstacles.append(_section(item, f"obstacles[{i}]", Obstacle, source))
    scen = Scenario(source=source, raw=raw, scenario=scenario, swarm=swarm, control=control,
                    batch=batch, runtime=runtime, sensor=sensor, target=target,
                    obstacles=tuple(obstacles), body=body, olfati_saber=olfati_saber,
                    reynolds=reynolds)
    _cross_check(scen)
    return scen


def _cross_check(s: Scenario) -> None:
    where = s.source
    if s.swarm.d_u >= s.swarm.sr:
        raise ConfigError(f"{where}: swarm.d_u ({s.swarm.d_u}) must be less than swarm.sr "
                          f"({s.swarm.sr}), as the paper requires SR > d_u")
    if s.body.radius >= s.swarm.d_u / 2:
        raise ConfigError(f"{where}: body.radius must be < swarm.d_u / 2 ({s.swarm.d_u / 2}), "
                          f"got {s.body.radius}: bodies would touch in the lattice")
    if s.control.safety != "off" and s.control.safety_gain * s.scenario.dt > 1.0:
        raise ConfigError(f"{where}: control.safety_gain times scenario.dt must be <= 1 for the "
                          f"barrier guarantee, got {s.control.safety_gain} * {s.scenario.dt}")
    if s.scenario.mode == "flock" and s.target is None:
        raise ConfigError(f"{where}: scenario.mode = 'flock' needs a [target] table")
    if s.runtime.start_tick * s.scenario.dt > MAX_START_TIME:
        raise ConfigError(f"{where}: runtime.start_tick * scenario.dt is "
                          f"{s.runtime.start_tick * s.scenario.dt:g} s, more than "
                          f"{MAX_START_TIME:g} s of world time")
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
    if section not in SECTIONS or name not in schema(SECTIONS[section]):
        raise ConfigError(f"--set {item!r}: unknown key {section}.{name} for {source}")
    try:
        value = tomllib.loads(f"v = {value_text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    raw.setdefault(section, {})[name] = value


def builtin_names() -> list[str]:
    """Names of the scenarios shipped in ``world/scenario/shipped/``."""
    folder = resources.files("world.scenario") / "shipped"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(spec: str | Path, overrides: Iterable[str] = ()) -> Scenario:
    """Loads a scenario from a path or a shipped name.

    Raises:
        ConfigError: when the file does not exist or is invalid.
    """
    path = Path(spec)
    if path.suffix != ".toml" and not path.exists():
        shipped = resources.files("world.scenario") / "shipped" / f"{spec}.toml"
        if not shipped.is_file():
            raise ConfigError(f"no scenario {str(spec)!r}: not a file, and not one of the "
                              f"shipped scenarios ({', '.join(builtin_names())})")
        return parse(shipped.read_text(encoding="utf-8"), f"{SHIPPED}/{spec}.toml",
                     overrides)
    if not path.is_file():
        raise ConfigError(f"scenario file {str(path)!r} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    return parse(text, str(path), overrides)
