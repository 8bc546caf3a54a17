"""``--live``: real ``tfa sim`` and ``tfa spawn`` processes serve the Foxglove WebSocket, to our
minimal client and to ``@foxglove/ws-protocol``'s ``FoxgloveClient`` as shipped (subprotocol
``foxglove.websocket.v1``, ``tests/node/ws_client.js``)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from websockets.sync.client import connect

from deploy.recording.mcap_io import iter_messages
from tests.foreign import run_node
from tests.procs import Proc, free_port
from tests.ws_client import advertised, message_data, recv_json


def live_states(port: int, count: int, timeout: float = 30.0) -> tuple[set[str], list[dict]]:
    """Connects as a Foxglove client; returns the advertised topics and ``count`` world states."""
    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                 open_timeout=20) as ws:
        recv_json(ws, "serverInfo")
        channels = advertised(ws, {"/scene", "/world_state"})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 7, "channelId": channels["/world_state"]["id"]}]}))
        deadline = time.monotonic() + timeout
        states: list[dict] = []
        while len(states) < count:
            assert time.monotonic() < deadline, f"only {len(states)} live world states arrived"
            frame = ws.recv(timeout=timeout)
            if (data := message_data(frame)) is not None:
                assert data[0] == 7
                states.append(json.loads(data[1]))
    return set(channels), states


def test_tfa_sim_live_serves_scene_and_state(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "live.mcap"
    with Proc(["sim", "fig4", "--duration", "20", "--live", str(port), "--quiet",
               "--out", str(out)]) as sim:
        sim.wait_for(r"live view on ws://127\.0\.0\.1:\d+", timeout=60)
        topics, states = live_states(port, 3)
        assert {"/scene", "/world_state"} <= topics
        assert [r["id"] for r in states[-1]["robots"]] == [0, 1, 2]
        assert states[-1]["t"] > states[0]["t"]  # paced: simulated time moves on
        code = sim.stop()
    assert code == 130, sim.output  # Ctrl-C: the documented exit status
    assert "Traceback" not in sim.output
    # Interrupted, the recording is still finished and readable up to where it stopped.
    assert len(list(iter_messages(out, types=["world_state"]))) >= 3


def test_tfa_spawn_live_serves_the_running_swarm(tmp_path: Path) -> None:
    port, live = free_port(), free_port()
    with Proc(["spawn", "fig5", "--n", "3", "--duration", "60", "--port", str(port),
               "--live", str(live)]) as spawn:
        spawn.wait_for(rf"spawn: live view on ws://127\.0\.0\.1:{live} ", timeout=90)
        spawn.wait_for(r"spawn: t=", timeout=90)  # the first status line: everything is up
        topics, states = live_states(live, 3)
        assert {"/scene", "/world_state"} <= topics
        assert sorted(r["id"] for r in states[-1]["robots"]) == [0, 1, 2]
        assert states[-1]["t"] > states[0]["t"]
        code = spawn.stop(timeout=60)
    assert code == 0, spawn.output
    assert "all exited with code 0" in spawn.output


def test_ws_protocol_client_watches_a_sim_that_waits_for_it(tmp_path: Path) -> None:
    """``--live-wait``: the run starts once a viewer subscribes, so it sees world time 0."""
    port = free_port()
    out = tmp_path / "wait.mcap"
    with Proc(["sim", "fig4", "--duration", "3", "--live", str(port), "--live-wait",
               "--quiet", "--out", str(out)]) as sim:
        sim.wait_for(rf"live view on ws://127\.0\.0\.1:{port} .*starts once a viewer "
                     r"subscribes", timeout=60)
        viewer = run_node(Path(__file__).parent / "node" / "ws_client.js",
                          f"ws://127.0.0.1:{port}", "5")
        assert viewer.returncode == 0, viewer.stderr
        assert sim.wait(60) == 0, sim.output
    got = json.loads(viewer.stdout.strip().splitlines()[-1])
    assert got["protocol"] == "foxglove.websocket.v1"  # the legacy name, as the client asked
    assert {"/scene", "/world_state"} <= set(got["topics"])
    assert got["first"]["t"] == 0.0 and got["first"]["tick"] == 0
    assert [r["id"] for r in got["first"]["robots"]] == [0, 1, 2]
    assert got["last"]["t"] > 0.0
    assert len(list(iter_messages(out, types=["world_state"]))) == 31
