"""Lattice metrics of a swarm from positions only, the same for every control law.

Rules:
1. Pure numpy (and scipy's cKDTree): no clock, no RNG, no I/O. Non-finite rows are ignored.
2. They never use a law's own neighbour selection (TFA's pairs, say), so ``tfa compare`` can
   put TFA and the baselines side by side: a pair counts when its two robots are closer than
   the α-lattice's interaction range κ·d_u (Olfati-Saber 2006, κ = 1.2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

#: Interaction range of the lattice metrics, in d_u (Olfati-Saber's κ = r/d).
LATTICE_RANGE = 1.2
#: Relative tolerance of ``lattice_fraction``.
LATTICE_TOL = 0.1


def lattice_distances(positions: ArrayLike, d_u: float,
                      kappa: float = LATTICE_RANGE) -> NDArray[np.float64]:
    """Distances of every pair of robots closer than ``kappa``·d_u (the α-lattice's neighbours).

    The same for every law: it uses positions only, never a law's own neighbour selection.

    Args:
        positions: Shape ``(n, 2)``, units; non-finite rows are ignored.
        d_u: The lattice side, units.
        kappa: Range in units of d_u.

    Returns:
        Shape ``(P,)``, units, each pair once.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    pos = pos[np.isfinite(pos).all(axis=1)]
    if len(pos) < 2:
        return np.zeros(0)
    pairs = cKDTree(pos).query_pairs(kappa * d_u * (1.0 - 1e-12), output_type="ndarray")
    pairs = pairs.reshape(-1, 2)
    out: NDArray[np.float64] = np.hypot(*(pos[pairs[:, 0]] - pos[pairs[:, 1]]).T)
    return out[out < kappa * d_u]


def lattice_error(positions: ArrayLike, d_u: float) -> float:
    """Mean |d − d_u|/d_u over the pairs of ``lattice_distances`` (NaN without any pair)."""
    dist = lattice_distances(positions, d_u)
    return float(np.mean(np.abs(dist - d_u)) / d_u) if dist.size else float("nan")


def lattice_fraction(positions: ArrayLike, d_u: float, tol: float = LATTICE_TOL) -> float:
    """Fraction of the pairs of ``lattice_distances`` within ±``tol`` of d_u (NaN if none):
    the quasi-lattice test (Olfati-Saber 2006 calls a configuration a quasi α-lattice when its
    neighbours sit at d up to a small deviation)."""
    dist = lattice_distances(positions, d_u)
    return float(np.mean(np.abs(dist - d_u) <= tol * d_u)) if dist.size else float("nan")
