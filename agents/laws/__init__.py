"""Every control law behind one interface, by name: ``"tfa"`` and the baselines.

Rules:
1. A law is a pure broadcasting numpy function ``LawFn``: what n robots sense (padded, each in
   its own compass frame) and the shared ``agents.controller.Params`` in, a ``Decision`` out.
   Keyword arguments carry what only some laws use: the robot's own measured ``velocity``
   (n, 2), each sensed robot's relative velocity ``neighbour_velocities`` (n, K, 2) (both
   from the sense reply; None when the world does not measure them) and the law's ``gains``.
2. ``LAWS`` is the registry: the agent process, the batch simulator, the bridges (through the
   world's replies) and ``tfa audit`` look a law up here and never special-case one.
3. ``Law.pair_only`` says the law's decision depends only on the pair it selects (TFA), so a
   caller may hand it just that pair (``world.neighbour_search``); every other law gets all
   robots within SR, as the sense reply lists them.
4. ``Controller`` binds a law to its parameters; ``decide`` is one robot (a batch of one).
5. ``Law.one_robot`` is an optional path for one robot in plain Python floats (TFA's
   ``agents.fast.decide``), proven equal to the law's numpy definition by its own tests; the
   agent process runs it where it exists, and ``decide_batch`` on a batch of one elsewhere.
   ``Law.one_reply`` is an optional compiled path that reads a sense reply's bytes and gives
   the command in one call (TFA's ``agents.kernel.reply``, numba, imported only when called);
   where it reads a reply, the agent runs it instead of decoding and ``one_robot``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents import controller, fast
from agents.controller import Decision, Observation, Params
from agents.laws import olfati_saber, reynolds
from agents.laws.olfati_saber import OlfatiSaberGains
from agents.laws.reynolds import ReynoldsGains

#: ``law(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params, *,
#: velocity=None, neighbour_velocities=None, gains=None) -> Decision`` (rule 1).
LawFn = Callable[..., Decision]
#: ``one_robot(neighbours, obstacles, target, params) -> (vx, vy)``: points as ``(x, y)``
#: sequences in the robot's compass frame, target or None, units/s out (rule 5).
OneRobotFn = Callable[[Sequence[fast.Point], Sequence[fast.Point], fast.Point | None, Params],
                      fast.Vec]
#: ``one_reply(params)``: a reader ``payload -> (status, id, seq, vx, vy)`` (status 0: read and
#: decided; else the caller decodes the payload), or None for these params (rule 5).
OneReplyFn = Callable[[Params], Callable[[bytes], tuple[int, int, int, float, float]] | None]
Gains = OlfatiSaberGains | ReynoldsGains


def tfa(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
        obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
        velocity: ArrayLike | None = None, neighbour_velocities: ArrayLike | None = None,
        gains: object | None = None) -> Decision:
    """The TFA law, ``agents.controller.decide_batch``; it uses no velocity and no gains."""
    return controller.decide_batch(neighbours, neighbour_valid, obstacles, obstacle_valid,
                                   target, params)


@dataclass(frozen=True)
class Law:
    """One registered law.

    Attributes:
        name: Its name in ``control.law``.
        decide_batch: The law (``LawFn``).
        pair_only: Its decision depends only on the pair it selects (rule 3).
        uses_velocities: It reads ``velocity`` and ``neighbour_velocities``.
        dynamics: For a double-integrator law, its period-free input as ``(f, M)`` (same
            arguments; shapes ``(n, 2)`` units/s² and ``(n, 2, 2)`` 1/s): ``decide_batch``
            is then ``agents.laws.integrator.step_velocity(velocity, f, period, v_max, M)``.
            None for TFA.
        gains: The type of its ``gains``, or None (it takes none).
        source: The paper it comes from.
        one_robot: Its one-robot path in plain floats (rule 5), or None.
        one_reply: Its compiled reply reader (rule 5), or None.
    """

    name: str
    decide_batch: LawFn
    pair_only: bool
    uses_velocities: bool
    gains: type | None
    source: str
    dynamics: Callable[..., tuple[NDArray[np.float64], NDArray[np.float64]]] | None = None
    one_robot: OneRobotFn | None = None
    one_reply: OneReplyFn | None = None


def _tfa_reply(params: Params) -> Callable[[bytes], tuple[int, int, int, float, float]] | None:
    """TFA's ``one_reply``: ``agents.kernel.reply.bind``, imported here so that numba is loaded
    only by the processes that run a robot."""
    from agents.kernel.reply import bind
    return bind(params)


LAWS: dict[str, Law] = {law.name: law for law in (
    Law("tfa", tfa, pair_only=True, uses_velocities=False, gains=None,
        source="the TFA paper (agents.controller)", one_robot=fast.decide,
        one_reply=_tfa_reply),
    Law("olfati_saber", olfati_saber.decide_batch, pair_only=False, uses_velocities=True,
        gains=OlfatiSaberGains, source="Olfati-Saber 2006, α-lattice with β- and γ-agents",
        dynamics=olfati_saber.dynamics),
    Law("reynolds", reynolds.decide_batch, pair_only=False, uses_velocities=True,
        gains=ReynoldsGains, source="Reynolds 1987/1999, boids with seek",
        dynamics=reynolds.dynamics),
)}
LAW_NAMES: tuple[str, ...] = tuple(LAWS)
__all__ = ["LAWS", "LAW_NAMES", "Controller", "Gains", "Law", "LawFn", "OlfatiSaberGains",
           "OneReplyFn", "OneRobotFn",
           "ReynoldsGains", "get", "tfa"]


def get(name: str) -> Law:
    """The law called ``name``.

    Raises:
        KeyError: naming the known laws.
    """
    if name not in LAWS:
        raise KeyError(f"unknown law {name!r} (known: {', '.join(LAW_NAMES)})")
    return LAWS[name]


@dataclass(frozen=True)
class Controller:
    """A law with its parameters: what one robot (or a batch) runs.

    Attributes:
        law: The name of a law in ``LAWS``.
        params: The shared parameters (d_u, mode, v_max, period, margin, ...).
        gains: The law's own constants, or None for its defaults.
    """

    law: str
    params: Params
    gains: Any = None

    def __post_init__(self) -> None:
        spec = get(self.law)
        if self.gains is not None and (spec.gains is None or not isinstance(self.gains,
                                                                             spec.gains)):
            raise ValueError(f"law {self.law!r} does not take {type(self.gains).__name__}")

    @property
    def spec(self) -> Law:
        return LAWS[self.law]

    def with_period(self, period: float) -> Controller:
        """The same controller with another control period, s."""
        return replace(self, params=replace(self.params, period=period))

    def decide_batch(self, neighbours: ArrayLike, neighbour_valid: ArrayLike,
                     obstacles: ArrayLike, obstacle_valid: ArrayLike,
                     target: ArrayLike | None, *, velocity: ArrayLike | None = None,
                     neighbour_velocities: ArrayLike | None = None) -> Decision:
        """The law for n robots (shapes as ``LawFn``)."""
        return self.spec.decide_batch(neighbours, neighbour_valid, obstacles, obstacle_valid,
                                      target, self.params, velocity=velocity,
                                      neighbour_velocities=neighbour_velocities,
                                      gains=self.gains)

    def dynamics(self, neighbours: ArrayLike, neighbour_valid: ArrayLike,
                 obstacles: ArrayLike, obstacle_valid: ArrayLike,
                 target: ArrayLike | None, *, velocity: ArrayLike | None = None,
                 neighbour_velocities: ArrayLike | None = None
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A double-integrator law's ``(f, M)`` (``Law.dynamics``).

        Raises:
            ValueError: for a law without them (TFA).
        """
        fn = self.spec.dynamics
        if fn is None:
            raise ValueError(f"law {self.law!r} is not a double integrator")
        return fn(neighbours, neighbour_valid, obstacles, obstacle_valid, target, self.params,
                  velocity=velocity, neighbour_velocities=neighbour_velocities, gains=self.gains)

    def decide(self, observation: Observation) -> NDArray[np.float64]:
        """The law for one robot: shape ``(2,)`` velocity command, units/s, compass frame."""
        nb = np.asarray(observation.neighbours, dtype=np.float64).reshape(1, -1, 2)
        ob = np.asarray(observation.obstacles, dtype=np.float64).reshape(1, -1, 2)
        tgt = (None if observation.target is None
               else np.asarray(observation.target, dtype=np.float64).reshape(1, 2))
        vel = (None if observation.velocity is None
               else np.asarray(observation.velocity, dtype=np.float64).reshape(1, 2))
        rel = (None if observation.neighbour_velocities is None
               else np.asarray(observation.neighbour_velocities, np.float64).reshape(1, -1, 2))
        out = self.decide_batch(nb, np.ones(nb.shape[:2], bool), ob, np.ones(ob.shape[:2], bool),
                                tgt, velocity=vel, neighbour_velocities=rel)
        velocity: NDArray[np.float64] = out.velocity[0]
        return velocity
