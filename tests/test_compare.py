"""``control.law`` in scenarios, ``tfa compare``, and ``tfa audit`` on a baseline.

The last two tests start real processes: ``tfa world flock20 --set
control.law=olfati_saber``, ``tfa record`` and three ``tfa agent`` (which read the law from the
world's scenario and ask for version-2 replies), agent 2 on Reynolds instead (``--scenario``),
whose audit names robot 2 alone; and ``tfa spawn`` of a scenario file whose ``control.law`` is
Olfati-Saber (spawn takes no ``--set`` yet), whose audit passes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deploy.analysis.audit import audit_recording
from deploy.cli import main
from deploy.recording.mcap_io import iter_messages
from protocol.errors import ConfigError
from protocol.messages import SenseExchange
from tests.procs import Proc, free_port
from tests.swarm_helpers import leftovers, record_three_agents
from world.scenario import load

SWARM = "lawcmp"


def test_control_law_defaults_to_tfa_and_bad_values_name_the_file_and_key() -> None:
    assert load("fig6").control.law == "tfa"
    assert load("fig6", ['control.law="olfati_saber"']).controller().gains.kappa == 1.2
    scen = load("fig6", ['control.law="reynolds"', "reynolds.w_seek=2.5"])
    assert scen.robot_config().gains.w_seek == 2.5 and scen.robot_config().law == "reynolds"
    with pytest.raises(ConfigError, match=r"fig6.toml: control.law must be one of 'tfa', "):
        load("fig6", ['control.law="boids"'])
    with pytest.raises(ConfigError, match=r"unknown key olfati_saber\.gamma"):
        load("fig6", ["olfati_saber.gamma=1"])
    with pytest.raises(ConfigError, match=r"olfati_saber.h_beta must be <= 1.0"):
        load("fig6", ["olfati_saber.h_beta=2"])
    text = load("fig6", ['control.law="olfati_saber"', "olfati_saber.c1_gamma=9.0"]).to_toml()
    assert "[olfati_saber]" in text and 'law = "olfati_saber"' in text


def test_a_baseline_is_refused_where_the_batch_simulator_runs_tfa_only() -> None:
    from world.batch import simulate

    for extra in ("sensor.noise_std=0.1", 'batch.timing="processes"'):
        scen = load("fig5", ['control.law="reynolds"', extra])
        with pytest.raises(ConfigError, match=r"control.law = 'reynolds' cannot be applied by "
                                              r"the batch simulator"):
            simulate(scen, 0, duration=1.0)


def test_compare_prints_one_row_per_law_json_and_png(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "laws.png"
    args = ["compare", "fig5", "--laws", "tfa", "olfati_saber", "reynolds", "--seeds", "2",
            "--duration", "4"]
    assert main([*args, "--json", "--png", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert list(doc["laws"]) == ["tfa", "olfati_saber", "reynolds"] and doc["seeds"] == [0, 1]
    rows = doc["laws"]
    assert all(len(rows[law]["min_pair"]["values"]) == 2 for law in rows)
    assert all(rows[law]["safety"]["count"] == 2 for law in rows)
    assert rows["tfa"]["final_speed"]["values"] != rows["olfati_saber"]["final_speed"]["values"]
    assert png.stat().st_size > 10_000
    assert main(args) == 0
    table = capsys.readouterr().out
    assert all(law in table for law in ("tfa", "olfati_saber", "reynolds"))
    assert all(m in table for m in ("collisions", "safety", "order", "union", "deviation"))


def test_compare_refuses_an_unknown_law_with_the_known_ones(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", "fig5", "--laws", "tfa", "boids"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["tfa compare: error: unknown law 'boids' (known: tfa, olfati_saber, "
                   "reynolds)"]


def test_real_swarm_runs_olfati_saber_and_the_audit_catches_a_reynolds_agent(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    other = tmp_path / "reynolds.toml"
    other.write_text(load("flock20", ['control.law="reynolds"']).to_toml())
    record_three_agents(out, SWARM, other, 20, ("--set", 'control.law="olfati_saber"'))
    replies = [SenseExchange.decode(m.data).reply
               for m in iter_messages(out, types=("sense_exchange",))]
    assert replies and all(r.version() == 2 and r.neighbour_velocities is not None
                           for r in replies)
    assert any(np.hypot(*r.velocity) > 0 for r in replies if r.velocity is not None)
    result = audit_recording(str(out))
    assert [r.robot for r in result.deviating] == [2], result.robots
    assert all(r.pairs >= 10 for r in result.robots)
    assert max(r.worst for r in result.robots if r.robot != 2) < 1e-6
    assert main(["audit", str(out)]) == 1
    assert "1 robot(s) deviate: 2" in capsys.readouterr().out


def test_spawn_runs_a_baseline_and_the_audit_passes_it(tmp_path: Path) -> None:
    scen = tmp_path / "os.toml"
    scen.write_text(load("flock20", ['control.law="olfati_saber"']).to_toml())
    out, port = tmp_path / "spawn.mcap", free_port()
    with Proc(["spawn", str(scen), "--n", "3", "--duration", "8", "--record", str(out),
               "--port", str(port)]) as spawn:
        spawn.wait_for(r"READY spawn n=3", timeout=60)
        assert spawn.wait(90) == 0, spawn.output
    assert "all exited with code 0" in spawn.output
    assert leftovers(f"127.0.0.1:{port}") == []
    result = audit_recording(str(out))
    assert result.ok and len(result.robots) == 3 and all(r.pairs >= 20 for r in result.robots)
