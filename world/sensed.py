"""The world's sense path and the agent's law, robot by robot, for the batch simulator.

Rules:
1. One robot's decision is computed exactly as a ``tfa spawn`` run computes it: the world's
   ``world.sensing.sense_one`` on the positions of the last physics tick, the world's
   ``world.sensor_model.SensorModel.apply`` drawing from the sensor generator, the world's
   reply limits (``world.replies.nearest_rows``), then the agent's ``agents.controller.decide``
   with the robot's own ``Params``.
2. Robots are served in the order given (the order the world would receive their queries), so
   the sensor generator is advanced in that order: same order, same draws, same bytes.
3. No clock, no I/O; the generator is the caller's (``SENSOR_STREAM``, seeded like the world's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from agents.controller import Observation, Params, decide
from protocol.messages import MAX_OBSTACLES, MAX_SENSED
from world.replies import nearest_rows
from world.sensing import SpatialIndex, sense_one
from world.sensor_model import SensorModel

#: The second word of the sensor generator's seed, as in ``world.core.WorldCore``.
SENSOR_STREAM = 0x5E5


def sensor_rng(seed: int) -> np.random.Generator:
    """The sensor generator of a run with ``seed``: the very stream the Zenoh world draws."""
    return np.random.default_rng([int(seed), SENSOR_STREAM])


def sensed_velocities(index: SpatialIndex, rows: Sequence[int] | NDArray[np.intp], sr: float,
                      obstacles: NDArray[np.float64], target: NDArray[np.float64] | None,
                      sensor: SensorModel, rng: np.random.Generator,
                      params: Sequence[Params]) -> NDArray[np.float64]:
    """The commands of robots ``rows``, each sensed through the world's sensor model (rule 1).

    Args:
        index: The spatial index of the positions the robots sense (the last physics tick).
        rows: Shape ``(r,)``, the deciding robots, in query order.
        sr: Sensing range, units.
        obstacles: Shape ``(m, 3)`` discs ``cx, cy, r``.
        target: Shape ``(2,)`` world-frame target, or None.
        sensor: The ``[sensor]`` model.
        rng: The sensor generator (advanced unless ``sensor.ideal``).
        params: One ``Params`` per row (each robot's own period).

    Returns:
        Shape ``(r, 2)``: commanded velocities, units/s, world frame. A compass bias rotates
        the robot's view, so its command (in its compass frame) is applied unrotated, as the
        world applies the command a biased agent sends.
    """

    out = np.zeros((len(rows), 2))
    for k, i in enumerate(rows):
        nb, ob, tg = sense_one(index, int(i), sr, obstacles, target)
        nb, ob, tg = sensor.apply(rng, nb, ob, tg)
        nb, ob = nearest_rows(nb, MAX_SENSED), nearest_rows(ob, MAX_OBSTACLES)
        out[k] = decide(Observation(neighbours=nb, obstacles=ob, target=tg), params[k])
    return out
