"""Auditing a recording: did every robot command what its law gives for what it sensed?

Rules:
1. Pairs. A ``command`` (topic ``tfa/<swarm>/cmd/<id>``) is paired with the latest recorded
   ``sense_exchange`` of the same swarm, robot id and seq before it in log time; commands
   without one (unanswered, so the agent held still), and the agent's holds for a reply that
   came too late (``deploy.analysis.agent_clock``, rule 2), are counted, not judged. Any recording
   with both channels (``tfa spawn --record``, ``tfa record``; not ``tfa sim``) can be audited.
2. The law. Each pair's command is recomputed with the scenario's law (``control.law`` of the
   recording's ``scenario`` metadata, through ``agents.laws``: the very code the agent ran) on
   the reply's neighbours, obstacles, target and, for a law that uses them, the reply's
   measured velocities (protocol version 2), with the scenario's control parameters.
3. The period. ``Params.period`` caps the speed at |p_g|/period and is the agent's own (each
   agent draws its rate). It is estimated per robot as the median of the agent-clock intervals
   ``Command.t`` between consecutive seqs (or ``1/agent_rate_hz`` from a robot with one
   command), and, since an estimate is never exact, the check leaves the period free within
   ``[P/slack, P·slack]``: the command must equal ``clip(u·s + v_max·repulsion)`` for some speed
   ``s`` the law can give with such a period, where ``u`` (direction to p_g), the speed model
   and the repulsion do not depend on the period. A pair's deviation is the distance (units/s)
   from the command to that set (a refined 1-D search on ``s``), or to the exact law at the
   estimated period if nearer. With ``control.safety`` on, every candidate goes through the
   law's own period-free safety step (``agents.controller.safe_velocity``) on the same reply.
   ``control.arrival = "settle"`` holds on a one-period look-ahead, so the law is run at
   ``_SETTLE_PERIODS`` periods over the same range: the command may be the moving one (searched
   as above) if the law moves at one, or the held one (goal 0: obstacle term, then safety) if
   it holds at one. A baseline law's command depends on the period as a whole (Olfati-Saber and
   Reynolds step their velocity, ``agents.laws.integrator``): its deviation is the least
   distance to the law's commands (through the same safety step) over periods T in
   ``[P/slack, P·slack]``, by the same refined 1-D search on T.
4. Verdict. A robot deviates when any of its pairs deviates by more than ``tol`` units/s
   (default 1e-4: honest agents reproduce to ~1e-12, the search resolves ~1e-9). Pure apart
   from ``audit_recording``, which reads the file.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from agents.controller import (
    Params,
    clip_speed,
    cruise_speed,
    decide_batch,
    goal_speed_cap,
    nominal_batch,
    obstacle_velocity,
    safe_velocity,
)
from agents.laws import Controller
from agents.laws.integrator import step_velocity
from agents.vec import norm, unit
from deploy.analysis.agent_clock import estimate_period, is_hold
from deploy.recording.mcap_io import RecordedMessage, iter_messages, read_scenario
from protocol.errors import ConfigError, ProtocolError, RecordingError
from protocol.messages import Command, SenseExchange, SenseReply
from world.scenario import Scenario

DEFAULT_TOL = 1e-4
DEFAULT_SLACK = 1.25
_GRID = 33
_ROUNDS = 8
_SETTLE_PERIODS = 9


@dataclass(frozen=True)
class Pair:
    """A sense reply and the command that answers it.

    Attributes:
        swarm: Swarm name (from the topic).
        robot: Robot id.
        seq: The agent's tick counter.
        reply: What the robot sensed.
        vel: Shape ``(2,)``, the commanded velocity, units/s.
        waited: Agent-clock seconds from the request to the command.
    """

    swarm: str
    robot: int
    seq: int
    reply: SenseReply
    vel: NDArray[np.float64]
    waited: float


@dataclass(frozen=True)
class RobotAudit:
    """The verdict on one robot.

    Attributes:
        swarm: Swarm name.
        robot: Robot id.
        pairs: Audited pairs.
        unpaired: Commands without a recorded sense exchange, and holds (rule 1).
        period: Period used, s (estimated, or given).
        worst: Largest deviation, units/s.
        mean: Mean deviation, units/s.
        bad: Pairs deviating by more than the tolerance.
        first_bad_seq: Seq of the first deviating pair, or None.
    """

    swarm: str
    robot: int
    pairs: int
    unpaired: int
    period: float
    worst: float
    mean: float
    bad: int
    first_bad_seq: int | None

    @property
    def ok(self) -> bool:
        return self.bad == 0


@dataclass(frozen=True)
class AuditResult:
    """Every robot's verdict, with the tolerance and slack used."""

    robots: tuple[RobotAudit, ...]
    tol: float
    slack: float

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.robots)

    @property
    def deviating(self) -> tuple[RobotAudit, ...]:
        return tuple(r for r in self.robots if not r.ok)


def _swarm_of(topic: str) -> str:
    parts = topic.split("/")
    return parts[1] if len(parts) > 2 else ""


Robot = tuple[str, int]


def collect_pairs(messages: Iterable[RecordedMessage]
                  ) -> tuple[list[Pair], dict[Robot, int], dict[Robot, list[tuple[int, float]]]]:
    """Pairs exchanges with commands (rule 1).

    Args:
        messages: Recorded messages (``RecordedMessage``) in log-time order.

    Returns:
        ``(pairs, unpaired, command_times)``: the pairs; per (swarm, robot) the number of
        unpaired commands; and every command's ``(seq, t)`` for the period estimate.
        Undecodable messages are skipped.
    """
    pending: dict[tuple[str, int, int], SenseExchange] = {}
    pairs: list[Pair] = []
    unpaired: dict[tuple[str, int], int] = defaultdict(int)
    times: dict[tuple[str, int], list[tuple[int, float]]] = defaultdict(list)
    for msg in messages:
        swarm = _swarm_of(msg.topic)
        try:
            if msg.tfa_type == "sense_exchange":
                ex = SenseExchange.decode(msg.data)
                pending[(swarm, ex.reply.id, ex.reply.seq)] = ex
            elif msg.tfa_type == "command":
                cmd = Command.decode(msg.data)
            else:
                continue
        except ProtocolError:
            continue
        if msg.tfa_type != "command":
            continue
        times[(swarm, cmd.id)].append((cmd.seq, cmd.t))
        answered = pending.pop((swarm, cmd.id, cmd.seq), None)
        if answered is None:
            unpaired[(swarm, cmd.id)] += 1
            continue
        pairs.append(Pair(swarm, cmd.id, cmd.seq, answered.reply,
                          np.asarray(cmd.vel, dtype=np.float64), cmd.t - answered.request.t))
    return pairs, dict(unpaired), dict(times)


def _pad(arrays: list[NDArray[np.float64]]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    width = max([len(a) for a in arrays] + [0])
    out = np.zeros((len(arrays), width, 2))
    valid = np.zeros((len(arrays), width), dtype=bool)
    for i, a in enumerate(arrays):
        out[i, :len(a)] = a
        valid[i, :len(a)] = True
    return out, valid


def pair_deviations(pairs: list[Pair], params: Params, slack: float,
                    controller: Controller | None = None) -> NDArray[np.float64]:
    """Deviation of each pair's command from the law (rule 3), units/s.

    Args:
        pairs: Pairs of ONE robot whose agent ran with period ``params.period``.
        params: The control parameters, with the robot's estimated period.
        slack: The period is left free within ``[period/slack, period·slack]`` (>= 1).
        controller: The robot's law (its ``params`` are replaced by ``params``); None: TFA.

    Returns:
        Shape ``(len(pairs),)``.
    """
    out = np.zeros(len(pairs))
    groups: dict[tuple[bool, bool], list[int]] = defaultdict(list)
    for i, p in enumerate(pairs):
        groups[(p.reply.target is not None, p.reply.velocity is not None)].append(i)
    for rows in groups.values():
        mine = [pairs[i] for i in rows]
        if controller is None or controller.law == "tfa":
            out[rows] = _deviations(mine, params, slack)
        else:
            out[rows] = _baseline_deviations(mine, replace(controller, params=params), slack)
    return out


def _baseline_deviations(pairs: list[Pair], controller: Controller,
                         slack: float) -> NDArray[np.float64]:
    """Rule 3 for a double-integrator law: the least deviation over T in [P/slack, P·slack].

    The law's command is ``step_velocity(p, f, T, v_max, M)`` with (f, M) from its own
    ``dynamics`` (period-free), so only the step depends on T.
    """
    nb, nb_ok = _pad([p.reply.neighbours for p in pairs])
    ob, ob_ok = _pad([p.reply.obstacles for p in pairs])
    rel, _ = _pad([np.zeros((len(p.reply.neighbours), 2)) if p.reply.neighbour_velocities is None
                   else p.reply.neighbour_velocities for p in pairs])
    has_target = pairs[0].reply.target is not None
    target = np.array([p.reply.target for p in pairs], dtype=np.float64) if has_target else None
    own = (np.array([p.reply.velocity for p in pairs], dtype=np.float64)
           if pairs[0].reply.velocity is not None else np.zeros((len(pairs), 2)))
    vel = np.stack([p.vel for p in pairs])
    drive, damp = controller.dynamics(nb, nb_ok, ob, ob_ok, target, velocity=own,
                                      neighbour_velocities=rel)
    params = controller.params
    period, v_max = params.period, params.v_max
    exact = np.hypot(*(vel - safe_velocity(step_velocity(own, drive, period, v_max, damp), nb,
                                           nb_ok, ob, ob_ok, params)).T)
    lo, hi = np.full(len(pairs), period / slack), np.full(len(pairs), period * slack)

    def commands(t: NDArray[np.float64]) -> NDArray[np.float64]:
        return step_velocity(own[:, None, :], drive[:, None, :], t, v_max, damp[:, None, :, :])

    free = _refined_deviation(commands, lo, hi, vel, nb, nb_ok, ob, ob_ok, params)
    return np.minimum(free, exact)


def _deviations(pairs: list[Pair], params: Params, slack: float) -> NDArray[np.float64]:
    nb, nb_ok = _pad([p.reply.neighbours for p in pairs])
    ob, ob_ok = _pad([p.reply.obstacles for p in pairs])
    has_target = pairs[0].reply.target is not None
    target = np.array([p.reply.target for p in pairs], dtype=np.float64) if has_target else None
    vel = np.stack([p.vel for p in pairs])
    dec = decide_batch(nb, nb_ok, ob, ob_ok, target, params)
    exact = np.hypot(*(vel - dec.velocity).T)
    rep = obstacle_velocity(ob, ob_ok, params) if ob.shape[1] else np.zeros_like(vel)
    goal = dec.goal
    if params.arrival == "settle":  # rule 3: moving or held, whichever some period gives
        goal = nominal_batch(nb, nb_ok, ob, ob_ok, target, params).goal
        moving = norm(goal) > 0
        held = np.zeros(len(pairs), dtype=bool)
        ran = np.zeros(len(pairs), dtype=bool)
        for period in np.geomspace(params.period / slack, params.period * slack,
                                   _SETTLE_PERIODS):
            at = decide_batch(nb, nb_ok, ob, ob_ok, target, replace(params, period=period))
            stop = moving & (norm(at.goal) == 0)
            held |= stop
            ran |= ~stop
        hold = clip_speed(rep, params.v_max)
        hold = safe_velocity(hold, nb, nb_ok, ob, ob_ok, params)
        exact = np.where(held, np.minimum(exact, np.hypot(*(vel - hold).T)), exact)
        goal = np.where(ran[:, None], goal, 0.0)
    free = _speed_search(vel, goal, rep, nb, nb_ok, ob, ob_ok, params, slack)
    return np.minimum(free, exact)


def _speed_search(vel: NDArray[np.float64], goal: NDArray[np.float64],
                  rep: NDArray[np.float64], nb: NDArray[np.float64], nb_ok: NDArray[np.bool_],
                  ob: NDArray[np.float64], ob_ok: NDArray[np.bool_], params: Params,
                  slack: float) -> NDArray[np.float64]:
    """Rule 3's period-free deviation: the distance from each command to the set of
    ``safety(clip(u·s + rep))`` over the speeds s the law can give toward ``goal``."""
    # The period-free part of the law, from the law's own pieces: direction to p_g, speed
    # model, obstacle term; only the overshoot cap depends on the period.
    gdist = norm(goal)
    u = unit(goal)
    base = cruise_speed(gdist, params)
    lo = np.minimum(base, goal_speed_cap(gdist, replace(params, period=params.period * slack)))
    hi = np.minimum(base, goal_speed_cap(gdist, replace(params, period=params.period / slack)))

    def commands(speed: NDArray[np.float64]) -> NDArray[np.float64]:
        return clip_speed(u[:, None, :] * speed[..., None] + rep[:, None, :], params.v_max)

    return _refined_deviation(commands, lo, hi, vel, nb, nb_ok, ob, ob_ok, params)


def _refined_deviation(commands: Callable[[NDArray[np.float64]], NDArray[np.float64]],
                       lo: NDArray[np.float64], hi: NDArray[np.float64],
                       vel: NDArray[np.float64], nb: NDArray[np.float64],
                       nb_ok: NDArray[np.bool_], ob: NDArray[np.float64],
                       ob_ok: NDArray[np.bool_], params: Params) -> NDArray[np.float64]:
    """The least distance (units/s) from each recorded command ``vel`` (r, 2) to the law's
    commands over a free parameter in ``[lo, hi]`` (r,): ``commands`` maps a grid (r, G) of
    the parameter to commands (r, G, 2) before the safety step; a grid refined ``_ROUNDS``
    times around its best point (rule 3)."""
    for _round in range(_ROUNDS):
        grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, _GRID)[None, :]
        cand = commands(grid)
        if params.safety != "off":
            flat = safe_velocity(cand.reshape(-1, 2), np.repeat(nb, _GRID, axis=0),
                                 np.repeat(nb_ok, _GRID, axis=0), np.repeat(ob, _GRID, axis=0),
                                 np.repeat(ob_ok, _GRID, axis=0), params)
            cand = flat.reshape(cand.shape)
        dev = np.hypot(*np.moveaxis(cand - vel[:, None, :], -1, 0))
        best = np.argmin(dev, axis=1)
        step = (hi - lo) / (_GRID - 1)
        centre = lo + best * step
        lo, hi = np.maximum(lo, centre - step), np.minimum(hi, centre + step)
    out: NDArray[np.float64] = dev[np.arange(len(vel)), best]
    return out


def audit_pairs(pairs: list[Pair], scenario: Scenario, unpaired: dict[tuple[str, int], int],
                times: dict[tuple[str, int], list[tuple[int, float]]],
                tol: float = DEFAULT_TOL, slack: float = DEFAULT_SLACK,
                period: float | None = None) -> AuditResult:
    """Every robot's verdict (rule 4).

    Args:
        pairs: From ``collect_pairs``.
        scenario: Gives the control parameters and the nominal agent rate.
        unpaired: From ``collect_pairs``.
        times: From ``collect_pairs``.
        tol: Tolerance, units/s.
        slack: Period slack (>= 1).
        period: Force this period for every robot instead of estimating it.

    Raises:
        ConfigError: for a tolerance that is not >= 0 or a slack below 1.
    """
    if not (tol >= 0 and math.isfinite(tol)):
        raise ConfigError(f"--tol must be a finite number >= 0, got {tol}")
    if not (slack >= 1 and math.isfinite(slack)):
        raise ConfigError(f"--slack must be >= 1, got {slack}")
    if period is not None and not (period > 0 and math.isfinite(period)):
        raise ConfigError(f"--period must be > 0, got {period}")
    base = scenario.params()
    law = scenario.controller()
    nominal = 1.0 / float(scenario.runtime.agent_rate_hz)
    spread = float(scenario.runtime.rate_spread)
    by_robot: dict[tuple[str, int], list[Pair]] = defaultdict(list)
    for p in pairs:
        by_robot[(p.swarm, p.robot)].append(p)
    rows = []
    for key in sorted(set(by_robot) | set(unpaired)):
        mine = sorted(by_robot.get(key, []), key=lambda p: p.seq)
        est = period or estimate_period(times.get(key, []))
        robot_slack = slack
        if est is None:  # one command: the nominal period, widened by the rate spread
            est = nominal
            robot_slack = slack / (1.0 - spread) if spread < 1 else slack * 2
        held = [is_hold(p.vel, p.waited, est, robot_slack) for p in mine]
        mine = [p for p, h in zip(mine, held, strict=True) if not h]  # rule 1: holds too
        dev = (pair_deviations(mine, replace(base, period=est), robot_slack, law) if mine
               else np.zeros(0))
        bad = dev > tol
        rows.append(RobotAudit(
            swarm=key[0], robot=key[1], pairs=len(mine),
            unpaired=unpaired.get(key, 0) + sum(held),
            period=est, worst=float(dev.max()) if len(dev) else 0.0,
            mean=float(dev.mean()) if len(dev) else 0.0, bad=int(bad.sum()),
            first_bad_seq=int(mine[int(np.argmax(bad))].seq) if bad.any() else None))
    return AuditResult(robots=tuple(rows), tol=tol, slack=slack)


def audit_recording(path: str, tol: float = DEFAULT_TOL, slack: float = DEFAULT_SLACK,
                    period: float | None = None) -> AuditResult:
    """Audits a recording file (rules 1-4).

    Raises:
        RecordingError: for a missing or foreign file, a recording without scenario metadata,
            or one without any sense-exchange/command pair.
    """
    scenario = read_scenario(path, why="the audit needs the control parameters the agents ran")
    pairs, unpaired, times = collect_pairs(
        iter_messages(path, types=("sense_exchange", "command")))
    if not pairs:
        raise RecordingError(
            f"{path} has no sense-exchange/command pairs to audit (a tfa sim recording has "
            f"none: record a tfa spawn run, whose recorder keeps tfa/<swarm>/world/served/* "
            f"and tfa/<swarm>/cmd/*)")
    return audit_pairs(pairs, scenario, unpaired, times, tol, slack, period)
