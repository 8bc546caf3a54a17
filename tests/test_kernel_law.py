"""world.kernel: the compiled law equals the numpy law (agents.controller.decide_batch), bit for
bit, on random and degenerate inputs: ties, collinear and coincident points, sides of exactly
2·d_u, targets on the robot, empty candidate sets, obstacles touching the robot.

Exact equality is asserted (it implies the issue's 1e-12).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.controller import Params, decide_batch
from world.kernel import decide_padded_batch, unsupported

#: Coordinates that make degenerate geometry likely: 0, ±d_u, ±2·d_u, halves, 3-4-5 triangles.
SPECIAL = [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.0, -2.0, 2.5, -2.5, 3.0, -3.0, 4.0, -4.0, 5.0,
           -5.0, 10.0, -10.0, 1e-160, 7.5]
coord = st.one_of(st.sampled_from(SPECIAL),
                  st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False))
params = st.builds(
    Params, d_u=st.sampled_from([1.0, 2.5, 5.0, 0.7]),
    mode=st.sampled_from(["aggregate", "flock"]),
    speed_model=st.sampled_from(["constant", "proportional"]),
    v_max=st.sampled_from([1.0, 2.0, 0.3]), gain=st.sampled_from([1.0, 0.5, 4.0]),
    period=st.sampled_from([0.1, 0.05, 1.0]), margin=st.sampled_from([3.0, 1.0, 2.5]),
    virtual_distance=st.sampled_from([None, 2.5, 5.0]),
    irregular_rule=st.sampled_from(["any_side", "neighbour_side"]))


@st.composite
def batches(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    n = draw(st.integers(1, 5))
    k = draw(st.integers(0, 7))
    m = draw(st.integers(0, 3))

    def points(shape: tuple[int, ...]) -> np.ndarray:
        size = int(np.prod(shape))
        flat = draw(st.lists(coord, min_size=size, max_size=size))
        out = np.array(flat, dtype=np.float64).reshape(shape)
        if size >= 4 and draw(st.booleans()):  # a repeated point: coincident candidates
            out.reshape(-1, 2)[-1] = out.reshape(-1, 2)[0]
        return out

    pts = points((n, k, 2))
    ok = np.array(draw(st.lists(st.booleans(), min_size=n * k, max_size=n * k)),
                  dtype=bool).reshape(n, k)
    obs = points((n, m, 2))
    ook = np.array(draw(st.lists(st.booleans(), min_size=n * m, max_size=n * m)),
                   dtype=bool).reshape(n, m)
    tgt = points((n, 2)) if draw(st.booleans()) else None
    return pts, ok, obs, ook, tgt


def same(a: object, b: object) -> None:
    np.testing.assert_array_equal(a.velocity, b.velocity)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.goal, b.goal)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.i1, b.i1)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(a.i2, b.i2)  # type: ignore[attr-defined]
    # Bit for bit, signs of zero included.
    assert np.signbit(a.velocity).tolist() == np.signbit(b.velocity).tolist()  # type: ignore


@given(batches(), params)
def test_compiled_law_equals_decide_batch(batch: tuple[np.ndarray, ...], law: Params) -> None:
    pts, ok, obs, ook, tgt = batch
    same(decide_padded_batch(pts, ok, obs, ook, tgt, law),
         decide_batch(pts, ok, obs, ook, tgt, law))


@given(st.integers(2, 6), st.sampled_from([1.0, 2.5]), params)
def test_ties_and_sides_of_exactly_two_d_u(k: int, scale: float, law: Params) -> None:
    # Candidates on a circle of radius 2·d_u and on the axes at d_u multiples: equal nearest
    # distances, equal path lengths, and sides exactly 2·d_u.
    d = law.d_u * scale
    ring = [(2 * d, 0.0), (0.0, 2 * d), (-2 * d, 0.0), (0.0, -2 * d), (d, 0.0), (-d, 0.0)]
    pts = np.array(ring[:k], dtype=np.float64)[None]
    ok = np.ones((1, k), dtype=bool)
    for tgt in (None, np.array([[0.0, 0.0]]), np.array([[3.0, 0.0]])):
        same(decide_padded_batch(pts, ok, np.zeros((1, 0, 2)), np.zeros((1, 0), bool), tgt, law),
             decide_batch(pts, ok, np.zeros((1, 0, 2)), np.zeros((1, 0), bool), tgt, law))


def test_collinear_and_coincident_by_hand() -> None:
    law = Params(d_u=2.0)
    cases = [[(3.0, 0.0), (-3.0, 0.0)], [(0.0, 3.0), (0.0, -3.0)], [(1.0, 1.0), (1.0, 1.0)],
             [(2.0, 2.0), (4.0, 4.0)], [(0.0, 0.0), (1.0, 0.0)], [(4.0, 0.0), (0.0, 4.0)]]
    for case in cases:
        pts = np.array(case, dtype=np.float64)[None]
        ok = np.ones((1, 2), dtype=bool)
        same(decide_padded_batch(pts, ok, np.zeros((1, 0, 2)), np.zeros((1, 0), bool), None, law),
             decide_batch(pts, ok, np.zeros((1, 0, 2)), np.zeros((1, 0), bool), None, law))


def test_a_law_option_it_lacks_is_named() -> None:
    @dataclass(frozen=True)
    class Later(Params):
        later_option: str = "none"

    assert unsupported(Params(d_u=1.0)) is None
    assert unsupported(Later(d_u=1.0)) is None  # at its default: the paper's law
    reason = unsupported(Later(d_u=1.0, later_option="cbf"))
    assert reason is not None and "Params.later_option = 'cbf'" in reason
    for option in ({"safety": "barrier"}, {"arrival": "settle"}, {"radius": 0.4}):
        assert unsupported(Params(d_u=1.0, **option)) is not None  # type: ignore[arg-type]


def test_a_kernel_runs_uncached_where_no_cache_folder_can_be_written(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import numba

    from agents.kernel import jit as jit_module

    real = numba.njit

    def refuse(*args: object, cache: bool = False, **kwargs: object) -> object:
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        return real(*args, cache=cache, **kwargs)

    monkeypatch.setattr(numba, "njit", refuse)
    monkeypatch.setattr(jit_module, "CACHE_OK", True)

    def twice(x: float) -> float:
        return 2.0 * x

    assert jit_module.jit(twice)(3.0) == 6.0
    assert jit_module.CACHE_OK is False


def test_a_kernels_cache_folder_follows_every_file_of_its_package(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """agents.kernel.jit rule 2: numba would keep running a kernel whose inlined helper, in
    another file, changed; the folder named by the package's sources changes with any edit."""
    from agents.kernel import jit as jit_module

    package = tmp_path / "pkg"
    package.mkdir()
    (package / "kernel.py").write_text("def f(x):\n    return x\n")
    (package / "helper.py").write_text("def g(x):\n    return x\n")
    namespace: dict[str, object] = {}
    exec(compile((package / "kernel.py").read_text(), str(package / "kernel.py"), "exec"),
         namespace)
    f = namespace["f"]
    assert callable(f)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    jit_module._stamp.cache_clear()
    first = jit_module.cache_dir(f)
    assert first.startswith(str(package / "__pycache__" / "tfa-kernels-"))
    (package / "helper.py").write_text("def g(x):\n    return 2 * x\n")
    jit_module._stamp.cache_clear()
    assert jit_module.cache_dir(f) != first
    (package / "helper.py").write_text("def g(x):\n    return x\n")
    jit_module._stamp.cache_clear()
    assert jit_module.cache_dir(f) == first
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert jit_module.cache_dir(f) == str(tmp_path / "elsewhere" / Path(first).name)
    jit_module._stamp.cache_clear()
