"""The Foxglove scene of every recording, read back with the plain mcap reader, and the live view.

The scene channel is decoded with the protobuf classes built from the FileDescriptorSet stored
in the file (not with the SDK that wrote it); the neighbour lines are checked against an
independent per-robot selection with ``agents.neighbours.select_pair``.
"""

from __future__ import annotations

import base64
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from hypothesis import given
from hypothesis import strategies as hs
from mcap.reader import make_reader
from websockets.sync.client import connect

from agents.neighbours import select_pair
from deploy.recording.mcap_io import McapRecorder, iter_messages
from deploy.view import scene as fs
from deploy.view import ws_compat
from deploy.view.live import STATE_TOPIC, LiveScene
from protocol.errors import LaunchError
from protocol.messages import WorldState
from tests.ws_client import advertised, message_data, recv_json
from world.scenario import load

STATE_KEY = "tfa/t1/world/state"


def _states(n: int, frames: int, dt: float, seed: int) -> list[WorldState]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(frames):
        pos = rng.uniform(-30.0, 30.0, (n, 2))
        vel = rng.normal(size=(n, 2))
        alive = np.ones(n, bool)
        alive[0] = False
        out.append(WorldState(t=k * dt, tick=k, ids=np.arange(n) + 100, pos=pos, vel=vel,
                              alive=alive))
    return out


def _message_class(schema_name: str, fds_bytes: bytes):
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_bytes)
    pool = descriptor_pool.DescriptorPool()
    for file in fds.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def _expected_edges(pos: np.ndarray, sr: float, target: np.ndarray) -> set[tuple[int, int]]:
    """Per robot, the flocking selection (SA_d toward the target) done the slow way."""
    edges: set[tuple[int, int]] = set()
    for i in range(len(pos)):
        rel = pos - pos[i]
        near = [j for j in range(len(pos)) if j != i and math.hypot(*rel[j]) <= sr]
        u = (target - pos[i]) / np.linalg.norm(target - pos[i])
        ahead = [j for j in near if float(rel[j] @ u) > 0.0]
        if len(ahead) == 1:
            edges.add(tuple(sorted((i, ahead[0]))))
        elif len(ahead) >= 2:
            a, b = select_pair(rel[ahead])
            s1, s2 = ahead[a], ahead[b]
            edges |= {tuple(sorted(p)) for p in ((i, s1), (i, s2), (s1, s2))}
    return edges


def _record(path: Path, states: list[WorldState], dt: float, scenario_toml: str | None,
            **kwargs: object) -> McapRecorder:
    with McapRecorder(path, **kwargs) as rec:  # type: ignore[arg-type]
        if scenario_toml is not None:
            rec.scenario(scenario_toml, "flock20", 1)
        for k, st in enumerate(states):
            rec.write(STATE_KEY, "world_state", st.encode(), log_time=round(k * dt * 1e9))
    return rec


def test_scene_channel_decodes_with_its_declared_schema(tmp_path: Path) -> None:
    scen = load("flock20")
    dt = 0.04  # 25 Hz of states: the scene must come at most every 0.1 s
    states = _states(30, 26, dt, seed=3)
    path = tmp_path / "run.mcap"
    rec = _record(path, states, dt, scen.to_toml())
    assert rec.scene_off is None

    scenes: list[tuple[int, bytes]] = []
    raw: list[bytes] = []
    typed: list[dict] = []
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic == fs.SCENE_TOPIC:
                assert channel.message_encoding == "protobuf"
                assert schema is not None and schema.name == "foxglove.SceneUpdate"
                assert schema.encoding == "protobuf"
                cls = _message_class(schema.name, schema.data)
                scenes.append((message.log_time, message.data))
            elif channel.topic == STATE_TOPIC:  # the JSON world state (json_channels)
                assert channel.message_encoding == "json"
                assert schema is not None and schema.encoding == "jsonschema"
                assert json.loads(schema.data)["title"] == "tfa.WorldState"
                typed.append(json.loads(message.data))
            else:
                assert channel.message_encoding == "msgpack"
                assert channel.metadata["tfa_type"] == "world_state"
                raw.append(message.data)
    # The msgpack channel is exactly what was written.
    assert raw == [st.encode() for st in states]
    # And every state, decoded, as JSON: robot i's position and velocity by id.
    assert len(typed) == len(states)
    for got, st in zip(typed, states, strict=True):
        assert (got["t"], got["tick"], got["n"]) == (st.t, st.tick, len(st.ids))
        assert [r["id"] for r in got["robots"]] == st.ids.tolist()
        np.testing.assert_array_equal([[r["x"], r["y"]] for r in got["robots"]], st.pos)
        np.testing.assert_array_equal([[r["vx"], r["vy"]] for r in got["robots"]], st.vel)
        assert [r["alive"] for r in got["robots"]] == st.alive.tolist()
    # Rate limit: 1 s of log time at 25 Hz: one scene per 0.1 s slot, the first state of each.
    times = [t for t, _ in scenes]
    slots = [t // 100_000_000 for t in times]
    assert len(times) == rec.scene_count == 11
    assert slots == list(range(11))
    assert times == [min(round(k * dt * 1e9) for k in range(26)
                         if round(k * dt * 1e9) // 100_000_000 == s) for s in slots]

    by_time = {round(k * dt * 1e9): st for k, st in enumerate(states)}
    geometry = scen.geometry()
    target = geometry.target
    for log_time, data in scenes:
        st = by_time[log_time]
        update = cls.FromString(data)
        ents = {e.id: e for e in update.entities}
        assert set(ents) == {"robots", "neighbours", "obstacles", "target"}
        robots = ents["robots"]
        assert robots.frame_id == fs.FRAME_ID
        assert robots.timestamp.seconds * 10**9 + robots.timestamp.nanos == log_time
        assert len(robots.arrows) == len(st.ids)
        for arrow, p, v, alive in zip(robots.arrows, st.pos, st.vel, st.alive, strict=True):
            q = arrow.pose.orientation
            yaw = 2.0 * math.atan2(q.z, q.w)
            heading = np.array([math.cos(yaw), math.sin(yaw)])
            assert heading @ (v / np.linalg.norm(v)) == pytest.approx(1.0, abs=1e-9)
            # Centred on the robot: the pose is half an arrow behind it.
            length = arrow.shaft_length + arrow.head_length
            start = np.array([arrow.pose.position.x, arrow.pose.position.y])
            assert start + 0.5 * length * heading == pytest.approx(p, abs=1e-9)
            assert (arrow.color.b > arrow.color.r) == bool(alive)  # dead robots are grey
        cyl = ents["obstacles"].cylinders
        assert [(c.pose.position.x, c.pose.position.y, c.size.x / 2) for c in cyl] == [
            tuple(row) for row in geometry.obstacles.tolist()]
        sphere = ents["target"].spheres[0]
        assert (sphere.pose.position.x, sphere.pose.position.y) == tuple(target)
        (line,) = ents["neighbours"].lines
        assert line.type == 2  # LINE_LIST
        pts = np.array([(p.x, p.y) for p in line.points])
        np.testing.assert_array_equal(pts, st.pos)
        idx = list(line.indices)
        got = {tuple(sorted(idx[k:k + 2])) for k in range(0, len(idx), 2)}
        assert len(got) == len(idx) // 2  # no edge twice
        assert got == _expected_edges(st.pos, scen.swarm.sr, target)


def test_no_scene_without_scenario_when_off_or_above_the_cap(tmp_path: Path) -> None:
    scen = load("flock20")
    small = _states(5, 3, 0.2, seed=1)
    for name, states, toml, kwargs in [
        ("noscen.mcap", small, None, {}),
        ("off.mcap", small, scen.to_toml(), {"scene": False}),
        ("big.mcap", _states(fs.MAX_SCENE_ROBOTS + 1, 1, 0.2, seed=2), scen.to_toml(), {}),
    ]:
        rec = _record(tmp_path / name, states, 0.2, toml, **kwargs)
        assert rec.scene_count == 0, name
        with open(tmp_path / name, "rb") as stream:
            topics = {c.topic for c in make_reader(stream).get_summary().channels.values()}
        assert fs.SCENE_TOPIC not in topics, name
        assert len(list(iter_messages(tmp_path / name))) == len(states)


def test_broken_scenario_keeps_the_raw_recording(tmp_path: Path) -> None:
    states = _states(4, 3, 0.2, seed=1)
    rec = _record(tmp_path / "x.mcap", states, 0.2, "[scenario]\nname = 1\n")
    assert rec.scene_count == 0 and rec.scene_off is not None and "does not parse" in rec.scene_off
    assert [m.data for m in iter_messages(tmp_path / "x.mcap")] == [s.encode() for s in states]


def test_iter_messages_skips_the_scene_channel(tmp_path: Path) -> None:
    states = _states(6, 5, 0.2, seed=4)
    rec = _record(tmp_path / "r.mcap", states, 0.2, load("flock20").to_toml())
    assert rec.scene_count == 5
    got = list(iter_messages(tmp_path / "r.mcap"))
    assert [m.tfa_type for m in got] == ["world_state"] * 5


def test_live_server_advertises_and_sends_scene_and_state() -> None:
    scen = load("flock20")
    states = _states(12, 1, 0.1, seed=5)
    with LiveScene(port=0, scenario=scen) as live, \
            connect(live.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
        recv_json(ws, "serverInfo")
        channels = advertised(ws, {fs.SCENE_TOPIC, STATE_TOPIC})
        assert set(channels) == {fs.SCENE_TOPIC, STATE_TOPIC}
        scene_ch, state_ch = channels[fs.SCENE_TOPIC], channels[STATE_TOPIC]
        assert scene_ch["encoding"] == "protobuf"
        assert scene_ch["schemaName"] == "foxglove.SceneUpdate"
        assert state_ch["encoding"] == "json"
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": scene_ch["id"]}, {"id": 2, "channelId": state_ch["id"]}]}))
        cls = _message_class("foxglove.SceneUpdate", base64.b64decode(scene_ch["schema"]))
        got: dict[int, bytes] = {}
        stamp = 1_000_000_000
        deadline = time.monotonic() + 20.0
        # The server sends only once it has processed the subscription: publish until both
        # subscriptions have delivered a message.
        while len(got) < 2:
            assert time.monotonic() < deadline, f"only got subscriptions {sorted(got)}"
            live.publish(states[0], log_time=stamp)
            stamp += 100_000_000  # a new 0.1 s slot: every publish carries a scene
            try:
                frame = ws.recv(timeout=0.05)
            except TimeoutError:
                continue
            if (data := message_data(frame)) is not None:
                got[data[0]] = data[1]
        update = cls.FromString(got[1])
        robots = next(e for e in update.entities if e.id == "robots")
        assert len(robots.arrows) == 12
        state = json.loads(got[2])
        assert [r["id"] for r in state["robots"]] == states[0].ids.tolist()
        np.testing.assert_array_equal([[r["x"], r["y"]] for r in state["robots"]],
                                      states[0].pos)
        assert [r["alive"] for r in state["robots"]] == states[0].alive.tolist()
        assert live.sent >= 1


def test_dense_swarm_gets_arrows_but_no_lines() -> None:
    scen = load("flock20")
    rng = np.random.default_rng(9)
    n = 2100  # all within SR of each other: n² candidate pairs > MAX_CANDIDATES
    st = WorldState(t=0.0, tick=0, ids=np.arange(n), pos=rng.uniform(0, 10, (n, 2)),
                    vel=rng.normal(size=(n, 2)), alive=np.ones(n, bool))
    assert n * n > fs.MAX_CANDIDATES
    cls = _message_class(fs.SCHEMA_NAME, fs.schema_data())
    update = cls.FromString(fs.encode_scene(st, scen, 0))
    ents = {e.id: e for e in update.entities}
    assert len(ents["robots"].arrows) == n and len(ents["neighbours"].lines) == 0
    small = WorldState(t=0.0, tick=0, ids=np.arange(30), pos=st.pos[:30], vel=st.vel[:30],
                       alive=np.ones(30, bool))
    assert len(fs.neighbour_edges(small.pos, scen)) > 0


def test_recorder_serves_what_it_records_live(tmp_path: Path) -> None:
    scen = load("flock20")
    states = _states(8, 1, 0.1, seed=6)
    with McapRecorder(tmp_path / "live.mcap") as rec:
        rec.serve_live(None)  # the --live flag not given: nothing served
        assert rec.live_url is None
        rec.serve_live(0)
        rec.scenario(scen.to_toml(), scen.name, 1)
        url = rec.live_url
        assert url is not None
        with connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            channels = advertised(ws, {STATE_TOPIC})
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": channels[STATE_TOPIC]["id"]}]}))
            deadline = time.monotonic() + 20.0
            stamp = 0
            while True:
                assert time.monotonic() < deadline, "no state served"
                rec.write(STATE_KEY, "world_state", states[0].encode(), stamp)
                stamp += 1
                try:
                    frame = ws.recv(timeout=0.05)
                except TimeoutError:
                    continue
                if (data := message_data(frame)) is not None:
                    assert data[0] == 7
                    got = json.loads(data[1])["robots"]
                    assert [r["id"] for r in got] == states[0].ids.tolist()
                    break
    assert rec.live_url is None  # closed with the recorder
    assert len(list(iter_messages(tmp_path / "live.mcap"))) == stamp


def test_scene_gate_slots_scale_with_the_swarm() -> None:
    gate = fs.SceneGate(10.0, robot_rate=5000.0)
    assert gate.period_ns(20) == 100_000_000 and gate.period_ns(5000) == 1_000_000_000
    # 10 Hz states with jitter: most get a scene, never two in one 0.1 s slot.
    rng = np.random.default_rng(0)
    times = [round((k * 0.1 + rng.uniform(-0.01, 0.01)) * 1e9) for k in range(1, 201)]
    picked = [t for t in times if gate.due(t, 20)]
    slots = [t // 100_000_000 for t in picked]
    assert len(set(slots)) == len(slots) and len(picked) >= 140
    # 2000 robots: slots of 0.4 s.
    big = fs.SceneGate(10.0, robot_rate=5000.0)
    picked = [t for t in range(0, 4_000_000_000, 50_000_000) if big.due(t, 2000)]
    assert picked == list(range(0, 4_000_000_000, 400_000_000))


def test_live_port_in_use_is_a_launch_error() -> None:
    with LiveScene(port=0) as first, pytest.raises(LaunchError, match="cannot serve Foxglove"):
        LiveScene(port=first.port).open()


@given(times=hs.lists(hs.integers(0, 5 * 10**9), min_size=1, max_size=60),
       robots=hs.integers(1, 6000))
def test_scene_gate_properties(times: list[int], robots: int) -> None:
    gate = fs.SceneGate(10.0, robot_rate=2000.0)
    period = gate.period_ns(robots)
    ordered = sorted(times)
    picked = [t for t in ordered if gate.due(t, robots)]
    slots = [t // period for t in picked]
    assert len(set(slots)) == len(slots)  # never two scenes in one slot
    assert set(slots) == {t // period for t in ordered}  # every slot with a state gets one
    assert picked == [min(t for t in ordered if t // period == s) for s in slots]  # its first


@pytest.mark.parametrize("offered", [["foxglove.websocket.v1"], ["foxglove.sdk.v1"],
                                     ["foxglove.sdk.v1", "foxglove.websocket.v1"]])
def test_live_view_speaks_both_subprotocol_names(offered: list[str]) -> None:
    """The SDK server alone answers HTTP 400 to a client offering only foxglove.websocket.v1;
    the front door (deploy.view.ws_compat) accepts it, and answers with the name asked for."""
    states = _states(5, 1, 0.1, seed=8)
    with LiveScene(port=0) as live, connect(live.url, subprotocols=offered,
                                            open_timeout=10) as ws:
        assert ws.subprotocol == offered[0]
        assert recv_json(ws, "serverInfo")["name"] == "tfa-swarm"
        channels = advertised(ws, {STATE_TOPIC})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 3, "channelId": channels[STATE_TOPIC]["id"]}]}))
        assert live.wait_for_viewer(timeout=20)
        live.publish(states[0], log_time=5)
        while (data := message_data(ws.recv(timeout=20))) is None:
            pass
        assert data[0] == 3 and json.loads(data[1])["n"] == 5


def test_wait_for_viewer_times_out_without_one() -> None:
    with LiveScene(port=0) as live:
        assert live.wait_for_viewer(timeout=0.3) is False


def test_handshake_rewrite_touches_only_the_subprotocol_header() -> None:
    request = (b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.websocket.v1"
               b"\r\nSec-WebSocket-Key: abc\r\n\r\n")
    head, legacy = ws_compat.rewrite_request(request)
    assert legacy and head == request.replace(b"foxglove.websocket.v1", b"foxglove.sdk.v1")
    both = request.replace(b"foxglove.websocket.v1", b"foxglove.sdk.v1, foxglove.websocket.v1")
    assert ws_compat.rewrite_request(both) == (both, False)
    plain = b"GET / HTTP/1.1\r\nHost: x\r\n\r\n"
    assert ws_compat.rewrite_request(plain) == (plain, False)
    answer = (b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n"
              b"\r\n\x81\x05hello")
    assert ws_compat.rewrite_response(answer) == answer.replace(b"foxglove.sdk.v1",
                                                                b"foxglove.websocket.v1")
