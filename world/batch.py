"""The vectorised batch simulator: n robots under the TFA law, one physics tick at a time.

Rules:
1. It owns the ground truth of a batch run (positions, velocities, time). Kinematics are the
   world service's (``world.physics``): p += v·dt, v held for the tick (zero-order hold),
   clamped to control.v_max.
2. The law is the scenario's ``control.law`` (``Scenario.controller()``, period = dt), the very
   code the agent processes run. TFA (``agents.controller.decide_batch``) runs in its two
   steps: ``nominal_batch`` on the pair that ``world.neighbour_search`` selects (exact,
   SR-limited), then ``safe_velocity`` on the robots within the law's ``safety_range``
   (``world.sensing.nearby``); with ``needs_all_neighbours`` (``arrival = "settle"``) it gets
   every robot within SR, as a world reply lists them. A law that is not ``pair_only`` (the
   baselines of ``agents.laws``) gets every robot within SR and, as the world's version-2
   reply gives, its own velocity and the relative velocities v_j − v_i (those applied in the
   last tick). Obstacles and target come from ``world.sensing``, so a robot here senses what
   the world service would tell it.
3. Other paths. A ``[sensor]`` model senses robot by robot through the world's own path
   (``world.sensed``) and sensor stream; ``batch.timing = "processes"`` is ``world.twin``'s
   ``TwinSim``, each robot on its agent's clock; both run TFA only (``world.runners``).
   ``batch.kernel``: the compiled copy of the paper's law (``world.kernel``, equal to it bit
   for bit) where ``world.runners.pick_kernel`` allows; ``BatchSim.kernel`` says which ran.
4. Every random draw (start box, which robots re-decide under ``batch.update_fraction``) comes
   from ``np.random.default_rng(seed)`` (sensor noise from ``world.sensed.sensor_rng(seed)``):
   same scenario and seed, same run, bit for bit. It reads no clock (but the benchmark timer
   a caller may hand in) and does no I/O but the optional progress bar of ``simulate``.
5. It does not know Zenoh, MCAP or the command line.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from agents.controller import (
    Decision,
    Params,
    decide_batch,
    flock_direction,
    needs_all_neighbours,
    nominal_batch,
    safe_velocity,
    safety_range,
)
from agents.laws import Controller
from protocol.errors import ConfigError, SimulationError
from protocol.messages import SenseReply, WorldState
from world.neighbour_search import NeighbourCache, SearchStats
from world.physics import advance, clamp_speed
from world.placement import start_positions
from world.runners import pick_kernel, tick_count
from world.sensed import sensed_velocities, sensor_rng
from world.sensing import (
    SpatialIndex,
    nearby,
    obstacle_points,
    relative_velocities,
    robot_at,
    sense_one_rows,
)
from world.sensor_model import SensorModel

if TYPE_CHECKING:
    from world.kernel import CompiledLaw
    from world.scenario import Scenario


class BatchSim:
    """A batch run of a scenario.

    Args:
        scenario: The validated scenario.
        seed: Seed of every random draw of this run.
        n: Number of robots; defaults to ``scenario.n``.

    Attributes:
        t: Simulated time, s (``tick · dt``).
        tick: Physics ticks done.
        positions: Shape ``(n, 2)``, world frame, units.
        velocities: Shape ``(n, 2)``, the velocity applied during the last tick, units/s.
        ids: Shape ``(n,)``, robot ids ``0..n-1``.
        obstacles: Shape ``(m, 3)``: ``cx, cy, r`` per disc.
        target: Shape ``(2,)``, the flocking target, or None.
        k0: Robots kept per cached K-nearest list, or a rising tuple of lengths scanned in turn
            (``world.neighbour_search``): a speed knob that never changes a result. None
            (default): everyone when n <= 64, else 24 (24 then 48 in flocking, where
            only the half disc SA_d counts).
        last_stats: Counters of the last ``decide_all`` (``world.neighbour_search.SearchStats``;
            compiled: ``full`` robots got a new list, ``fast`` kept theirs; phases
            ``grid`` and ``law``).
        kernel: ``"numpy"`` or ``"compiled"``: the path this run takes (``batch.kernel``).
        kernel_note: Why ``"auto"`` took the numpy path, or "".

    Raises:
        ConfigError: on a bad ``n``, or ``batch.kernel = "compiled"`` for a law the compiled
            kernel does not implement.
    """

    def __init__(self, scenario: Scenario, seed: int, n: int | None = None) -> None:
        n = scenario.n if n is None else n
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ConfigError(f"n must be a positive integer, got {n!r}")
        self.scenario = scenario
        self.seed = int(seed)
        self.params: Params = scenario.params()
        self.controller: Controller = scenario.controller()
        self.dt = float(scenario.scenario.dt)
        self.sr = float(scenario.swarm.sr)
        self.v_max = float(scenario.control.v_max)
        self.update_fraction = float(scenario.batch.update_fraction)
        self.rng = np.random.default_rng(self.seed)
        self.positions = start_positions(scenario, self.rng, int(n))
        self.velocities = np.zeros_like(self.positions)
        self.ids = np.arange(int(n), dtype=np.int64)
        geometry = scenario.geometry()
        self.obstacles = geometry.obstacles
        self.target = geometry.target
        self.t, self.tick = 0.0, 0
        self.k0: int | tuple[int, ...] | None = None
        self.last_stats = SearchStats()
        self.clock: Callable[[], float] | None = None
        self._cache: NeighbourCache | None = None
        self._index: tuple[NDArray[np.float64], SpatialIndex] | None = None
        #: The ``[sensor]`` model and its generator: the Zenoh world's stream for this seed.
        self.sensor = SensorModel(**dataclasses.asdict(scenario.sensor))
        self.sensor_rng = sensor_rng(self.seed)
        self.kernel, self.kernel_note = pick_kernel(scenario, self.params)
        self._compiled: CompiledLaw | None = None
        if self.kernel == "compiled":
            from world.kernel import CompiledLaw

            self._compiled = CompiledLaw(self.params, self.sr, self.obstacles, self.target)

    @property
    def n(self) -> int:
        return len(self.positions)

    # -- sensing -------------------------------------------------------------------------------

    def sense(self, i: int, velocities: bool = False) -> SenseReply:
        """What robot ``i`` senses now (``world.sensing.sense_one``), as a reply with seq = tick;
        with ``velocities`` the version-2 reply, as ``world.core`` gives it."""
        # Rebuilt whenever the positions differ from its own (also after an in-place edit).
        if self._index is None or not np.array_equal(self._index[0], self.positions):
            self._index = (self.positions.copy(), SpatialIndex(self.positions.copy()))
        seen, nb, ob, tg = sense_one_rows(self._index[1], int(i), self.sr, self.obstacles,
                                          self.target)
        own = rel = None
        if velocities:
            rel = relative_velocities(self.velocities, int(i), seen)
            own = (float(self.velocities[i, 0]), float(self.velocities[i, 1]))
        return SenseReply(id=int(self.ids[i]), seq=self.tick, t=self.t, neighbours=nb, obstacles=ob,
                          target=None if tg is None else (float(tg[0]), float(tg[1])),
                          velocity=own, neighbour_velocities=rel)

    # -- the law -------------------------------------------------------------------------------

    def _decide_rows(self, rows: NDArray[np.intp]) -> tuple[Decision, NDArray[np.intp],
                                                            NDArray[np.intp]]:
        pos = self._sensed_positions()
        if self._compiled is not None:
            every = len(rows) == len(pos)  # rows are always increasing, so this is arange(n)
            out = self._compiled.decide(pos, None if every else rows, clock=self.clock)
            self.last_stats = self._compiled.stats(len(rows))
            return out
        if len(self.obstacles):
            obs_pts, obs_ok = obstacle_points(pos, self.obstacles, self.sr)
        else:
            obs_pts, obs_ok = np.zeros((len(pos), 0, 2)), np.zeros((len(pos), 0), bool)
        rel_target = None if self.target is None else self.target[None, :] - pos
        if not self.controller.spec.pair_only:
            return self._decide_sensed(rows, obs_pts, obs_ok, rel_target)

        def decide(sub: NDArray[np.intp], rel: NDArray[np.float64],
                   valid: NDArray[np.bool_]) -> Decision:
            tgt = None if rel_target is None else rel_target[sub]
            return nominal_batch(rel, valid, obs_pts[sub], obs_ok[sub], tgt, self.params)

        if needs_all_neighbours(self.params):
            index, found = nearby(pos, rows, self.sr, self.sr)
            dec = decide_batch(found.rel, found.valid, obs_pts[rows], obs_ok[rows],
                               None if rel_target is None else rel_target[rows], self.params)
            self.last_stats = SearchStats(full=len(rows))
            return dec, robot_at(index, dec.i1), robot_at(index, dec.i2)
        ahead = None
        if self.params.mode == "flock" and rel_target is not None:
            ahead = flock_direction(rel_target)  # the law's own SA_d direction
        n = len(pos)
        if self.k0 is not None:
            levels: tuple[int, ...] = (self.k0,) if isinstance(self.k0, int) else tuple(self.k0)
        elif n <= 64:
            levels = (n - 1,)
        else:
            levels = (24,) if ahead is None else (24, 48)
        if self._cache is None or self._cache.levels != tuple(sorted({max(1, k) for k in levels})):
            self._cache = NeighbourCache(self.sr, k=levels)
        stats = SearchStats()
        out = self._cache.decide(pos, rows, decide, ahead, clock=self.clock, stats=stats)
        self.last_stats = stats
        if self.params.safety == "off":
            return out
        _, near = nearby(pos, rows, safety_range(self.params), self.sr)
        vel = safe_velocity(out[0].velocity, near.rel, near.valid, obs_pts[rows], obs_ok[rows],
                            self.params)
        dec = Decision(velocity=vel, goal=out[0].goal, i1=out[0].i1, i2=out[0].i2)
        return dec, out[1], out[2]

    def _decide_sensed(self, rows: NDArray[np.intp], obs_pts: NDArray[np.float64],
                       obs_ok: NDArray[np.bool_], rel_target: NDArray[np.float64] | None
                       ) -> tuple[Decision, NDArray[np.intp], NDArray[np.intp]]:
        """A law that is not ``pair_only``, on every robot within SR (rule 2)."""
        index, found = nearby(self.positions, rows, self.sr, self.sr)
        vel = self.velocities
        rel_vel = np.where(found.valid[..., None], vel[np.maximum(index, 0)]
                           - vel[rows][:, None, :], 0.0)
        tgt = None if rel_target is None else rel_target[rows]
        dec = self.controller.decide_batch(found.rel, found.valid, obs_pts[rows], obs_ok[rows],
                                           tgt, velocity=vel[rows], neighbour_velocities=rel_vel)
        none = np.full(len(rows), -1, dtype=np.intp)
        return dec, none, none.copy()

    def _sensed_positions(self) -> NDArray[np.float64]:
        """The positions, once checked finite: the law cannot sense around a nan."""
        if not np.isfinite(self.positions).all():
            raise SimulationError(f"tick {self.tick}: non-finite positions, cannot sense")
        return self.positions

    def _law(self, rows: NDArray[np.intp]) -> NDArray[np.float64]:
        """Commands of ``rows``, a new array of shape ``(r, 2)``: with a ``[sensor]`` model,
        robot by robot through the world's sense path (``world.sensed``), else vectorised."""
        if self.sensor.ideal:
            return np.array(self._decide_rows(rows)[0].velocity)
        index = SpatialIndex(self.positions.copy())
        return sensed_velocities(index, rows, self.sr, self.obstacles, self.target, self.sensor,
                                 self.sensor_rng, [self.params] * len(rows))

    def decide_all(self) -> Decision:
        """The TFA law for every robot now, with exact SR-limited neighbour selection.

        Returns:
            A ``Decision`` of shape ``(n, ...)``. Here the candidates of each robot are the
            whole swarm, so ``i1``/``i2`` are robot indices (= ids) of s1 and s2, -1 when s1 is
            the virtual flocking point or a neighbour is absent.
        """
        dec, s1, s2 = self._decide_rows(np.arange(self.n))
        return Decision(velocity=dec.velocity, goal=dec.goal, i1=s1, i2=s2)

    # -- physics -------------------------------------------------------------------------------

    def step(self, velocities: NDArray[np.float64] | None = None) -> None:
        """One physics tick of dt.

        Args:
            velocities: Shape ``(n, 2)``, units/s: external commands, held for the tick and
                clamped to ``control.v_max``. When None the law decides: every robot, or with
                ``batch.update_fraction`` < 1 a random subset (seeded) while the others keep
                their last velocity.

        Raises:
            SimulationError: on non-finite commands or positions.
        """
        n = self.n
        new, finite = None, None
        if velocities is not None:
            vel = np.asarray(velocities, dtype=np.float64)
            if vel.shape != (n, 2):
                raise SimulationError(f"velocities must have shape ({n}, 2), got {vel.shape}")
            if not np.isfinite(vel).all():
                raise SimulationError(f"tick {self.tick}: non-finite velocity command")
            vel = clamp_speed(vel, self.v_max)
        elif self.update_fraction >= 1.0 and self.sensor.ideal and self._compiled is not None:
            vel, new, finite = self._compiled.move(self._sensed_positions(), self.dt,
                                                   clock=self.clock)  # and moves them
            self.last_stats = self._compiled.stats(n)
        else:
            if self.update_fraction < 1.0:
                rows = np.flatnonzero(self.rng.random(n) < self.update_fraction)
            else:
                rows = np.arange(n)
            if rows.size == n:  # every robot: the law's new array is the tick's
                vel = self._law(rows)
            else:
                vel = self.velocities.copy()
                if rows.size:
                    vel[rows] = self._law(rows)
        self._move(vel, new, finite)

    def _move(self, vel: NDArray[np.float64], new: NDArray[np.float64] | None = None,
              finite: bool | None = None) -> None:
        """The tick's end: robots move by ``vel`` ((n, 2), units/s) for dt; SimulationError
        when a position becomes non-finite. ``new`` and ``finite``: those positions, and
        whether they are finite, when the compiled law computed them."""
        if new is None:
            new = advance(self.positions, vel, self.dt)
        if not (np.isfinite(new).all() if finite is None else finite):
            bad = int(np.flatnonzero(~np.isfinite(new).all(axis=1))[0])
            raise SimulationError(f"tick {self.tick}: robot {bad} position became non-finite")
        self.positions, self.velocities = new, vel
        self.tick += 1
        self.t = self.tick * self.dt

    def state(self) -> WorldState:
        """Ground truth now, as the world service would publish it (every robot alive)."""
        return WorldState(t=self.t, tick=self.tick, ids=self.ids.astype(np.uint32),
                          pos=self.positions.copy(), vel=self.velocities.copy(),
                          alive=np.ones(self.n, dtype=bool))


@dataclass(frozen=True)
class Run:
    """A recorded batch run.

    Attributes:
        scenario: The scenario it ran.
        seed: Its seed.
        times: Shape ``(T,)``, s, the recorded instants (tick 0 first, the last tick last).
        positions: Shape ``(T, n, 2)``, world frame, units.
        velocities: Shape ``(T, n, 2)``, units/s, the velocity applied in the tick ending there.
    """

    scenario: Scenario
    seed: int
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]


def simulate(scenario: Scenario, seed: int, *, n: int | None = None,
             duration: float | None = None, record_every: int = 1, progress: bool = False,
             on_state: Callable[[WorldState], None] | None = None,
             keep_history: bool = True) -> Run:
    """Runs a scenario in the batch simulator.

    Args:
        scenario: The scenario.
        seed: Seed of every random draw.
        n: Number of robots (default ``scenario.n``).
        duration: Simulated seconds (default ``scenario.duration``); ``round(duration/dt)`` ticks.
        record_every: Record tick 0, every ``record_every``-th tick, and always the last tick.
        progress: Show a rich progress bar on stderr.
        on_state: Called with the ``WorldState`` of each recorded tick, in order.
        keep_history: Keep every recorded state in the returned ``Run``; with False (huge runs
            streamed through ``on_state``) it holds only the last state.

    Returns:
        The ``Run``.

    Raises:
        ConfigError: a bad argument, or a scenario key the batch simulator cannot apply
            (``world.runners``).
    """
    from world.runners import check_runner
    from world.twin import make_sim

    check_runner(scenario, "batch")
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ConfigError(f"record_every must be an integer >= 1, got {record_every!r}")
    ticks = tick_count(scenario, duration)
    sim = make_sim(scenario, seed, n)
    times: list[float] = []
    pos: list[NDArray[np.float64]] = []
    vel: list[NDArray[np.float64]] = []

    def record() -> None:
        if keep_history:
            times.append(sim.t)
            pos.append(sim.positions.copy())
            vel.append(sim.velocities.copy())
        if on_state is not None:
            on_state(sim.state())

    bar = None
    if progress:
        from rich.console import Console
        from rich.progress import Progress

        bar = Progress(console=Console(stderr=True), transient=True)
    try:
        task = None
        if bar is not None:
            bar.start()
            task = bar.add_task(f"{scenario.name} n={sim.n}", total=ticks)
        record()
        for k in range(1, ticks + 1):
            sim.step()
            if k % record_every == 0 or k == ticks:
                record()
            if bar is not None and task is not None:
                bar.update(task, completed=k)
    finally:
        if bar is not None:
            bar.stop()
    if not keep_history:
        times, pos, vel = [sim.t], [sim.positions.copy()], [sim.velocities.copy()]
    return Run(scenario=scenario, seed=int(seed), times=np.asarray(times, dtype=np.float64),
               positions=np.stack(pos), velocities=np.stack(vel))
