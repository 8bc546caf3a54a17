"""Olfati-Saber's flocking law (2006): the α-lattice with β-agents and a γ-agent, as a velocity.

R. Olfati-Saber, "Flocking for multi-agent dynamic systems: algorithms and theory", IEEE
Trans. Automatic Control 51(3):401–420, 2006. Algorithm 1 (α-agents only) in aggregation,
Algorithm 3 (α + β + γ) in flocking.

Rules:
1. Pure, broadcasting numpy: no clock, no RNG, no I/O. Same interface as the TFA law
   (``agents.laws.LawFn``); every vector is in the robot's compass frame (robot at the origin).
2. Like TFA's ``decide_batch``, the command then passes the law's safety step
   (``agents.controller.safe_velocity``: unchanged with ``control.safety = "off"``, the
   paper; a barrier certificate on the sensed positions otherwise), so ``control.safety``
   means the same for every law.
3. It needs velocities: the robot's own (``velocity``, measured by the world or the bridge and
   carried by the sense reply) and each sensed robot's velocity relative to it
   (``neighbour_velocities``, p_j − p_i). Missing velocities are read as zero: the consensus
   and damping terms then vanish and the law is the gradient part alone.

The law (q positions, p velocities, z ∈ R²; all relative to robot i, so q_j − q_i = the sensed
point and p_j − p_i = the sensed relative velocity):

* σ-norm ‖z‖_σ = (√(1 + ε‖z‖²) − 1)/ε, its gradient σ_ε(z) = z/√(1 + ε‖z‖²) (eq. 8–9).
* Bump ρ_h(s) = 1 on [0, h), ½(1 + cos(π(s − h)/(1 − h))) on [h, 1], 0 beyond (eq. 10).
* Action φ(s) = ½[(a + b)σ₁(s + c) + (a − b)], σ₁(s) = s/√(1 + s²), c = |a − b|/√(4ab);
  φ_α(s) = ρ_h(s/r_α)·φ(s − d_α), with r_α = ‖r‖_σ and d_α = ‖d‖_σ (eq. 15–16).
* α-term  u^α = c₁^α Σ_j φ_α(‖q_j − q_i‖_σ)·n_ij + c₂^α Σ_j a_ij(q)(p_j − p_i), with
  n_ij = σ_ε(q_j − q_i) and a_ij = ρ_h(‖q_j − q_i‖_σ / r_α), over robots with ‖q_j − q_i‖ < r.
* β-term (obstacles, eq. 56–59). For each sensed disc the β-agent is the nearest point q̂ of
  its boundary: exactly the point the sense reply carries, so q̂ − q_i is that point. Its
  velocity is p̂ = μ·P·p_i with P = I − a aᵀ, a the unit normal of the disc at q̂, and
  μ = R/‖q_i − y‖. The reply gives q̂ but not the radius R, so μ = 1 (the paper's wall,
  R → ∞): p̂ − p_i = −(a·p_i)a, the robot's velocity toward the obstacle.
  u^β = c₁^β Σ_k φ_β(‖q̂_k − q_i‖_σ)·σ_ε(q̂_k − q_i) + c₂^β Σ_k b_k (p̂_k − p_i), with
  φ_β(s) = ρ_h(s/d_β)(σ₁(s − d_β) − 1), b_k = ρ_h(‖q̂_k − q_i‖_σ/d_β), d_β = ‖d'‖_σ, h = 0.9.
* γ-term (navigation to the target q_r, static so p_r = 0; the σ₁ form of eq. 61, which keeps
  the pull bounded far from the target): u^γ = −c₁^γ σ₁(q_i − q_r) − c₂^γ p_i, with σ₁(z) =
  z/√(1 + ‖z‖²) on vectors. The robot frame gives q_i − q_r = −target.

From acceleration to a velocity command. The paper's agents are double integrators
(q̇ = p, ṗ = u). A robot here takes velocity commands held for one control period T
(``Params.period``), so the command is one step of ṗ = u from the robot's own sensed velocity
p_i (``agents.laws.integrator``): u is split into u = f − M·p_i, where M = (c₂^α Σ_j a_ij +
c₂^γ) I + c₂^β Σ_k b_k a_k a_kᵀ gathers every term linear in the robot's own velocity and f the
rest (the gradients, and c₂^α Σ_j a_ij p_j with p_j = p_i + (p_j − p_i) as sensed), and
v_cmd = clip((I + T·M)⁻¹ (p_i + T·f), v_max). Taking the own-velocity terms at the end of the
step keeps it stable in a crowd: with ten neighbours the consensus gain alone is
10·c₂^α ≈ 35 /s, and an explicit step at T = 0.1 s diverges (T·35 > 2), leaving robots jittering
at full speed. As T → 0 both steps are the paper's law. The law stays pure (velocity in,
command out): it keeps no state between ticks; the world's measured velocity is the
integrator's state.

Parameters (``OlfatiSaberGains``). From the paper's simulations (section VIII): ε = 0.1,
a = b = 5 (so c = 0), h = 0.2 for φ_α and a_ij, h = 0.9 for φ_β and b_k, r = κ·d with κ = 1.2,
d' = 0.6·d and r' = 1.2·d'. Here d = d_u (the TFA lattice side) and r = 1.2·d_u unless the
scenario's ``[olfati_saber]`` table says otherwise. The paper fixes the gains only by rules:
c₁^α < c₁^γ < c₁^β and c₂^ν = 2√c₁^ν; our c₁^α = 3, c₁^γ = 20, c₁^β = 50 follow them, with
c₁^γ = 20 so that the γ-term's terminal speed √c₁^γ/2 ≈ 2.2 reaches the scenarios' v_max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import Decision, Params
from agents.laws.integrator import stepped_decision
from agents.vec import norm


@dataclass(frozen=True)
class OlfatiSaberGains:
    """The law's constants (module docstring); None distances derive from d_u.

    Attributes:
        d: Lattice distance, units; None: d_u.
        r: Interaction range, units; None: ``kappa``·d.
        kappa: r/d when r is None.
        d_obstacle: β-agent distance d', units; None: 0.6·d.
        epsilon: σ-norm parameter ε.
        a, b: Action function constants (0 < a <= b).
        h_alpha, h_beta: Bump parameters of the α- and β-terms.
        c1_alpha, c1_beta, c1_gamma: Gradient gains (c₂ = 2√c₁ each).
    """

    d: float | None = None
    r: float | None = None
    kappa: float = 1.2
    d_obstacle: float | None = None
    epsilon: float = 0.1
    a: float = 5.0
    b: float = 5.0
    h_alpha: float = 0.2
    h_beta: float = 0.9
    c1_alpha: float = 3.0
    c1_beta: float = 50.0
    c1_gamma: float = 20.0

    def __post_init__(self) -> None:
        if not 0 < self.a <= self.b:
            raise ValueError(f"the action function needs 0 < a <= b, got a={self.a}, b={self.b}")
        for name in ("h_alpha", "h_beta"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must lie in [0, 1), got {getattr(self, name)}")

    def lattice(self, d_u: float) -> tuple[float, float, float]:
        """``(d, r, d')`` in units for a swarm whose TFA side is ``d_u``."""
        d = float(self.d if self.d is not None else d_u)
        r = float(self.r if self.r is not None else self.kappa * d)
        return d, r, float(self.d_obstacle if self.d_obstacle is not None else 0.6 * d)


def sigma_norm(z: ArrayLike, epsilon: float) -> NDArray[np.float64]:
    """‖z‖_σ = (√(1 + ε‖z‖²) − 1)/ε of vectors ``z`` (..., 2); shape (...)."""
    z = np.asarray(z, dtype=np.float64)
    out: NDArray[np.float64] = (np.sqrt(1.0 + epsilon * np.sum(z * z, axis=-1)) - 1.0) / epsilon
    return out


def sigma_grad(z: ArrayLike, epsilon: float) -> NDArray[np.float64]:
    """σ_ε(z) = z/√(1 + ε‖z‖²), the gradient of the σ-norm; shape (..., 2)."""
    z = np.asarray(z, dtype=np.float64)
    out: NDArray[np.float64] = z / np.sqrt(1.0 + epsilon * np.sum(z * z, axis=-1))[..., None]
    return out


def bump(s: ArrayLike, h: float) -> NDArray[np.float64]:
    """ρ_h(s): 1 on [0, h), a cosine down to 0 on [h, 1], 0 outside [0, 1]; elementwise."""
    s = np.asarray(s, dtype=np.float64)
    falling = 0.5 * (1.0 + np.cos(np.pi * (s - h) / (1.0 - h)))
    out: NDArray[np.float64] = np.where((s >= 0) & (s < h), 1.0,
                                        np.where((s >= h) & (s <= 1.0), falling, 0.0))
    return out


def sigma_1(s: ArrayLike) -> NDArray[np.float64]:
    """σ₁(s) = s/√(1 + s²), elementwise on scalars."""
    s = np.asarray(s, dtype=np.float64)
    out: NDArray[np.float64] = s / np.sqrt(1.0 + s * s)
    return out


def phi_alpha(s: ArrayLike, r_alpha: float, d_alpha: float, gains: OlfatiSaberGains
              ) -> NDArray[np.float64]:
    """φ_α(s) = ρ_h(s/r_α)·φ(s − d_α), on σ-norms ``s``; elementwise."""
    a, b = gains.a, gains.b
    c = abs(a - b) / np.sqrt(4.0 * a * b)
    phi = 0.5 * ((a + b) * sigma_1(np.asarray(s) - d_alpha + c) + (a - b))
    out: NDArray[np.float64] = bump(np.asarray(s) / r_alpha, gains.h_alpha) * phi
    return out


def phi_beta(s: ArrayLike, d_beta: float, h: float) -> NDArray[np.float64]:
    """φ_β(s) = ρ_h(s/d_β)·(σ₁(s − d_β) − 1), on σ-norms ``s``; elementwise, <= 0."""
    s = np.asarray(s, dtype=np.float64)
    out: NDArray[np.float64] = bump(s / d_beta, h) * (sigma_1(s - d_beta) - 1.0)
    return out


def _zeros_like(points: NDArray[np.float64], given: ArrayLike | None) -> NDArray[np.float64]:
    if given is None:
        return np.zeros_like(points)
    return np.broadcast_to(np.asarray(given, dtype=np.float64), points.shape)


def dynamics(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
             obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
             velocity: ArrayLike | None = None, neighbour_velocities: ArrayLike | None = None,
             gains: object | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The control input u_i = u^α + u^β (+ u^γ when flocking), as u = f − M·p_i.

    Args:
        neighbours: Shape ``(n, K, 2)``, sensed robots (padded), units.
        neighbour_valid: Shape ``(n, K)``, bool.
        obstacles: Shape ``(n, M, 2)``, nearest obstacle points, units.
        obstacle_valid: Shape ``(n, M)``, bool.
        target: Shape ``(n, 2)``, target relative to each robot, or None.
        params: Gives d_u and the mode (aggregation ignores the target).
        velocity: Shape ``(n, 2)``, each robot's own velocity p_i, units/s; None: zero.
        neighbour_velocities: Shape ``(n, K, 2)``, p_j − p_i, units/s; None: zero.
        gains: An ``OlfatiSaberGains``; None: the defaults.

    Returns:
        ``(f, M)``: shape ``(n, 2)`` units/s², and ``(n, 2, 2)`` 1/s (module docstring).
    """
    if gains is not None and not isinstance(gains, OlfatiSaberGains):
        raise TypeError(f"olfati_saber takes OlfatiSaberGains, got {type(gains).__name__}")
    g = gains or OlfatiSaberGains()
    eps = g.epsilon
    q = np.asarray(neighbours, dtype=np.float64)
    n = q.shape[0]
    p_rel = _zeros_like(q, neighbour_velocities)
    p_i = np.zeros((n, 2)) if velocity is None else np.asarray(velocity, np.float64).reshape(n, 2)
    d, r, d_obs = g.lattice(params.d_u)
    r_alpha, d_alpha = float(sigma_norm([r, 0.0], eps)), float(sigma_norm([d, 0.0], eps))
    s = sigma_norm(q, eps)
    near = np.asarray(neighbour_valid, dtype=bool) & (norm(q) < r)
    grad = np.where(near, phi_alpha(s, r_alpha, d_alpha, g), 0.0)
    adj = np.where(near, bump(s / r_alpha, g.h_alpha), 0.0)
    c2a = 2.0 * np.sqrt(g.c1_alpha)
    f = g.c1_alpha * np.einsum("nk,nkd->nd", grad, sigma_grad(q, eps))
    # c₂^α Σ a_ij (p_j − p_i) = c₂^α Σ a_ij (p_i + rel_j) − (c₂^α Σ a_ij) p_i
    f = f + c2a * np.einsum("nk,nkd->nd", adj, p_rel + p_i[:, None, :])
    damp = (c2a * adj.sum(axis=1))[:, None, None] * np.eye(2)

    ob = np.asarray(obstacles, dtype=np.float64).reshape(n, -1, 2)
    if ob.shape[1]:
        d_beta = float(sigma_norm([d_obs, 0.0], eps))
        sb = sigma_norm(ob, eps)
        ok = np.asarray(obstacle_valid, dtype=bool).reshape(n, -1) & (norm(ob) > 0)
        push = np.where(ok, phi_beta(sb, d_beta, g.h_beta), 0.0)
        brake = np.where(ok, bump(sb / d_beta, g.h_beta), 0.0)
        a_k = -ob / np.where(ok, norm(ob), 1.0)[..., None]       # unit normal, disc -> robot
        f = f + g.c1_beta * np.einsum("nk,nkd->nd", push, sigma_grad(ob, eps))
        # c₂^β b_k (p̂_k − p_i) = −c₂^β b_k a_k a_kᵀ p_i (μ = 1, module docstring)
        damp = damp + 2.0 * np.sqrt(g.c1_beta) * np.einsum("nk,nkd,nke->nde", brake, a_k, a_k)

    if params.mode == "flock" and target is not None:
        tgt = np.asarray(target, dtype=np.float64).reshape(n, 2)
        f = f + g.c1_gamma * tgt / np.sqrt(1.0 + np.sum(tgt * tgt, axis=-1))[:, None]
        damp = damp + 2.0 * np.sqrt(g.c1_gamma) * np.eye(2)
    return f, damp


def acceleration(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                 obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
                 velocity: ArrayLike | None = None, neighbour_velocities: ArrayLike | None = None,
                 gains: object | None = None) -> NDArray[np.float64]:
    """The paper's u_i at the sensed velocity, f − M·p_i, shape ``(n, 2)``, units/s²."""
    f, damp = dynamics(neighbours, neighbour_valid, obstacles, obstacle_valid, target, params,
                       velocity=velocity, neighbour_velocities=neighbour_velocities, gains=gains)
    n = f.shape[0]
    p_i = np.zeros((n, 2)) if velocity is None else np.asarray(velocity, np.float64).reshape(n, 2)
    out: NDArray[np.float64] = f - np.einsum("nde,ne->nd", damp, p_i)
    return out


def decide_batch(neighbours: ArrayLike, neighbour_valid: ArrayLike, obstacles: ArrayLike,
                 obstacle_valid: ArrayLike, target: ArrayLike | None, params: Params, *,
                 velocity: ArrayLike | None = None,
                 neighbour_velocities: ArrayLike | None = None,
                 gains: object | None = None) -> Decision:
    """Olfati-Saber's law for n robots: v_cmd = clip((I + T·M)⁻¹(p_i + T·f), v_max).

    Args:
        neighbours, neighbour_valid, obstacles, obstacle_valid, target, params: As
            ``agents.controller.decide_batch``.
        velocity, neighbour_velocities, gains: As ``dynamics``.

    Returns:
        The ``Decision``: ``goal`` is v_cmd·T (where the command heads within one period);
        ``i1``/``i2`` are -1 (the law selects no pair).
    """
    q = np.asarray(neighbours, dtype=np.float64)
    n = q.shape[0]
    p_i = np.zeros((n, 2)) if velocity is None else np.asarray(velocity, np.float64).reshape(n, 2)
    f, damp = dynamics(q, neighbour_valid, obstacles, obstacle_valid, target, params,
                       velocity=p_i, neighbour_velocities=neighbour_velocities, gains=gains)
    return stepped_decision(p_i, f, q, neighbour_valid, obstacles, obstacle_valid, params, damp)
