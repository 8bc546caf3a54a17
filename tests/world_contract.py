"""The world contract: what any world (Zenoh service, batch simulator, hardware bridge) must do.

Not a test file itself: ``tests/test_world_contract.py`` runs every check in ``CHECKS`` against
each implementation through a ``WorldPort`` adapter.

Rules:
1. A check is a plain function taking a port; it raises AssertionError when the world breaks the
   contract. It reads every parameter (SR, tick, speed limit, watchdog, obstacles, target) from
   ``port.info()``, never from our Python, so a bridge can run it unchanged.
2. A check may leave robots commanded; each check starts by ``settle`` (zero command to all).
3. A port lists the checks that do not apply to it in ``not_applicable`` (name -> reason); the
   runner skips those explicitly.
4. ``ZenohPort`` speaks the wire protocol of ``protocol/README.md`` through a real Zenoh client
   session; it fits any world that speaks it (the service, or a hardware bridge).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import zenoh

from protocol import Command, Keys, ProtocolError, SenseReply, SenseRequest, WorldInfo, WorldState
from world.scenario import Scenario, parse
from world.sensing import obstacle_points


class WorldPort(Protocol):
    """The world as the contract sees it.

    Attributes:
        tolerance: Largest acceptable position error, units (≈1e-9 for simulators).
        not_applicable: Check name -> why it does not apply to this world.
    """

    tolerance: float
    not_applicable: dict[str, str]

    def info(self) -> WorldInfo: ...

    def sense(self, req: SenseRequest) -> SenseReply:
        """Raises ProtocolError (with the world's reason) when the world rejects the query."""

    def command(self, cmd: Command) -> None: ...

    def advance(self, seconds: float) -> WorldState:
        """Lets at least ``seconds`` of world time pass; returns the latest state."""


# ------------------------------------------------------------------------------- helpers
def scenario_of(port: WorldPort) -> Scenario:
    return parse(port.info().scenario, "<world info>")


def settle(port: WorldPort, timeout_ticks: int = 200) -> WorldState:
    """Commands every robot to stand still and returns the first state where all are still."""
    info = port.info()
    for i in info.ids:
        port.command(Command(id=i, seq=0, t=0.0, vel=(0.0, 0.0)))
    state = port.advance(info.tick)
    for _ in range(timeout_ticks):
        if not np.abs(state.vel).any():
            return port.advance(info.tick)
        state = port.advance(info.tick)
    raise AssertionError(f"bodies still moving after zero commands: {state.vel}")


def row_of(state: WorldState, robot_id: int) -> int:
    rows = np.flatnonzero(state.ids == robot_id)
    assert len(rows) == 1, f"robot {robot_id} appears {len(rows)} times in state {state.ids}"
    return int(rows[0])


def wait_applied(port: WorldPort, robot_id: int, vel: np.ndarray, tol: float,
                 ticks: int = 200) -> WorldState:
    """Advances tick by tick until the state shows ``vel`` applied to ``robot_id``."""
    dt = port.info().tick
    for _ in range(ticks):
        state = port.advance(dt)
        if np.allclose(state.vel[row_of(state, robot_id)], vel, atol=tol, rtol=0):
            return state
    raise AssertionError(f"robot {robot_id} never moved with {vel}; last vel "
                         f"{state.vel[row_of(state, robot_id)]}")


def sorted_rows(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return pts[np.lexsort((pts[:, 1], pts[:, 0]))]


def _expected_sensing(state: WorldState, info: WorldInfo, row: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    me = state.pos[row]
    rel = np.delete(state.pos, row, axis=0) - me
    dist = np.hypot(rel[:, 0], rel[:, 1])
    pts, valid = obstacle_points(me[None], info.obstacles, info.sr)
    target = None if info.target is None else np.asarray(info.target) - me
    return rel[dist <= info.sr], pts[0][valid[0]], target, dist


# -------------------------------------------------------------------------------- checks
def check_info_describes_world(port: WorldPort) -> None:
    """WorldInfo agrees with the scenario it carries, and ids are 0..n-1 in order."""
    info, scen = port.info(), scenario_of(port)
    assert info.ids == tuple(range(scen.n)), f"ids {info.ids[:5]}... for n={scen.n}"
    assert info.sr == scen.swarm.sr and info.tick == scen.scenario.dt
    assert info.speed_limit == scen.control.v_max
    geometry = scen.geometry()
    np.testing.assert_array_equal(info.obstacles, geometry.obstacles)
    assert (info.target is None) == (geometry.target is None)
    if info.target is not None:
        assert info.target == tuple(geometry.target.tolist())


def check_state_lists_every_robot(port: WorldPort) -> None:
    """Every robot of ``info.ids`` appears once in the state, finite, alive, time increasing."""
    info = port.info()
    s1 = port.advance(info.tick)
    s2 = port.advance(info.tick)
    for s in (s1, s2):
        assert sorted(s.ids.tolist()) == list(info.ids)
        assert s.pos.shape == (len(info.ids), 2) and s.vel.shape == (len(info.ids), 2)
        assert np.isfinite(s.pos).all() and np.isfinite(s.vel).all()
        assert s.alive.all(), "no agent has gone, yet some robot is not alive"
    assert s2.t > s1.t and s2.tick > s1.tick
    np.testing.assert_allclose(s2.t - s1.t, (s2.tick - s1.tick) * info.tick, rtol=1e-9)


def check_sense_matches_ground_truth(port: WorldPort) -> dict[str, int]:
    """Each robot senses exactly the bodies within SR, obstacle points within SR, the target.

    Returns:
        Coverage counts: ``sensed`` neighbours in all replies, ``beyond`` bodies out of SR,
        ``obstacles`` obstacle points sensed; the runner asserts the scenario exercised them.
    """
    state = settle(port)
    info, tol = port.info(), port.tolerance
    cover = {"sensed": 0, "beyond": 0, "obstacles": 0}
    for seq, robot in enumerate(info.ids, start=1):
        row = row_of(state, robot)
        reply = port.sense(SenseRequest(id=robot, seq=seq, t=0.0))
        assert reply.id == robot and reply.seq == seq, (reply.id, reply.seq)
        nb, ob, target, dist = _expected_sensing(state, info, row)
        if np.any(np.abs(dist - info.sr) <= 10 * tol):
            continue  # on the SR boundary: either answer is right
        np.testing.assert_allclose(sorted_rows(reply.neighbours), sorted_rows(nb), atol=tol,
                                   rtol=0, err_msg=f"neighbours of robot {robot}")
        np.testing.assert_allclose(sorted_rows(reply.obstacles), sorted_rows(ob), atol=tol,
                                   rtol=0, err_msg=f"obstacle points of robot {robot}")
        assert (reply.target is None) == (target is None)
        if target is not None:
            np.testing.assert_allclose(reply.target, target, atol=tol, rtol=0)
        cover["sensed"] += len(nb)
        cover["beyond"] += int((dist > info.sr).sum())
        cover["obstacles"] += len(ob)
    return cover


def check_command_moves_body_zero_order_hold(port: WorldPort) -> None:
    """A held command moves its body by exactly vel·(ticks·dt); other bodies stay put."""
    settle(port)
    info, tol = port.info(), port.tolerance
    robot = info.ids[0]
    vel = np.array([0.3, -0.2]) * info.speed_limit
    port.command(Command(id=robot, seq=1, t=0.0, vel=(float(vel[0]), float(vel[1]))))
    s1 = wait_applied(port, robot, vel, tol)
    s2 = port.advance(0.3 * scenario_of(port).runtime.watchdog)
    r1, r2 = row_of(s1, robot), row_of(s2, robot)
    np.testing.assert_allclose(s2.vel[r2], vel, atol=tol, rtol=0)
    ticks = s2.tick - s1.tick
    assert ticks >= 1
    np.testing.assert_allclose(s2.pos[r2] - s1.pos[r1], vel * ticks * info.tick, atol=tol,
                               rtol=1e-12)
    others1 = np.delete(s1.pos, r1, axis=0)
    others2 = np.delete(s2.pos, r2, axis=0)
    np.testing.assert_allclose(others2, others1, atol=tol, rtol=0)


def check_speed_limit(port: WorldPort) -> None:
    """A command faster than the limit is applied at the limit, in the commanded direction."""
    settle(port)
    info, tol = port.info(), port.tolerance
    robot = info.ids[-1]
    v = info.speed_limit
    port.command(Command(id=robot, seq=1, t=0.0, vel=(3.0 * v, -4.0 * v)))
    s1 = wait_applied(port, robot, np.array([0.6, -0.8]) * v, tol)
    s2 = port.advance(info.tick)
    r1, r2 = row_of(s1, robot), row_of(s2, robot)
    assert abs(np.hypot(*s2.vel[r2]) - v) <= tol
    step = s2.pos[r2] - s1.pos[r1]
    np.testing.assert_allclose(np.hypot(*step), v * (s2.tick - s1.tick) * info.tick,
                               atol=tol, rtol=1e-12)


def check_watchdog_stops_body(port: WorldPort) -> None:
    """A body whose last command is older than runtime.watchdog stops and stays."""
    settle(port)
    info, tol = port.info(), port.tolerance
    watchdog = scenario_of(port).runtime.watchdog
    robot = info.ids[len(info.ids) // 2]
    vel = np.array([0.0, 0.5]) * info.speed_limit
    port.command(Command(id=robot, seq=1, t=0.0, vel=(0.0, float(vel[1]))))
    s1 = wait_applied(port, robot, vel, tol)
    s2 = port.advance(watchdog + 5 * info.tick)
    s3 = port.advance(5 * info.tick)
    r2, r3 = row_of(s2, robot), row_of(s3, robot)
    assert not np.any(s2.vel[r2]) and not np.any(s3.vel[r3]), (s2.vel[r2], s3.vel[r3])
    np.testing.assert_array_equal(s3.pos[r3], s2.pos[r2])
    moved = s2.pos[r2][1] - s1.pos[row_of(s1, robot)][1]
    assert 0 < moved <= vel[1] * (watchdog + 3 * info.tick) + tol, moved


def close_pair(state: WorldState, info: WorldInfo) -> tuple[int, int]:
    """The first two robots (by id) within SR/2 of each other: a mover and its watcher."""
    pairs = [(a, b) for a in info.ids for b in info.ids if a != b and
             np.hypot(*(state.pos[row_of(state, a)] - state.pos[row_of(state, b)]))
             < 0.5 * info.sr]
    assert pairs, "the scenario has no two robots within SR/2 of each other"
    return pairs[0]


def check_sense_frame_is_compass(port: WorldPort) -> None:
    """Commands and sensing share the compass frame: +y north moves a body up in the world
    and shifts it by the same vector in a neighbour's sensing."""
    state = settle(port)
    info, tol = port.info(), port.tolerance
    mover, watcher = close_pair(state, info)
    before = port.sense(SenseRequest(id=watcher, seq=1, t=0.0))
    rel0 = state.pos[row_of(state, mover)] - state.pos[row_of(state, watcher)]
    vel = np.array([0.0, 0.5 * info.speed_limit])
    port.command(Command(id=mover, seq=1, t=0.0, vel=(0.0, float(vel[1]))))
    wait_applied(port, mover, vel, tol)
    port.advance(3 * info.tick)
    after_state = settle(port)
    after = port.sense(SenseRequest(id=watcher, seq=2, t=0.0))
    rel1 = after_state.pos[row_of(after_state, mover)] - after_state.pos[row_of(after_state,
                                                                                 watcher)]
    shift = rel1 - rel0
    assert shift[1] > 0 and abs(shift[0]) <= tol, f"a north command moved the body by {shift}"

    def has(points: np.ndarray, p: np.ndarray) -> bool:
        return bool(len(points)) and bool(np.min(np.hypot(*(points - p).T)) <= tol)

    assert has(before.neighbours, rel0), f"{rel0} not in {before.neighbours}"
    assert has(after.neighbours, rel0 + shift), f"{rel0 + shift} not in {after.neighbours}"


def check_sense_velocities(port: WorldPort) -> None:
    """Protocol version 2: a request with ``velocities`` gets the measured velocities (the
    robot's own, and each neighbour's minus it, one row per neighbour); a version-1 request
    still gets a version-1 reply (old agents keep working)."""
    state = settle(port)
    info, tol = port.info(), port.tolerance
    mover, watcher = close_pair(state, info)
    old = port.sense(SenseRequest(id=watcher, seq=1, t=0.0))
    assert old.version() == 1 and old.velocity is None and old.neighbour_velocities is None
    vel = np.array([0.4, -0.3]) * info.speed_limit
    port.command(Command(id=mover, seq=1, t=0.0, vel=(float(vel[0]), float(vel[1]))))
    wait_applied(port, mover, vel, tol)
    port.advance(3 * info.tick)
    own = port.sense(SenseRequest(id=mover, seq=2, t=0.0, velocities=True))
    seen = port.sense(SenseRequest(id=watcher, seq=3, t=0.0, velocities=True))
    slack = max(tol / info.tick, 1e-9)  # a bridge measures velocity from its pose stream
    for reply in (own, seen):
        assert reply.version() == 2 and reply.velocity is not None
        assert reply.neighbour_velocities is not None
        assert reply.neighbour_velocities.shape == reply.neighbours.shape
    assert own.velocity is not None and seen.velocity is not None
    assert seen.neighbour_velocities is not None
    np.testing.assert_allclose(own.velocity, vel, atol=slack, rtol=0)
    np.testing.assert_allclose(seen.velocity, [0.0, 0.0], atol=slack, rtol=0)
    fastest = int(np.argmax(np.hypot(*seen.neighbour_velocities.T)))
    np.testing.assert_allclose(seen.neighbour_velocities[fastest], vel, atol=2 * slack, rtol=0)


def check_unknown_robot_rejected(port: WorldPort) -> None:
    """A sense query for a robot the world does not have is rejected as unknown-robot, and a
    command for one moves nothing."""
    state0 = settle(port)
    info = port.info()
    stranger = max(info.ids) + 1
    try:
        port.sense(SenseRequest(id=stranger, seq=1, t=0.0))
    except ProtocolError as exc:
        assert exc.reason == "unknown-robot", exc
    else:
        raise AssertionError(f"sense for unknown robot {stranger} was answered")
    port.command(Command(id=stranger, seq=1, t=0.0, vel=(1.0, 1.0)))
    state = port.advance(5 * info.tick)
    assert sorted(state.ids.tolist()) == list(info.ids)
    np.testing.assert_array_equal(state.pos, state0.pos)


CHECKS: dict[str, Callable[[WorldPort], object]] = {
    fn.__name__: fn for fn in (
        check_info_describes_world, check_state_lists_every_robot,
        check_sense_matches_ground_truth, check_command_moves_body_zero_order_hold,
        check_speed_limit, check_watchdog_stops_body, check_sense_frame_is_compass,
        check_sense_velocities, check_unknown_robot_rejected)
}


# --------------------------------------------------------------------------- Zenoh port
class ZenohPort:
    """A ``WorldPort`` over the wire: a Zenoh client session to a world that speaks the protocol.

    Args:
        conf: A client config (explicit endpoint, multicast scouting off).
        swarm: The swarm name.
        timeout: Seconds to wait for a reply or a state.
    """

    tolerance = 1e-9
    not_applicable: dict[str, str] = {}  # noqa: RUF012 - read-only by convention

    def __init__(self, conf: zenoh.Config, swarm: str, timeout: float = 10.0) -> None:
        self.keys = Keys(swarm)
        self.timeout = timeout
        self._conf = conf
        self._cond = threading.Condition()
        self._state: WorldState | None = None
        self._info: WorldInfo | None = None
        self._session: zenoh.Session | None = None
        self._sub: zenoh.Subscriber | None = None

    def __enter__(self) -> ZenohPort:
        self._session = zenoh.open(self._conf)
        self._sub = self._session.declare_subscriber(self.keys.state, self._on_state)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._session is not None:
            self._session.close()
            self._session = None

    def _on_state(self, sample: zenoh.Sample) -> None:
        state = WorldState.decode(sample.payload.to_bytes())
        with self._cond:
            self._state = state
            self._cond.notify_all()

    @property
    def session(self) -> zenoh.Session:
        assert self._session is not None, "use ZenohPort as a context manager"
        return self._session

    def get(self, key: str, payload: bytes | None = None) -> bytes:
        """One query; returns the ok payload or raises ProtocolError from reply_err text."""
        for reply in self.session.get(key, payload=payload, timeout=self.timeout):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            text = reply.err.payload.to_string()
            reason, _, detail = text.partition(": ")
            raise ProtocolError(reason, detail)
        raise AssertionError(f"no reply to {key} within {self.timeout}s")

    def info(self) -> WorldInfo:
        if self._info is None:
            self._info = WorldInfo.decode(self.get(self.keys.info))
        return self._info

    def sense(self, req: SenseRequest) -> SenseReply:
        return SenseReply.decode(self.get(self.keys.sense(req.id), req.encode()))

    def command(self, cmd: Command) -> None:
        self.session.put(self.keys.cmd(cmd.id), cmd.encode())

    def advance(self, seconds: float) -> WorldState:
        deadline = time.monotonic() + self.timeout + seconds
        with self._cond:
            while self._state is None:
                if not self._cond.wait(max(0.0, deadline - time.monotonic())):
                    raise AssertionError("no world state received")
            goal = self._state.t + seconds - 1e-9
            while self._state.t < goal:
                if not self._cond.wait(max(0.0, deadline - time.monotonic())):
                    raise AssertionError(f"world time stuck at {self._state.t} (< {goal})")
            return self._state
