"""The control parameters of one robot (``Params``) and the names of the law's options.

Rules:
1. A frozen dataclass checked on construction; no clock, no RNG, no I/O. ``agents.controller``
   re-exports everything here, so ``from agents.controller import Params`` keeps working.
2. The meaning of each option is written in ``agents.controller`` (the law) and
   ``agents.safety`` (the safety step).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents.safety import SAFETY_METHODS, Safety
from agents.tfa import IRREGULAR_RULES, IrregularRule

Mode = Literal["aggregate", "flock"]
SpeedModel = Literal["constant", "proportional"]
MODES: tuple[str, ...] = ("aggregate", "flock")
#: Default distance of the flocking virtual point, in units of d_u (module docstring).
VIRTUAL_FACTOR = 1.9
SPEED_MODELS: tuple[str, ...] = ("constant", "proportional")
Arrival = Literal["paper", "settle"]
ARRIVALS: tuple[str, ...] = ("paper", "settle")


@dataclass(frozen=True)
class Params:
    """Control parameters of one robot.

    Attributes:
        d_u: Desired side length of the triangles, units (> 0).
        mode: ``"aggregate"`` or ``"flock"``.
        speed_model: ``"constant"`` or ``"proportional"``.
        v_max: Top (and, for ``constant``, cruise) speed, units/s.
        gain: Proportional gain k of ``proportional``, 1/s.
        period: The control period in s: how long a command is held. Caps speed at |p_g|/period.
        margin: Obstacle safety margin d of Eq. (1), units.
        virtual_distance: Distance of the virtual s1 in flocking, units; None means
            ``VIRTUAL_FACTOR`` · d_u (see the module docstring).
        irregular_rule: Which sides trigger the centroid; see ``agents.tfa``.
        radius: Body radius, units (>= 0; 0 = the paper's points).
        safety: ``"off"`` (the paper) or ``"barrier"`` (``agents.safety``).
        safety_gain: γ of the barrier constraints, 1/s (> 0; γ·period <= 1 for the guarantee).
        safety_margin: Distance kept beyond touching, units (>= 0): centres stay
            2·radius + margin apart, and radius + margin from an obstacle.
        arrival: ``"paper"`` or ``"settle"`` (module docstring).
        rest_tolerance: ``settle`` holds a robot whose |p_g| <= rest_tolerance·d_u (>= 0).
    """

    d_u: float
    mode: Mode = "aggregate"
    speed_model: SpeedModel = "constant"
    v_max: float = 1.0
    gain: float = 1.0
    period: float = 0.1
    margin: float = 3.0
    virtual_distance: float | None = None
    irregular_rule: IrregularRule = "any_side"
    radius: float = 0.0
    safety: Safety = "off"
    safety_gain: float = 5.0
    safety_margin: float = 0.0
    arrival: Arrival = "paper"
    rest_tolerance: float = 0.04

    def __post_init__(self) -> None:
        for name in ("d_u", "v_max", "gain", "period", "margin", "safety_gain"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        vd = self.virtual_distance
        if vd is not None and not (np.isfinite(vd) and vd > 0):
            raise ValueError(f"virtual_distance must be > 0 or None, got {vd!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.speed_model not in SPEED_MODELS:
            raise ValueError(f"speed_model must be one of {SPEED_MODELS}, got {self.speed_model!r}")
        if self.irregular_rule not in IRREGULAR_RULES:
            raise ValueError(f"irregular_rule must be one of {IRREGULAR_RULES}")
        for name in ("radius", "safety_margin", "rest_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.safety not in SAFETY_METHODS:
            raise ValueError(f"safety must be one of {SAFETY_METHODS}, got {self.safety!r}")
        if self.arrival not in ARRIVALS:
            raise ValueError(f"arrival must be one of {ARRIVALS}, got {self.arrival!r}")

    @property
    def flock_distance(self) -> float:
        if self.virtual_distance is None:
            return VIRTUAL_FACTOR * self.d_u
        return float(self.virtual_distance)
