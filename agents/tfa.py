"""The goal point p_g of the Triangular Formation Algorithm (paper, section III).

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O. Every function takes arrays of shape
   ``(..., 2)`` and serves one robot or a whole batch.
2. Vectors are in the robot's compass-aligned frame: the robot is at the origin, x east, y north.

Readings of the paper (written down, as the brief asks):

* Irregular configurations. The pseudo-code ``calculatePg`` takes the centroid
  ``(0 + s1 + s2)/3`` when *any* of |s1 s2|, |s1|, |s2| exceeds 2·d_u; the prose only names
  |s1 s2|. The default ``irregular_rule="any_side"`` follows the pseudo-code;
  ``"neighbour_side"`` follows the prose (centroid only when |s1 s2| > 2·d_u).
* The regular case. The pseudo-code's branches (segment parallel to an axis, slope k > 0 or
  k < 0, robot above or below the line l through the origin) are one geometric rule: p_g is the
  apex at distance d_u from both neighbours, on the perpendicular bisector of s1 s2, on the
  robot's side of the segment. We compute it from the unit normal of s1 s2, so no slope is ever
  divided out and vertical segments need no special case.
* Collinear robot. When the robot lies exactly on the line through s1 and s2, the pseudo-code's
  ``ELSE`` branches pick the apex whose offset from p_c has a negative y component, or, for a
  vertical segment, a negative x component. We keep that choice, so the two agree everywhere.
* Coincident neighbours (s1 == s2). The pseudo-code's first test (``s1.x == s2.x``) treats them
  as a vertical segment: the apex is d_u east or west of p_c, toward the robot. We keep that too.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.vec import norm

IrregularRule = Literal["any_side", "neighbour_side"]
IRREGULAR_RULES: tuple[str, ...] = ("any_side", "neighbour_side")


def goal_position(s1: ArrayLike, s2: ArrayLike, d_u: ArrayLike,
                  irregular_rule: IrregularRule = "any_side") -> NDArray[np.float64]:
    """Computes the TFA goal point p_g of a robot at the origin.

    Args:
        s1: Shape ``(..., 2)``, first neighbour, robot frame, units.
        s2: Shape ``(..., 2)``, second neighbour, robot frame, units.
        d_u: Scalar or shape ``(...)``, the desired side length in units (> 0).
        irregular_rule: ``"any_side"`` (pseudo-code) or ``"neighbour_side"`` (prose); see the
            module docstring.

    Returns:
        Shape ``(..., 2)``: p_g in the robot frame, units.

    Examples:
        >>> goal_position([6.0, 0.0], [-6.0, 0.0], 10.0)  # collinear: the -y apex
        array([ 0., -8.])
        >>> np.round(goal_position([5.0, 5.0], [-5.0, 5.0], 10.0), 4)  # apex toward the robot
        array([ 0.    , -3.6603])
    """
    s1 = np.asarray(s1, dtype=np.float64)
    s2 = np.asarray(s2, dtype=np.float64)
    d_u = np.asarray(d_u, dtype=np.float64)
    seg = s2 - s1
    length = norm(seg)
    too_far = length > 2.0 * d_u
    if irregular_rule == "any_side":
        too_far = too_far | (norm(s1) > 2.0 * d_u) | (norm(s2) > 2.0 * d_u)
    elif irregular_rule != "neighbour_side":
        raise ValueError(f"irregular_rule must be one of {IRREGULAR_RULES}, got {irregular_rule!r}")

    pc = 0.5 * (s1 + s2)
    # Distance from p_c to the apex; clipped at 0 so the (discarded) irregular lanes stay finite.
    half = 0.5 * length
    h = np.sqrt(np.clip(d_u * d_u - half * half, 0.0, None))[..., None]

    # Unit normal of s1 s2; coincident neighbours count as a vertical segment (normal = +x).
    safe = np.where(length > 0.0, length, 1.0)[..., None]
    normal = np.stack([-seg[..., 1], seg[..., 0]], axis=-1) / safe
    normal = np.where((length > 0.0)[..., None], normal, np.array([1.0, 0.0]))

    # Which side of the segment the robot (origin) is on: sign of n·(0 - p_c).
    side = -(normal[..., 0] * pc[..., 0] + normal[..., 1] * pc[..., 1])
    # Collinear: the pseudo-code's ELSE branch, the normal with n_y < 0 (or n_x < 0 if n_y == 0).
    collinear_sign = np.where(normal[..., 1] != 0.0, -np.sign(normal[..., 1]),
                              -np.sign(normal[..., 0]))
    sign = np.where(side != 0.0, np.sign(side), collinear_sign)[..., None]
    apex = pc + sign * h * normal

    centroid = (s1 + s2) / 3.0
    goal: NDArray[np.float64] = np.where(too_far[..., None], centroid, apex)
    return goal
