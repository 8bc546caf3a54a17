"""The scenario file's schema: one frozen dataclass per TOML table, its checks in its fields.

Rules:
1. Each section class below is the only description of its table: a field is a key, its
   ``check`` (in the field's metadata) validates and normalises the TOML value, and a field
   without a default is required. ``SECTIONS`` lists the tables; ``schema()`` is what the
   loader and ``--set`` read, so a key cannot be known to one and not the other.
2. Checks raise ``ValueError`` with what is wrong; the loader adds the file and the key.
3. No I/O, no randomness.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from agents.controller import ARRIVALS, MODES, SPEED_MODELS, Arrival, Mode, SpeedModel
from agents.laws import LAW_NAMES
from agents.laws.olfati_saber import OlfatiSaberGains
from agents.laws.reynolds import ReynoldsGains
from agents.safety import SAFETY_METHODS, Safety
from agents.tfa import IRREGULAR_RULES, IrregularRule

Check = Callable[[Any], Any]
#: Marks a key a file must give.
REQUIRED: Any = MISSING


def _number(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
            integer: bool = False) -> Check:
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


def _choice(options: Iterable[str]) -> Check:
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


def _optional(check: Check) -> Check:
    return lambda value: None if value is None else check(value)


POSITIVE = _number(0.0, open_lo=True)


def key(check: Check, default: Any = REQUIRED) -> Any:
    """A section field: ``check`` validates the TOML value; no default means required."""
    return field(default=default, metadata={"check": check})


@dataclass(frozen=True, kw_only=True)
class ScenarioSection:
    """``[scenario]``: what runs and for how long."""

    name: str = key(_text)
    description: str = key(_text, "")
    mode: Mode = key(_choice(MODES))
    n: int = key(_number(1, 1_000_000, integer=True))
    duration: float = key(POSITIVE)          # s
    dt: float = key(_number(0.0, 10.0, open_lo=True))  # s, the physics tick
    seed: int = key(_number(0, 2**32 - 1, integer=True), 0)


@dataclass(frozen=True, kw_only=True)
class SwarmSection:
    """``[swarm]``: sensing, the lattice distance and where robots start (units)."""

    sr: float = key(POSITIVE)
    d_u: float = key(POSITIVE)
    start: str = key(_choice(("box", "positions")), "box")
    box_center: tuple[float, float] = key(_vec2, (0.0, 0.0))
    box_size: tuple[float, float] = key(_vec2)
    positions: tuple[tuple[float, float], ...] | None = key(_optional(_points), None)


@dataclass(frozen=True, kw_only=True)
class ControlSection:
    """``[control]``: the law's parameters (``agents.controller.Params``).

    ``law`` picks the control law (``agents.laws.LAWS``); the baselines read their own
    constants from ``[olfati_saber]`` or ``[reynolds]``.
    """

    law: str = key(_choice(LAW_NAMES), "tfa")
    speed_model: SpeedModel = key(_choice(SPEED_MODELS), "constant")
    v_max: float = key(POSITIVE, 1.0)        # units/s
    gain: float = key(POSITIVE, 1.0)         # 1/s
    margin: float = key(POSITIVE, 3.0)       # units
    virtual_distance: float | None = key(_optional(POSITIVE), None)  # units
    irregular_rule: IrregularRule = key(_choice(IRREGULAR_RULES), "any_side")
    safety: Safety = key(_choice(SAFETY_METHODS), "off")   # "off" = the paper
    safety_gain: float = key(POSITIVE, 5.0)  # 1/s, γ of agents.safety; γ·dt <= 1
    safety_margin: float = key(_number(0.0), 0.0)  # units kept beyond touching
    arrival: Arrival = key(_choice(ARRIVALS), "paper")  # "paper" or "settle"
    rest_tolerance: float = key(_number(0.0, 0.5), 0.04)  # settle: hold if |p_g| <= this·d_u


@dataclass(frozen=True, kw_only=True)
class BodySection:
    """``[body]``: the robots' bodies, discs of ``radius`` units (0 = the paper's points)."""

    radius: float = key(_number(0.0), 0.0)


@dataclass(frozen=True, kw_only=True)
class TargetSection:
    """``[target]``: the flocking target (world frame, units)."""

    position: tuple[float, float] = key(_vec2)
    reach_radius: float = key(POSITIVE, 5.0)


@dataclass(frozen=True, kw_only=True)
class BatchSection:
    """``[batch]``: the batch simulator's own settings."""

    update_fraction: float = key(_number(0.0, 1.0, open_lo=True), 1.0)
    #: ``"sync"``: every robot decides every tick; ``"processes"``: each robot on its agent's
    #: seeded clock ([runtime]), with zero-order hold and the watchdog (``world.twin``).
    timing: str = key(_choice(("sync", "processes")), "sync")
    delay: float = key(_number(0.0, 10.0), 0.0)  # s, sense-to-command (timing = "processes")
    # "auto": the compiled law (world.kernel) when it implements the scenario's law, else the
    # numpy law; "numpy" / "compiled" force one (compiled fails on a law it lacks).
    kernel: str = key(_choice(("auto", "numpy", "compiled")), "auto")


@dataclass(frozen=True, kw_only=True)
class RuntimeSection:
    """``[runtime]``: the processes' clocks and the world's rules for them."""

    agent_rate_hz: float = key(_number(0.1, 1000.0), 10.0)
    rate_spread: float = key(_number(0.0, 0.5), 0.1)
    jitter: float = key(_number(0.0, 0.5), 0.1)
    state_rate_hz: float = key(_number(0.1, 1000.0), 10.0)
    watchdog: float = key(POSITIVE, 0.5)     # s
    dead_body: str = key(_choice(("stay", "remove")), "stay")
    # The world's first physics tick: 0, or a snapshot's tick, so that world time (tick * dt)
    # goes on from the snapshot when a world resumes from one (``world.snapshot``).
    start_tick: int = key(_number(0, 2**53, integer=True), 0)


@dataclass(frozen=True, kw_only=True)
class SensorSection:
    """``[sensor]``: the sensor model (``world.sensor_model``)."""

    noise_std: float = key(_number(0.0), 0.0)  # units
    dropout: float = key(_number(0.0, 1.0), 0.0)
    compass_bias_deg: float = key(_number(-180.0, 180.0), 0.0)


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """One ``[[obstacles]]`` entry: a closed disc, world frame, units."""

    center: tuple[float, float] = key(_vec2)
    radius: float = key(POSITIVE)


_LENGTH = _optional(POSITIVE)
_GAIN = _number(0.0)
_UNIT = _number(0.0, 1.0)


@dataclass(frozen=True, kw_only=True)
class OlfatiSaberSection:
    """``[olfati_saber]``: ``agents.laws.olfati_saber.OlfatiSaberGains``, defaults from there."""

    d: float | None = key(_LENGTH, OlfatiSaberGains.d)
    r: float | None = key(_LENGTH, OlfatiSaberGains.r)
    kappa: float = key(_number(1.0, open_lo=True), OlfatiSaberGains.kappa)
    d_obstacle: float | None = key(_LENGTH, OlfatiSaberGains.d_obstacle)
    epsilon: float = key(POSITIVE, OlfatiSaberGains.epsilon)
    a: float = key(POSITIVE, OlfatiSaberGains.a)
    b: float = key(POSITIVE, OlfatiSaberGains.b)
    h_alpha: float = key(_UNIT, OlfatiSaberGains.h_alpha)
    h_beta: float = key(_UNIT, OlfatiSaberGains.h_beta)
    c1_alpha: float = key(_GAIN, OlfatiSaberGains.c1_alpha)
    c1_beta: float = key(_GAIN, OlfatiSaberGains.c1_beta)
    c1_gamma: float = key(_GAIN, OlfatiSaberGains.c1_gamma)


@dataclass(frozen=True, kw_only=True)
class ReynoldsSection:
    """``[reynolds]``: ``agents.laws.reynolds.ReynoldsGains``, defaults from there."""

    r_separation: float | None = key(_LENGTH, ReynoldsGains.r_separation)
    r_neighbour: float | None = key(_LENGTH, ReynoldsGains.r_neighbour)
    w_separation: float = key(_GAIN, ReynoldsGains.w_separation)
    w_alignment: float = key(_GAIN, ReynoldsGains.w_alignment)
    w_cohesion: float = key(_GAIN, ReynoldsGains.w_cohesion)
    w_seek: float = key(_GAIN, ReynoldsGains.w_seek)
    w_avoid: float = key(_GAIN, ReynoldsGains.w_avoid)
    max_accel: float | None = key(_LENGTH, ReynoldsGains.max_accel)
    slowing_radius: float | None = key(_LENGTH, ReynoldsGains.slowing_radius)


#: Table name -> section class, in file order.
SECTIONS: dict[str, type] = {
    "scenario": ScenarioSection,
    "swarm": SwarmSection,
    "control": ControlSection,
    "body": BodySection,
    "target": TargetSection,
    "batch": BatchSection,
    "runtime": RuntimeSection,
    "sensor": SensorSection,
    "olfati_saber": OlfatiSaberSection,
    "reynolds": ReynoldsSection,
}
#: Tables a file may leave out (their defaults apply; ``[target]`` is then absent).
OPTIONAL_SECTIONS = ("target", "batch", "runtime", "sensor", "control", "body", "olfati_saber",
                     "reynolds")


def schema(cls: type) -> dict[str, tuple[Check, Any]]:
    """Key -> ``(check, default)`` of a section class; the default is ``REQUIRED`` if none."""
    return {f.name: (f.metadata["check"], f.default) for f in fields(cls)}
