"""Scenarios: the strict TOML model every layer above ``agents/`` reads.

``schema`` holds one frozen dataclass per table with its checks, ``model`` the validated
``Scenario`` and its ``Geometry``, ``load`` the parser, the shipped names and ``--set``. The
shipped files are in ``world/scenario/shipped/``.
"""

from world.scenario.load import SHIPPED, builtin_names, load, parse
from world.scenario.model import Geometry, Scenario, to_toml
from world.scenario.schema import Obstacle

__all__ = ["SHIPPED", "Geometry", "Obstacle", "Scenario", "builtin_names", "load", "parse",
           "to_toml"]
