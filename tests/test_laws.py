"""The baseline laws (``agents.laws``): their pieces, the interface they share with TFA.

Geometry is checked with hypothesis: the σ-norm and its gradient, the bump, rotation
equivariance, a batch equal to its robots one by one, padding that changes nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import controller
from agents.controller import Observation, Params
from agents.laws import LAW_NAMES, LAWS, Controller, get
from agents.laws.integrator import step_velocity
from agents.laws.olfati_saber import (
    OlfatiSaberGains,
    acceleration,
    bump,
    sigma_grad,
    sigma_norm,
)
from agents.laws.reynolds import ReynoldsGains

coord = st.floats(-30.0, 30.0, allow_nan=False)
speed = st.floats(-2.0, 2.0, allow_nan=False)
FLOCK = Params(d_u=4.0, mode="flock", v_max=2.0, period=0.1, margin=3.0)
BASELINES = ("olfati_saber", "reynolds")


def _scene(draw: st.DrawFn, k: int, m: int) -> dict[str, np.ndarray]:
    def arr(shape: tuple[int, ...], el: st.SearchStrategy[float]) -> np.ndarray:
        return np.array(draw(st.lists(el, min_size=int(np.prod(shape)),
                                      max_size=int(np.prod(shape))))).reshape(shape)
    return {"nb": arr((1, k, 2), coord), "ob": arr((1, m, 2), coord),
            "tgt": arr((1, 2), coord), "vel": arr((1, 2), speed), "rel": arr((1, k, 2), speed)}


@st.composite
def scenes(draw: st.DrawFn) -> dict[str, np.ndarray]:
    return _scene(draw, draw(st.integers(0, 6)), draw(st.integers(0, 3)))


def _run(law: str, s: dict[str, np.ndarray], params: Params = FLOCK) -> np.ndarray:
    c = Controller(law, params)
    nb, ob = s["nb"], s["ob"]
    return c.decide_batch(nb, np.ones(nb.shape[:2], bool), ob, np.ones(ob.shape[:2], bool),
                          s["tgt"], velocity=s["vel"], neighbour_velocities=s["rel"]).velocity


def _rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


@given(st.lists(st.tuples(coord, coord), min_size=1, max_size=8))
def test_sigma_norm_is_nonnegative_and_its_gradient_is_its_derivative(points: list) -> None:
    z = np.array(points)
    eps = 0.1
    s = sigma_norm(z, eps)
    assert (s >= 0).all()
    r = np.hypot(*z.T)
    assert np.allclose(s, (np.sqrt(1 + eps * r * r) - 1) / eps)
    dx, dy = np.array([1e-6, 0.0]), np.array([0.0, 1e-6])
    numeric = np.stack([(sigma_norm(z + dx, eps) - sigma_norm(z - dx, eps)) / 2e-6,
                        (sigma_norm(z + dy, eps) - sigma_norm(z - dy, eps)) / 2e-6], axis=-1)
    assert np.allclose(sigma_grad(z, eps), numeric, atol=1e-5)


@given(st.floats(0.0, 0.99), st.lists(st.floats(-1.0, 2.0), min_size=2, max_size=20))
def test_bump_is_one_then_falls_to_zero(h: float, values: list) -> None:
    s = np.sort(np.array(values))
    rho = bump(s, h)
    assert ((rho >= 0) & (rho <= 1)).all()
    assert (rho[(s >= 0) & (s < h)] == 1).all() and (rho[(s > 1) | (s < 0)] == 0).all()
    inside = (s >= 0) & (s <= 1)
    assert (np.diff(rho[inside]) <= 1e-12).all()


def test_olfati_saber_pair_rests_at_d_repels_closer_attracts_farther_ignores_beyond_r() -> None:
    params = Params(d_u=4.0)
    def u(x: float) -> np.ndarray:
        return acceleration(np.array([[[x, 0.0]]]), np.ones((1, 1), bool), np.zeros((1, 0, 2)),
                            np.zeros((1, 0), bool), None, params)[0]
    assert np.allclose(u(4.0), 0.0, atol=1e-12)
    assert u(3.0)[0] < 0 and u(4.4)[0] > 0       # away when closer, toward when farther
    assert np.array_equal(u(4.8), [0.0, 0.0])    # r = 1.2·d_u: no interaction at or beyond
    assert OlfatiSaberGains().lattice(4.0) == (4.0, 4.8, 2.4)


@settings(max_examples=60, deadline=None)
@given(scenes(), st.floats(0.0, 2 * np.pi))
@pytest.mark.parametrize("law", BASELINES)
def test_baselines_are_rotation_equivariant(law: str, s: dict[str, np.ndarray],
                                            angle: float) -> None:
    """Without the head-on tie of Reynolds' avoidance, a rotated world gives a rotated command."""
    s = {**s, "ob": np.zeros((1, 0, 2))}
    rot = _rot(angle)
    turned = {k: v @ rot.T for k, v in s.items()}
    assert np.allclose(_run(law, turned), _run(law, s) @ rot.T, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(scenes(), min_size=1, max_size=4), st.integers(0, 3))
@pytest.mark.parametrize("law", LAW_NAMES)
def test_a_batch_is_its_robots_one_by_one_and_padding_changes_nothing(
        law: str, batch: list, pad: int) -> None:
    k = max(s["nb"].shape[1] for s in batch) + pad
    m = max(s["ob"].shape[1] for s in batch) + pad
    n = len(batch)
    nb, nb_ok = np.full((n, k, 2), 7.0), np.zeros((n, k), bool)
    rel = np.full((n, k, 2), 9.0)
    ob, ob_ok = np.full((n, m, 2), 1.0), np.zeros((n, m), bool)
    for i, s in enumerate(batch):
        nb[i, :s["nb"].shape[1]], nb_ok[i, :s["nb"].shape[1]] = s["nb"][0], True
        rel[i, :s["nb"].shape[1]] = s["rel"][0]
        ob[i, :s["ob"].shape[1]], ob_ok[i, :s["ob"].shape[1]] = s["ob"][0], True
    c = Controller(law, FLOCK)
    out = c.decide_batch(nb, nb_ok, ob, ob_ok, np.concatenate([s["tgt"] for s in batch]),
                         velocity=np.concatenate([s["vel"] for s in batch]),
                         neighbour_velocities=rel)
    for i, s in enumerate(batch):
        one = c.decide(Observation(neighbours=s["nb"][0], obstacles=s["ob"][0],
                                   target=s["tgt"][0], velocity=s["vel"][0],
                                   neighbour_velocities=s["rel"][0]))
        assert np.allclose(out.velocity[i], one, atol=1e-12)
        assert np.hypot(*one) <= FLOCK.v_max * (1 + 1e-12)


@settings(max_examples=40, deadline=None)
@given(scenes())
def test_tfa_through_the_registry_is_the_tfa_law_bit_for_bit_and_ignores_velocities(
        s: dict[str, np.ndarray]) -> None:
    nb, ob = s["nb"], s["ob"]
    direct = controller.decide_batch(nb, np.ones(nb.shape[:2], bool), ob,
                                     np.ones(ob.shape[:2], bool), s["tgt"], FLOCK)
    assert np.array_equal(_run("tfa", s), direct.velocity)
    assert np.array_equal(_run("tfa", {**s, "vel": s["vel"] + 1, "rel": -s["rel"]}),
                          direct.velocity)


@settings(max_examples=30, deadline=None)
@given(scenes())
@pytest.mark.parametrize("law", BASELINES)
def test_baselines_are_pure_and_use_the_measured_velocity(law: str,
                                                          s: dict[str, np.ndarray]) -> None:
    before = {k: v.copy() for k, v in s.items()}
    first, second = _run(law, s), _run(law, s)
    assert np.array_equal(first, second)
    assert all(np.array_equal(before[k], s[k]) for k in s)
    c = Controller(law, FLOCK)
    f, damp = c.dynamics(s["nb"], np.ones(s["nb"].shape[:2], bool), s["ob"],
                         np.ones(s["ob"].shape[:2], bool), s["tgt"], velocity=s["vel"],
                         neighbour_velocities=s["rel"])
    assert np.allclose(first, step_velocity(s["vel"], f, FLOCK.period, FLOCK.v_max, damp))
    assert np.allclose(damp, np.swapaxes(damp, -1, -2))                 # symmetric
    assert (np.linalg.eigvalsh(damp) >= -1e-9).all()                    # and PSD


def test_registry_names_laws_and_refuses_foreign_gains() -> None:
    assert LAW_NAMES == ("tfa", "olfati_saber", "reynolds")
    assert LAWS["tfa"].pair_only and not LAWS["olfati_saber"].pair_only
    with pytest.raises(KeyError, match="known: tfa, olfati_saber, reynolds"):
        get("boids")
    with pytest.raises(ValueError, match="does not take"):
        Controller("olfati_saber", FLOCK, ReynoldsGains())
    with pytest.raises(ValueError, match="does not take"):
        Controller("tfa", FLOCK, OlfatiSaberGains())
