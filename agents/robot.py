"""What one robot process is configured with, apart from its transport.

Rules:
1. Plain frozen data: no clock, no RNG, no I/O. The agent process reads it; the command that
   starts the process makes it from a scenario (``world.scenario.Scenario.robot_config``), so
   ``agents/`` never imports the scenario model that lives above it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.controller import Params
from agents.laws import Controller


@dataclass(frozen=True)
class RobotConfig:
    """What one robot takes from its scenario: the law's parameters and its clock.

    Attributes:
        params: The control parameters; ``period`` is replaced by the robot's own period.
        rate_hz: Nominal control rate, Hz (``runtime.agent_rate_hz``).
        rate_spread: Relative spread of the per-robot rate (``runtime.rate_spread``).
        jitter: Relative jitter of each tick (``runtime.jitter``).
        law: The control law's name (``agents.laws.LAWS``, ``control.law``).
        gains: The law's own constants (``agents.laws.Controller.gains``), or None.
    """

    params: Params
    rate_hz: float
    rate_spread: float
    jitter: float
    law: str = "tfa"
    gains: Any = None

    def controller(self, period: float) -> Controller:
        """The law this robot runs, with its own control period ``period`` (s)."""
        return Controller(law=self.law, params=self.params, gains=self.gains).with_period(period)


#: Turns the world's scenario text (``WorldInfo.scenario``) and a label for error messages
#: into a ``RobotConfig``; given by the command that starts the agent, which knows the
#: scenario model (this layer does not). Raises ``ConfigError`` on an invalid scenario.
ConfigReader = Callable[[str, str], RobotConfig]
