"""Unit tests of the world's pure parts: physics, sensor model, counters, WorldCore in-process."""

from __future__ import annotations

import io
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import Command, ProtocolError, SenseReply, SenseRequest
from protocol.messages import MAX_SENSED
from world import physics
from world.batch import BatchSim
from world.core import WorldCore, nearest_rows
from world.counters import Counters, decode_stats, encode_stats
from world.scenario import parse
from world.sensor_model import SensorModel

vec = st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))


@given(vels=st.lists(vec, min_size=1, max_size=20), v_max=st.floats(1e-3, 100.0))
def test_clamp_caps_norm_and_keeps_direction(vels: list, v_max: float) -> None:
    v = np.array(vels)
    out = physics.clamp_speed(v, v_max)
    norm_in, norm_out = np.hypot(*v.T), np.hypot(*out.T)
    assert np.all(norm_out <= v_max * (1 + 1e-12))
    inside = norm_in <= v_max
    np.testing.assert_array_equal(out[inside], v[inside])
    over = ~inside
    np.testing.assert_allclose(norm_out[over], v_max, rtol=1e-12)
    cross = v[:, 0] * out[:, 1] - v[:, 1] * out[:, 0]
    assert np.all(np.abs(cross[over]) <= 1e-12 * norm_in[over] * v_max + 1e-300)
    assert np.all((v * out).sum(axis=1)[over] > 0)


@given(st.lists(st.tuples(vec, vec), min_size=1, max_size=10), st.floats(0.0, 10.0))
def test_advance_is_pos_plus_vel_dt_bit_for_bit(rows: list, dt: float) -> None:
    pos = np.array([r[0] for r in rows])
    vel = np.array([r[1] for r in rows])
    assert physics.advance(pos, vel, dt).tobytes() == (pos + vel * dt).tobytes()
    np.testing.assert_array_equal(physics.advance(pos, vel[0], dt), pos + vel[0] * dt)


def test_applied_velocity_watchdog_and_gone() -> None:
    cmd = np.array([[1.0, 0.0], [0.0, 3.0], [1.0, 1.0], [0.5, 0.5]])
    age = np.array([0.1, 0.2, 0.6, math.inf])
    out = physics.applied_velocity(cmd, age, np.array([True, True, True, True]), 2.0, 0.5)
    np.testing.assert_array_equal(out, [[1.0, 0.0], [0.0, 2.0], [0.0, 0.0], [0.0, 0.0]])
    out = physics.applied_velocity(cmd, age, np.array([False, True, True, True]), 2.0, 0.5)
    np.testing.assert_array_equal(out[0], [0.0, 0.0])
    np.testing.assert_array_equal(physics.advance([[1.0, 1.0]], [[2.0, -4.0]], 0.25),
                                  [[1.5, 0.0]])


def test_sensor_model_ideal_is_identity_and_draws_nothing() -> None:
    rng = np.random.default_rng(1)
    before = rng.bit_generator.state
    nb, ob = np.array([[1.0, 2.0]]), np.array([[0.0, 3.0]])
    out = SensorModel().apply(rng, nb, ob, np.array([5.0, 0.0]))
    assert out[0] is nb and out[1] is ob
    assert rng.bit_generator.state == before


def test_sensor_model_bias_dropout_noise() -> None:
    nb = np.array([[1.0, 0.0], [0.0, 2.0]])
    ob = np.array([[3.0, 0.0]])
    tg = np.array([0.0, -1.0])
    rot = SensorModel(compass_bias_deg=90.0).apply(np.random.default_rng(0), nb, ob, tg)
    np.testing.assert_allclose(rot[0], [[0.0, 1.0], [-2.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(rot[1], [[0.0, 3.0]], atol=1e-15)
    np.testing.assert_allclose(rot[2], [1.0, 0.0], atol=1e-15)
    gone = SensorModel(dropout=1.0).apply(np.random.default_rng(0), nb, ob, tg)
    assert gone[0].shape == (0, 2) and gone[1].shape == (1, 2)
    many = np.zeros((20000, 2))
    noisy = SensorModel(noise_std=0.5).apply(np.random.default_rng(3), many, ob, tg)
    assert abs(noisy[0].std() - 0.5) < 0.01 and abs(noisy[0].mean()) < 0.01
    np.testing.assert_array_equal(noisy[2], tg)  # the target carries no noise
    again = SensorModel(noise_std=0.5).apply(np.random.default_rng(3), many, ob, tg)
    np.testing.assert_array_equal(again[0], noisy[0])


def test_counters_rate_limit_logs_but_counts_all() -> None:
    now = [0.0]
    log = io.StringIO()
    c = Counters(log, log_every=1.0, clock=lambda: now[0])
    for _ in range(5):
        c.reject("cmd", ProtocolError("bad-version", "v 9"), "tfa/s/cmd/0")
    c.reject("sense", ProtocolError("bad-key", "x"), "tfa/s/sense/x")
    now[0] = 1.5
    c.reject("cmd", ProtocolError("bad-version", "v 9"), "tfa/s/cmd/0")
    lines = log.getvalue().splitlines()
    assert len(lines) == 3, lines
    assert "(+4 more since last line)" in lines[2]
    snap = c.snapshot()
    assert snap["rejected"] == {"cmd/bad-version": 6, "sense/bad-key": 1}
    assert snap["rejected_total"] == 7
    assert decode_stats(encode_stats(snap, {"t": 1.0}))["rejected"] == snap["rejected"]
    with pytest.raises(ProtocolError, match="bad-type"):
        decode_stats(Command(id=0, seq=0, t=0.0, vel=(0.0, 0.0)).encode())


SCEN = """
[scenario]
name = "core"
mode = "aggregate"
n = 3
duration = 1.0
dt = 0.1
[swarm]
sr = 5.0
d_u = 2.0
start = "positions"
box_size = [0.0, 0.0]
positions = [[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]
[runtime]
watchdog = 0.25
dead_body = "remove"
[sensor]
compass_bias_deg = 90.0
"""


def test_core_applies_sensor_bias_and_removes_gone_bodies() -> None:
    core = WorldCore(parse(SCEN), "s", 0)
    np.testing.assert_array_equal(core.pos, BatchSim(parse(SCEN), 0).positions)
    _, reply = core.handle_sense("tfa/s/sense/0", SenseRequest(id=0, seq=4, t=0.0).encode())
    # neighbours (3,0) and (0,4), rotated 90° counter-clockwise: (0,3) and (-4,0)
    np.testing.assert_allclose(reply.neighbours, [[0.0, 3.0], [-4.0, 0.0]], atol=1e-12)
    core.set_liveliness("tfa/s/alive/1", True)
    core.set_liveliness("tfa/s/alive/1", False)
    _, reply = core.handle_sense("tfa/s/sense/0", SenseRequest(id=0, seq=5, t=0.0).encode())
    np.testing.assert_allclose(reply.neighbours, [[-4.0, 0.0]], atol=1e-12)
    assert core.state().ids.tolist() == [0, 2]
    core.set_liveliness("tfa/s/alive/1", True)
    assert core.state().ids.tolist() == [0, 1, 2]
    with pytest.raises(ProtocolError, match="unknown-robot"):
        core.set_liveliness("tfa/s/alive/3", True)


def test_core_step_zero_order_hold_then_watchdog() -> None:
    core = WorldCore(parse(SCEN), "s", 0)
    core.handle_command("tfa/s/cmd/2", Command(id=2, seq=1, t=0.0, vel=(1.0, 0.0)).encode(),
                        now=10.0)
    for k in range(1, 4):  # ages 0.0, 0.1, 0.2 <= watchdog 0.25: moves 0.1 per tick
        core.step(now=10.0 + 0.1 * (k - 1))
    np.testing.assert_allclose(core.pos[2], [0.3, 4.0], rtol=1e-15)
    core.step(now=10.3)  # age 0.3 > 0.25: stopped
    np.testing.assert_allclose(core.pos[2], [0.3, 4.0], rtol=1e-15)
    assert not core.vel.any() and core.tick == 4
    with pytest.raises(ProtocolError, match="id-mismatch"):
        core.handle_command("tfa/s/cmd/1", Command(id=2, seq=1, t=0, vel=(1, 0)).encode(), 0)


def test_a_command_read_and_one_decoded_are_taken_alike() -> None:
    """A command in ``encode()``'s layout is read (``protocol.splice``); one packed another
    way is decoded: both set the robot's command; a wrong key or robot is still refused."""
    core = WorldCore(parse(SCEN), "s", 0)
    canonical = Command(id=2, seq=300, t=0.0, vel=(0.5, -0.25)).encode()
    other = msgpack.packb({"vel": [0.5, -0.25], "t": 0, "seq": 300, "id": 2, "v": 1,
                           "type": "command"})
    for payload, now in ((canonical, 1.0), (other, 2.0)):
        core.cmd_vel[2], core.cmd_at[2] = 0.0, -np.inf
        core.handle_command("tfa/s/cmd/2", payload, now)
        assert tuple(core.cmd_vel[2]) == (0.5, -0.25) and core.cmd_at[2] == now
    for key, reason in (("tfa/s/cmd/1", "id-mismatch"), ("tfa/t/cmd/2", "bad-key"),
                        ("tfa/s/cmd/2/x", "bad-key")):
        with pytest.raises(ProtocolError, match=reason):
            core.handle_command(key, canonical, 3.0)
    n = core.n
    with pytest.raises(ProtocolError, match="unknown-robot"):
        core.handle_command(f"tfa/s/cmd/{n}", Command(id=n, seq=1, t=0.0, vel=(0, 0)).encode(),
                            3.0)
    assert core.cmd_at[2] == 2.0 and np.isneginf(np.delete(core.cmd_at, 2)).all()


def test_dense_crowd_reply_keeps_the_nearest_and_stays_valid() -> None:
    n = MAX_SENSED + 50
    text = SCEN.replace('start = "positions"\n', '').replace(
        "positions = [[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]]", "box_size = [3.0, 3.0]").replace(
        "box_size = [0.0, 0.0]\n", "").replace("n = 3", f"n = {n}").replace(
        "compass_bias_deg = 90.0", "compass_bias_deg = 0.0")
    core = WorldCore(parse(text), "s", 0)
    _, reply = core.handle_sense("tfa/s/sense/0", SenseRequest(id=0, seq=1, t=0.0).encode())
    assert len(reply.neighbours) == MAX_SENSED
    rel = np.delete(core.pos, 0, axis=0) - core.pos[0]
    dist = np.sort(np.hypot(*rel.T))
    assert np.hypot(*reply.neighbours.T).max() <= dist[MAX_SENSED - 1]
    SenseReply.decode(reply.encode())  # a valid message
    assert nearest_rows(np.array([[3.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), 2).tolist() == \
        [[1.0, 0.0], [2.0, 0.0]]


def test_service_callbacks_never_raise_into_zenoh() -> None:
    from deploy.zenoh.config import session_config
    from world.service import WorldService

    log = io.StringIO()
    svc = WorldService(parse(SCEN), "s", 0, session_config("client"), log=log)

    def boom(_: object) -> None:
        raise RuntimeError("a bug")

    run = svc._guard("sense", boom)
    run(object())
    run(object())  # counted; the traceback is rate-limited with the log line
    assert svc.counters.snapshot()["rejected"] == {"sense/internal": 2}
    assert log.getvalue().count("Traceback") == 1
