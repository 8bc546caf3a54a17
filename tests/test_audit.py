"""``tfa audit``: honest agents pass, a robot with another law is caught.

Synthetic recordings are made the way a swarm makes them: robots sense ground truth with
``world.sensing`` at their own rates (each its own period, with jitter), decide, and move;
every sense exchange and command is written with ``McapRecorder``. The last test records a
real swarm (``tfa world``, ``tfa record``, three ``tfa agent``), one agent started with
another scenario (``--scenario``: half the top speed).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents.controller import Observation, Params, decide
from deploy.analysis.audit import audit_recording
from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder
from protocol.messages import Command, SenseExchange, SenseReply, SenseRequest, WorldState
from tests.swarm_helpers import record_three_agents
from world.scenario import load
from world.sensing import SpatialIndex, sense_one

Law = Callable[[Observation, Params], np.ndarray]
SWARM = "au"


def honest(obs: Observation, params: Params) -> np.ndarray:
    return decide(obs, params)


def wider(obs: Observation, params: Params) -> np.ndarray:
    return decide(obs, replace(params, d_u=params.d_u * 1.3))


def half_speed(obs: Observation, params: Params) -> np.ndarray:
    return 0.5 * decide(obs, params)


def _scenario():
    # Six robots just west of the first obstacle of flock20: TFA, SA_d and repulsion all act.
    return load("flock20", ["scenario.n=6", "swarm.box_center=[33.0, 5.0]",
                            "swarm.box_size=[6.0, 6.0]"])


def make_recording(path: Path, laws: dict[int, Law] | None = None, seconds: float = 3.0,
                   clock_scale: dict[int, float] | None = None, seed: int = 4,
                   with_scenario: bool = True,
                   zero_after: dict[int, float] | None = None) -> dict[int, float]:
    """Writes a synthetic spawn-like recording; returns each robot's true period.

    ``zero_after[i] = f``: at seq 7 robot ``i``'s reply is recorded but its command is zero,
    published ``f`` periods after the request (f >= 0.5: the agent's hold for a late reply).
    """
    scen = _scenario()
    rng = np.random.default_rng(seed)
    n = scen.n
    pos = np.asarray(scen.swarm.box_center) + rng.uniform(-3, 3, (n, 2))
    vel = np.zeros((n, 2))
    period = {i: 0.1 * (1 + 0.1 * (2 * rng.random() - 1)) for i in range(n)}
    due = {i: rng.random() * period[i] for i in range(n)}
    seq = dict.fromkeys(range(n), 0)
    geometry = scen.geometry()
    discs, target = geometry.obstacles, geometry.target
    laws = laws or {}
    scale = clock_scale or {}
    dt = 0.01
    with McapRecorder(path) as rec:
        if with_scenario:
            rec.scenario(scen.to_toml(), scen.name, 1)
        for step in range(int(seconds / dt)):
            t = step * dt
            log = round(t * 1e9)
            index = SpatialIndex(pos)
            for i in range(n):
                if t < due[i]:
                    continue
                seq[i] += 1
                k = seq[i]
                agent_t = 100.0 + i + (k * period[i] + 0.01 * rng.random()) * scale.get(i, 1.0)
                due[i] += period[i]
                if i == 0 and k == 5:  # the world did not answer: the agent holds still
                    rec.write(f"tfa/{SWARM}/cmd/{i}", "command",
                              Command(id=i, seq=k, t=agent_t, vel=(0.0, 0.0)).encode(), log + 2)
                    vel[i] = 0.0
                    continue
                nb, ob, tg = sense_one(index, i, scen.swarm.sr, discs, target)
                reply = SenseReply(id=i, seq=k, t=t, neighbours=nb, obstacles=ob,
                                   target=(float(tg[0]), float(tg[1])))
                ex = SenseExchange(request=SenseRequest(id=i, seq=k, t=agent_t), reply=reply)
                rec.write(f"tfa/{SWARM}/world/served/{i}", "sense_exchange", ex.encode(), log + 1)
                if k == 7 and i in (zero_after or {}):
                    late = agent_t + (zero_after or {})[i] * period[i]
                    rec.write(f"tfa/{SWARM}/cmd/{i}", "command",
                              Command(id=i, seq=k, t=late, vel=(0.0, 0.0)).encode(), log + 2)
                    vel[i] = 0.0
                    continue
                obs = Observation(neighbours=nb, obstacles=ob, target=np.asarray(reply.target))
                v = laws.get(i, honest)(obs, scen.params(period=period[i]))
                rec.write(f"tfa/{SWARM}/cmd/{i}", "command",
                          Command(id=i, seq=k, t=agent_t, vel=(float(v[0]), float(v[1]))).encode(),
                          log + 2)
                vel[i] = v
            pos = pos + vel * dt
            if step % 10 == 0:
                rec.write(f"tfa/{SWARM}/world/state", "world_state",
                          WorldState(t=t, tick=step, ids=np.arange(n), pos=pos, vel=vel,
                                     alive=np.ones(n, bool)).encode(), log)
    return period


def test_honest_agents_pass_with_estimated_periods(tmp_path: Path) -> None:
    path = tmp_path / "honest.mcap"
    periods = make_recording(path)
    result = audit_recording(str(path))
    assert result.ok
    assert [r.robot for r in result.robots] == list(range(6))
    for r in result.robots:
        assert r.pairs >= 25 and r.worst <= 1e-8  # 1e-4 is the tolerance
        assert r.period == pytest.approx(periods[r.robot], rel=0.05)
    assert [r.unpaired for r in result.robots] == [1, 0, 0, 0, 0, 0]


def test_a_hold_after_a_late_reply_is_counted_and_a_quick_zero_is_judged(tmp_path: Path) -> None:
    # Robot 1 waited 0.6 of a period (past the default sense timeout, half a period) and held:
    # the world's late answer is recorded, but the hold is not judged against it.
    path = tmp_path / "late.mcap"
    make_recording(path, zero_after={1: 0.6})
    result = audit_recording(str(path))
    assert result.ok, result.deviating
    assert [r.unpaired for r in result.robots] == [1, 1, 0, 0, 0, 0]
    # The same zero command 0.1 of a period after its request is no hold: it deviates.
    make_recording(path, zero_after={1: 0.1})
    result = audit_recording(str(path))
    assert [(r.robot, r.bad, r.first_bad_seq) for r in result.deviating] == [(1, 1, 7)]


def test_period_estimate_off_by_ten_percent_still_passes(tmp_path: Path) -> None:
    path = tmp_path / "clock.mcap"
    make_recording(path, clock_scale={2: 1.1, 3: 0.9})  # agents 2, 3: command times stretched
    result = audit_recording(str(path))
    assert result.ok, [r for r in result.robots if not r.ok]


@pytest.mark.parametrize("law", [wider, half_speed])
def test_a_robot_with_another_law_is_flagged(tmp_path: Path, law: Law,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.mcap"
    make_recording(path, laws={3: law})
    result = audit_recording(str(path))
    assert [r.robot for r in result.deviating] == [3]
    bad = result.deviating[0]
    assert bad.worst > 1e-2 and bad.bad > bad.pairs // 2
    out_json = tmp_path / "audit.json"
    assert main(["audit", str(path), "--json", str(out_json)]) == 1
    out = capsys.readouterr().out
    assert "DEVIATES" in out and "1 robot(s) deviate: 3" in out
    rows = json.loads(out_json.read_text())
    assert [row["robot"] for row in rows if not row["ok"]] == [3]


def test_cli_exit_0_and_user_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.mcap"
    make_recording(good, seconds=1.0)
    assert main(["audit", str(good)]) == 0
    assert "every robot follows the law" in capsys.readouterr().out
    states_only = tmp_path / "sim.mcap"
    with McapRecorder(states_only) as rec:
        rec.scenario(_scenario().to_toml(), "x", 1)
        rec.write(f"tfa/{SWARM}/world/state", "world_state",
                  WorldState(t=0.0, tick=0, ids=np.arange(1), pos=np.zeros((1, 2)),
                             vel=np.zeros((1, 2)), alive=np.ones(1, bool)).encode(), 0)
    noscen = tmp_path / "noscen.mcap"
    make_recording(noscen, seconds=0.5, with_scenario=False)
    text = tmp_path / "t.mcap"
    text.write_text("hello")
    for argv, needle in [([str(states_only)], "no sense-exchange/command pairs"),
                         ([str(noscen)], "no scenario metadata"),
                         ([str(text)], "not an MCAP file"),
                         ([str(tmp_path / "missing.mcap")], "does not exist"),
                         ([str(good), "--tol", "-1"], "--tol"),
                         ([str(good), "--slack", "0.5"], "--slack")]:
        assert main(["audit", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err


@pytest.mark.integration
def test_real_swarm_with_one_agent_on_another_law(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """World, recorder and three real agents; agent 2 runs with half the top speed."""
    out = tmp_path / "run.mcap"
    other = tmp_path / "other.toml"
    other.write_text(load("flock20", ["control.v_max=1.0"]).to_toml())
    record_three_agents(out, SWARM, other, 15)
    result = audit_recording(str(out))
    assert [r.robot for r in result.deviating] == [2], result.robots
    assert all(r.pairs >= 10 for r in result.robots)
    assert main(["audit", str(out)]) == 1
    assert "1 robot(s) deviate: 2" in capsys.readouterr().out
