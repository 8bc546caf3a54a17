"""Shared pytest configuration: hypothesis profiles sized for CI, and the agent's compiled
reply reader loaded once before any test starts an agent."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", max_examples=300, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def pytest_configure(config: pytest.Config) -> None:
    """On a fresh clone the first agent process would compile ``agents.kernel.reply`` (about
    15 s here) while a test waits for it to be ready; compiling it once here, in the main
    pytest process (before xdist starts its workers), writes numba's cache instead."""
    if not hasattr(config, "workerinput"):
        from agents.kernel.reply import load
        load()
