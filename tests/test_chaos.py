"""The chaos soak, short: each fault once over a recorded ``tfa spawn`` (``tests/chaos.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.chaos import run

pytestmark = pytest.mark.integration


def test_a_short_chaos_soak_keeps_every_invariant(tmp_path: Path) -> None:
    result = run(44, seed=3, every_kind=True, folder=tmp_path)
    print(result.report())
    assert result.ok, result.report()
    done = {f.kind for f in result.faults if not f.note.startswith("skipped")}
    assert {"agent-kill", "agent-stop", "world-kill", "router-kill"} <= done, result.report()
    assert len(result.checks) == 5
