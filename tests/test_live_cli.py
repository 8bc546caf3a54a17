"""``--live`` on the command line: a real ``tfa sim`` process serves the Foxglove WebSocket."""

from __future__ import annotations

import json
import struct
import time
from pathlib import Path

from procs import Proc, free_port
from websockets.sync.client import connect

from deploy.recording import iter_messages


def _recv_json(ws, op: str) -> dict:
    while True:
        frame = ws.recv(timeout=20)
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == op:
                return msg


def test_tfa_sim_live_serves_scene_and_state(tmp_path: Path) -> None:
    port = free_port()
    out = tmp_path / "live.mcap"
    with Proc(["sim", "fig4", "--duration", "20", "--live", str(port), "--quiet",
               "--out", str(out)]) as sim:
        sim.wait_for(r"live view on ws://127\.0\.0\.1:\d+", timeout=60)
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=20) as ws:
            _recv_json(ws, "serverInfo")
            channels: dict[str, dict] = {}
            while not {"/scene", "/world_state"} <= set(channels):
                for ch in _recv_json(ws, "advertise")["channels"]:
                    channels[ch["topic"]] = ch
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": channels["/world_state"]["id"]}]}))
            deadline = time.monotonic() + 20
            states = []
            while len(states) < 3:
                assert time.monotonic() < deadline, "no live world states arrived"
                frame = ws.recv(timeout=20)
                if isinstance(frame, bytes) and frame[0] == 1:
                    sub_id, _ = struct.unpack_from("<IQ", frame, 1)
                    assert sub_id == 7
                    states.append(json.loads(frame[13:]))
        assert len(states[-1]["ids"]) == 3
        # Paced at real time: successive states advance in simulated time.
        assert states[-1]["t"] > states[0]["t"]
        code = sim.stop()
    assert code == 130, sim.output  # Ctrl-C: the documented exit status
    assert "Traceback" not in sim.output
    # Interrupted, the recording is still finished and readable up to where it stopped.
    recorded = list(iter_messages(out, types=["world_state"]))
    assert len(recorded) >= 3
