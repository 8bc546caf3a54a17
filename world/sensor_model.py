"""The optional sensor model of the world service: noise, dropout, compass bias.

Rules:
1. Pure numpy; the random generator is passed in by the caller (seeded from the run's seed),
   so the same generator state gives the same distorted reply. No clock, no I/O.
2. Input and output are in the sensing robot's compass frame (robot at origin, x east, y north).
3. Order: dropout (each neighbour kept with probability ``1 - dropout``), then Gaussian noise of
   standard deviation ``noise_std`` on every neighbour and obstacle point (not on the target,
   a goal direction the robot is given), then the whole reply (neighbours, obstacles, target)
   rotated counter-clockwise by ``compass_bias_deg``: the robot's compass is off by that angle.
4. With all three at zero it returns its input unchanged and draws nothing from the generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class SensorModel:
    """The ``[sensor]`` table of a scenario.

    Attributes:
        noise_std: Standard deviation of the position noise per axis, units (>= 0).
        dropout: Probability that a neighbour is missing from a reply, in [0, 1].
        compass_bias_deg: Rotation of the whole reply, degrees, counter-clockwise.
    """

    noise_std: float = 0.0
    dropout: float = 0.0
    compass_bias_deg: float = 0.0

    @property
    def ideal(self) -> bool:
        """True when the model changes nothing."""
        return self.noise_std == 0 and self.dropout == 0 and self.compass_bias_deg == 0

    def apply(self, rng: np.random.Generator, neighbours: NDArray[np.float64],
              obstacles: NDArray[np.float64], target: NDArray[np.float64] | None
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        """Distorts one reply.

        Args:
            rng: The world's sensor generator (advanced by this call unless ``ideal``).
            neighbours: Shape ``(k, 2)`` relative positions, units.
            obstacles: Shape ``(m, 2)`` relative nearest obstacle points, units.
            target: Shape ``(2,)`` relative target, or None.

        Returns:
            ``(neighbours (k', 2), obstacles (m, 2), target (2,) or None)``, k' <= k.
        """
        nb, ob, tg, _, _ = self.apply_moving(rng, neighbours, obstacles, target)
        return nb, ob, tg

    def apply_moving(self, rng: np.random.Generator, neighbours: NDArray[np.float64],
                     obstacles: NDArray[np.float64], target: NDArray[np.float64] | None,
                     neighbour_velocities: NDArray[np.float64] | None = None,
                     velocity: NDArray[np.float64] | None = None
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                NDArray[np.float64] | None, NDArray[np.float64] | None,
                                NDArray[np.float64] | None]:
        """``apply`` with the reply's measured velocities (protocol version 2).

        A dropped neighbour drops its velocity row too, and the compass bias rotates the
        velocities like the positions; velocities get no noise. It draws exactly what
        ``apply`` draws, so the positions do not depend on whether velocities were asked for.

        Args:
            neighbour_velocities: Shape ``(k, 2)``, rows as ``neighbours``, units/s, or None.
            velocity: Shape ``(2,)``, the robot's own velocity, units/s, or None.

        Returns:
            ``apply``'s three, then the velocities (same shapes, rows kept as ``neighbours``).
        """
        if self.ideal:
            return neighbours, obstacles, target, neighbour_velocities, velocity
        nb = np.asarray(neighbours, dtype=np.float64).reshape(-1, 2)
        ob = np.asarray(obstacles, dtype=np.float64).reshape(-1, 2)
        rel = (None if neighbour_velocities is None
               else np.asarray(neighbour_velocities, dtype=np.float64).reshape(-1, 2))
        own = None if velocity is None else np.asarray(velocity, dtype=np.float64).reshape(2)
        if self.dropout > 0:
            keep = rng.random(len(nb)) >= self.dropout
            nb = nb[keep]
            rel = None if rel is None else rel[keep]
        if self.noise_std > 0:
            nb = nb + rng.normal(0.0, self.noise_std, nb.shape)
            ob = ob + rng.normal(0.0, self.noise_std, ob.shape)
        tg = None if target is None else np.asarray(target, dtype=np.float64).reshape(2)
        if self.compass_bias_deg != 0:
            a = math.radians(self.compass_bias_deg)
            rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            nb, ob = nb @ rot.T, ob @ rot.T
            tg = None if tg is None else rot @ tg
            rel = None if rel is None else rel @ rot.T
            own = None if own is None else rot @ own
        return nb, ob, tg, rel, own
