"""``tfa replay``: the plan (pure) and a real replay into a real Zenoh router on loopback."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from deploy.cli import main
from deploy.recording.mcap_io import McapRecorder, RecordedMessage, iter_messages
from deploy.recording.replay import plan, rename_key
from deploy.zenoh.config import session_config
from protocol.errors import ConfigError
from protocol.messages import Command, LivelinessEvent, WorldInfo, WorldState
from tests.procs import Proc, endpoint, free_port
from world.scenario import load


def _msg(topic: str, kind: str, t_ns: int, data: bytes = b"x") -> RecordedMessage:
    return RecordedMessage(topic=topic, tfa_type=kind, log_time=t_ns, publish_time=t_ns, data=data)


def _info(swarm: str) -> WorldInfo:
    scen = load("flock20")
    return WorldInfo(swarm=swarm, scenario=scen.to_toml(), sr=20.0, tick=0.05, speed_limit=2.0,
                     ids=(0, 1), obstacles=np.zeros((0, 3)))


def test_plan_paces_renames_and_maps_liveliness() -> None:
    live = LivelinessEvent(key="tfa/a/alive/3", kind="put", t=0.0).encode()
    gone = LivelinessEvent(key="tfa/a/alive/3", kind="delete", t=0.0).encode()
    msgs = [_msg("tfa/a/world/info", "world_info", 5_000_000_000, _info("a").encode()),
            _msg("tfa/a/alive/3", "liveliness", 5_500_000_000, live),
            _msg("tfa/a/cmd/3", "command", 6_000_000_000, b"c"),
            _msg("tfa/a/alive/3", "liveliness", 7_000_000_000, gone),
            _msg("tfa/a/alive/3", "liveliness", 7_100_000_000, b"\xc1")]  # undecodable: skipped
    acts = plan(msgs, speed=2.0, swarm="b")
    assert [(a.kind, a.key) for a in acts] == [
        ("info", "tfa/b/world/info"), ("token", "tfa/b/alive/3"), ("put", "tfa/b/cmd/3"),
        ("untoken", "tfa/b/alive/3")]
    assert [a.at for a in acts] == [0.0, 0.25, 0.5, 1.0]
    assert WorldInfo.decode(acts[0].data).swarm == "b"
    assert acts[2].data == b"c"
    same = plan(msgs, speed=1.0)
    assert same[2].key == "tfa/a/cmd/3" and same[2].at == 1.0
    assert WorldInfo.decode(same[0].data).swarm == "a"
    assert all(a.at == 0.0 for a in plan(msgs, speed=math.inf))
    assert rename_key("other/a/b", "z") == "other/a/b"


@pytest.mark.parametrize(("speed", "swarm"), [(0.0, None), (-1.0, None), (math.nan, None),
                                              (1.0, "bad name"), (1.0, "a/b")])
def test_plan_rejects_bad_options(speed: float, swarm: str | None) -> None:
    with pytest.raises(ConfigError):
        plan([_msg("tfa/a/cmd/1", "command", 0)], speed, swarm)


def test_user_errors_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = tmp_path / "x.mcap"
    text.write_text("not mcap")
    empty = tmp_path / "empty.mcap"
    with McapRecorder(empty):
        pass
    for argv, needle in [([str(tmp_path / "none.mcap")], "does not exist"),
                         ([str(text)], "not an MCAP file"),
                         ([str(empty)], "no protocol messages"),
                         ([str(empty), "--speed", "0"], "--speed")]:
        assert main(["replay", *argv]) == 2
        err = capsys.readouterr().err
        assert needle in err and "Traceback" not in err, err


def _recording(path: Path) -> list[RecordedMessage]:
    rng = np.random.default_rng(2)
    t0 = 1_700_000_000_000_000_000
    with McapRecorder(path) as rec:
        scen = load("flock20")
        rec.scenario(scen.to_toml(), scen.name, 1)
        rec.write("tfa/orig/world/info", "world_info", _info("orig").encode(), t0)
        rec.write("tfa/orig/alive/4", "liveliness",
                  LivelinessEvent(key="tfa/orig/alive/4", kind="put", t=0.0).encode(), t0 + 1)
        for k in range(21):  # 1 s at 20 Hz
            t = t0 + 10 + k * 50_000_000
            st = WorldState(t=k * 0.05, tick=k, ids=np.arange(5), pos=rng.normal(size=(5, 2)),
                            vel=rng.normal(size=(5, 2)), alive=np.ones(5, bool))
            rec.write("tfa/orig/world/state", "world_state", st.encode(), t)
            rec.write("tfa/orig/cmd/4", "command",
                      Command(id=4, seq=k, t=k * 0.05, vel=(0.1, 0.2)).encode(), t + 1)
        rec.write("tfa/orig/alive/4", "liveliness",
                  LivelinessEvent(key="tfa/orig/alive/4", kind="delete", t=1.0).encode(),
                  t + 2)
    return list(iter_messages(path))


@pytest.mark.integration
def test_replay_into_a_router_in_order_and_at_pace(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    recorded = _recording(path)
    data_msgs = [m for m in recorded if m.tfa_type in ("world_state", "command")]
    span = (data_msgs[-1].log_time - data_msgs[0].log_time) / 1e9
    ep = endpoint(free_port())
    got: list[tuple[str, bytes, float]] = []
    tokens: list[tuple[str, str]] = []
    infos: list[WorldInfo] = []
    lock = threading.Lock()
    first_state = threading.Event()
    token_gone = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))
        first_state.set()

    def on_token(sample: zenoh.Sample) -> None:
        with lock:
            kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
            tokens.append((str(sample.key_expr), kind))
        if kind == "DELETE":
            token_gone.set()

    speed = 2.0
    with zenoh.open(session_config("router", listen=[ep])) as router:
        sub = router.declare_subscriber("tfa/again/**", on_sample)
        lsub = router.liveliness().declare_subscriber("tfa/again/alive/*", on_token)
        with Proc(["replay", str(path), "--speed", str(speed), "--swarm", "again",
                   "--connect", ep, "--wait-subscribers", "20"]) as proc:
            proc.wait_for(r"READY replay messages=\d+", timeout=60)
            assert first_state.wait(20), proc.output
            for reply in router.get("tfa/again/world/info", timeout=10):
                infos.append(WorldInfo.decode(reply.ok.payload.to_bytes()))
            proc.wait_for(r"DONE replay published=(\d+)", timeout=60)
            assert proc.wait(20) == 0, proc.output
        assert token_gone.wait(10), tokens
        sub.undeclare()
        lsub.undeclare()
        # Nobody subscribes to tfa/nobody/**: the wait gives up and says so, then replays.
        with Proc(["replay", str(path), "--speed", "inf", "--swarm", "nobody",
                   "--connect", ep, "--wait-subscribers", "0.5"]) as lonely:
            lonely.wait_for(r"DONE replay published=\d+", timeout=60)
            assert lonely.wait(20) == 0
        assert "no subscriber after 0.5 s" in lonely.output
    keys = [(m.topic.replace("tfa/orig/", "tfa/again/"), m.data) for m in data_msgs]
    assert [(k, d) for k, d, _t in got] == keys  # every message, in order, bytes unchanged
    elapsed = got[-1][2] - got[0][2]
    assert elapsed >= 0.9 * span / speed, f"replayed {span} s in {elapsed} s at speed {speed}"
    assert tokens == [("tfa/again/alive/4", "PUT"), ("tfa/again/alive/4", "DELETE")]
    assert [i.swarm for i in infos] == ["again"]
