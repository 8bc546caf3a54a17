"""A literal transcription of the paper's ``calculatePg`` pseudo-code, for tests only.

Branch for branch, comparison for comparison, as printed in section III: slopes, arctan, and the
exact ``==`` tests included. It is the reference that ``agents.tfa.goal_position`` must agree with.
"""

from __future__ import annotations

import math


def calculate_pg(s1: tuple[float, float], s2: tuple[float, float], d_u: float,
                 any_side: bool = True) -> tuple[float, float]:
    """The paper's TFA for one robot at the origin; returns p_g."""
    p_i = (0.0, 0.0)
    s1s2 = math.dist(s1, s2)
    pis1 = math.dist(p_i, s1)
    pis2 = math.dist(p_i, s2)
    irregular = d_u < s1s2 / 2 or (any_side and (d_u < pis1 / 2 or d_u < pis2 / 2))
    if irregular:
        return ((p_i[0] + s1[0] + s2[0]) / 3, (p_i[1] + s1[1] + s2[1]) / 3)
    pc = ((s1[0] + s2[0]) / 2, (s1[1] + s2[1]) / 2)
    pcpg = math.sqrt(max(d_u**2 - math.dist(pc, s1) ** 2, 0.0))
    if s1[0] == s2[0] or s1[1] == s2[1]:
        if s1[0] == s2[0]:
            if pc[0] < 0:
                return (pc[0] + pcpg, pc[1])
            return (pc[0] - pcpg, pc[1])
        if pc[1] < 0:
            return (pc[0], pc[1] + pcpg)
        return (pc[0], pc[1] - pcpg)
    k = (s1[1] - s2[1]) / (s1[0] - s2[0])
    y = k * pc[0]
    theta = abs(math.atan(k))
    if k > 0:
        if pc[1] < y:
            return (pc[0] - pcpg * math.sin(theta), pc[1] + pcpg * math.cos(theta))
        return (pc[0] + pcpg * math.sin(theta), pc[1] - pcpg * math.cos(theta))
    if pc[1] < y:
        return (pc[0] + pcpg * math.sin(theta), pc[1] + pcpg * math.cos(theta))
    return (pc[0] - pcpg * math.sin(theta), pc[1] - pcpg * math.cos(theta))
