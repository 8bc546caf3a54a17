"""A validated scenario: typed sections, the law's parameters and the arrays of its geometry.

Rules:
1. ``Scenario`` is frozen and holds only validated values (``world.scenario.load`` makes it).
2. ``geometry()`` is the one place obstacles and target become arrays; every runner, view and
   metric reads them from there.
3. No I/O, no randomness: start positions are drawn by the simulator from its seeded generator.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controller import Params
from agents.laws import Controller, OlfatiSaberGains, ReynoldsGains
from agents.robot import RobotConfig
from protocol.errors import ConfigError
from world.scenario.schema import (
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
)


@dataclass(frozen=True, eq=False)
class Geometry:
    """The scenario's static world as arrays (read-only).

    Attributes:
        obstacles: Shape ``(m, 3)``: ``(cx, cy, radius)`` per disc, world frame, units.
        target: Shape ``(2,)``, the flocking target, world frame, units; None without one.
        reach_radius: The target's reach radius, units; None without a target.
    """

    obstacles: NDArray[np.float64]
    target: NDArray[np.float64] | None
    reach_radius: float | None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes:
        source: Where it came from (a path), for error messages.
        raw: The table after overrides, as TOML would hold it (``to_toml`` writes it back).
        scenario, swarm, control, batch, runtime, sensor, body: Validated sections.
        target: The ``[target]`` section, or None when the file has none.
        obstacles: Disc obstacles.
        olfati_saber, reynolds: The baseline laws' tables (their defaults when absent).
    """

    source: str
    raw: dict[str, Any]
    scenario: ScenarioSection
    swarm: SwarmSection
    control: ControlSection
    batch: BatchSection
    runtime: RuntimeSection
    sensor: SensorSection
    target: TargetSection | None
    obstacles: tuple[Obstacle, ...]
    body: BodySection = field(default_factory=BodySection)
    olfati_saber: OlfatiSaberSection = field(default_factory=OlfatiSaberSection)
    reynolds: ReynoldsSection = field(default_factory=ReynoldsSection)

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def n(self) -> int:
        return self.scenario.n

    def params(self, period: float | None = None) -> Params:
        """The control parameters of every robot; ``period`` defaults to the physics tick."""
        c = self.control
        return Params(d_u=self.swarm.d_u, mode=self.scenario.mode, speed_model=c.speed_model,
                      v_max=c.v_max, gain=c.gain, period=period or self.scenario.dt,
                      margin=c.margin, virtual_distance=c.virtual_distance,
                      irregular_rule=c.irregular_rule, radius=self.body.radius,
                      safety=c.safety, safety_gain=c.safety_gain,
                      safety_margin=c.safety_margin, arrival=c.arrival,
                      rest_tolerance=c.rest_tolerance)

    def controller(self, period: float | None = None) -> Controller:
        """The scenario's law (``control.law``) with its parameters and gains."""
        law = self.control.law
        gains: OlfatiSaberGains | ReynoldsGains | None = None
        if law == "olfati_saber":
            gains = OlfatiSaberGains(**asdict(self.olfati_saber))
        elif law == "reynolds":
            gains = ReynoldsGains(**asdict(self.reynolds))
        return Controller(law=law, params=self.params(period), gains=gains)

    def robot_config(self) -> RobotConfig:
        """What one robot process takes from this scenario (``agents.process.RobotConfig``)."""
        rt = self.runtime
        ctl = self.controller()
        return RobotConfig(params=ctl.params, rate_hz=rt.agent_rate_hz,
                           rate_spread=rt.rate_spread, jitter=rt.jitter, law=ctl.law,
                           gains=ctl.gains)

    def geometry(self) -> Geometry:
        """The obstacles and the target as read-only arrays (``Geometry``)."""
        obstacles = np.array([(*o.center, o.radius) for o in self.obstacles],
                             dtype=np.float64).reshape(-1, 3)
        obstacles.setflags(write=False)
        target = None
        if self.target is not None:
            target = np.array(self.target.position, dtype=np.float64)
            target.setflags(write=False)
        return Geometry(obstacles=obstacles, target=target,
                        reach_radius=None if self.target is None else self.target.reach_radius)

    def to_toml(self) -> str:
        """The scenario (with overrides applied) as TOML text; ``parse`` reads it back equal."""
        return to_toml(self.raw)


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
