"""The supervisor's pure decisions (``deploy.launch.supervise``): restart delays with backoff,
and a restarted router's clients awaited; no processes (``tests/test_spawn_supervision.py``
runs the real ones)."""

from __future__ import annotations

import pytest

from deploy.launch.supervise import Backoff, Supervisor


def test_backoff_doubles_to_its_cap_and_resets_after_a_stable_run() -> None:
    sup = Supervisor("restart", Backoff(first=0.5, cap=2.0, stable=10.0))
    sup.agent_started(3, 0.0)
    delays = []
    for k in range(5):
        now = 1.0 + 5 * k
        line = sup.agent_exited(3, -9, now)
        delays.append(float(line.rsplit(" in ", 1)[1].split()[0]))
        assert sup.due(now) == []
        due = now + delays[-1]
        assert sup.due(due) == [3] and sup.due(due) == []
        sup.agent_started(3, due)
    assert delays == [0.5, 1.0, 2.0, 2.0, 2.0]
    sup.agent_exited(3, 1, 100.0)  # up for 70 s: a new row
    assert sup.due(100.5) == [3]
    assert sup.summary() == "agent_exits=6 restarts=5 down=1"
    with pytest.raises(ValueError):
        Supervisor("ignore")


def test_the_router_is_restarted_with_backoff_and_its_clients_are_awaited() -> None:
    sup = Supervisor("continue", Backoff(first=0.5, cap=2.0, stable=10.0))
    sup.router_started(0.0)  # the first start: nothing is awaited, nothing counted
    assert (sup.awaiting, sup.router_restarts, sup.summary()) == (
        None, 0, "agent_exits=0 restarts=0 down=0")
    line = sup.router_exited(-9, 20.0)
    assert line.endswith("restarting it on the same endpoint with the same credentials in 0.5 s")
    assert sup.summary().endswith("router_restarts=0 router=down")
    assert not sup.router_due(20.4) and sup.router_due(20.5) and not sup.router_due(21.0)
    # a start that fails waits the next delay of the row; so does a quick exit after a start
    assert sup.router_failed("port in use", 20.6).endswith("trying again in 1.0 s")
    assert not sup.router_due(21.5) and sup.router_due(21.6)
    sup.router_started(21.6)
    assert (sup.router_restarts, sup.awaiting, sup.router_down) == (1, 21.6, False)
    assert sup.clients_back(True, 2, 3, 22.0) is None     # an agent's token is not back yet
    assert sup.clients_back(False, 3, 3, 22.0) is None    # nor the world's
    assert sup.clients_back(True, 3, 3, 22.1) == (
        "router: the world and 3 agents are back, 0.5 s after its restart")
    assert sup.clients_back(True, 3, 3, 22.2) is None     # said once
    assert sup.router_exited(-9, 23.0).endswith(" in 2.0 s")  # up 1.4 s: the row goes on
    assert sup.router_due(25.0)
    sup.router_started(25.0)
    assert sup.router_exited(1, 40.0).endswith(" in 0.5 s")  # up 15 s: a new row
    assert sup.summary() == "agent_exits=0 restarts=0 down=0 router_restarts=2 router=down"
    assert sup.clients_back(True, 3, 3, 40.1) is None     # awaited only after a restart
