"""core/rays.py: centre rays, the degeneracy test, triangulation and the single-view depth."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.core.rays import (
    centre_rays,
    geometry_status,
    single_view_depth,
    solve_normal,
    triangulate,
    triangulate_normal,
)
from vid2cad_fg.graph.factors import centre as centre_factors


def cameras(n: int, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3, 3) K and (n, 4, 4) world -> camera of cameras on the x axis looking at +z."""
    K = np.tile(np.array([[500.0, 0.0, 320.0], [0.0, 520.0, 240.0], [0.0, 0.0, 1.0]]), (n, 1, 1))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = rot_y(0.05).T
    T[:, 0, 3] = -np.linspace(0.0, spread, n)
    return K, T


def pixels(K: np.ndarray, T: np.ndarray, X: np.ndarray) -> np.ndarray:
    P = np.einsum("nij,j->ni", T[:, :3, :3], X) + T[:, :3, 3]
    q = np.einsum("nij,nj->ni", K, P)
    return q[:, :2] / q[:, 2:]


def test_rays_through_a_point_meet_there():
    X = np.array([0.3, -0.2, 3.0])
    K, T = cameras(6, 1.0)
    origins, dirs = centre_rays(K, T, pixels(K, T, X))
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert np.allclose(origins, -np.einsum("nji,nj->ni", T[:, :3, :3], T[:, :3, 3]))
    assert np.allclose(triangulate(origins, dirs), X, atol=NUMERIC)
    assert geometry_status(origins, dirs, 0.02, 2.0) is None


def test_centre_rays_is_the_factors_one():
    """One definition, in core: the factors' module re-exports it."""
    assert centre_factors.centre_rays is centre_rays


@pytest.mark.parametrize(("spread", "n", "status"), [(0.0, 1, "single-frame"),
                                                     (0.001, 5, "static-camera"),
                                                     (0.05, 5, "collinear-views")])
def test_degenerate_cases_are_named(spread, n, status):
    X = np.array([0.0, 0.0, 20.0])
    K, T = cameras(n, spread)
    origins, dirs = centre_rays(K, T, pixels(K, T, X))
    assert geometry_status(origins, dirs, 0.02, 2.0) == status


def test_single_view_depth_keeps_each_callers_numbers():
    """The solver's start (ratio 0.8, metric diagonal) and the tracker's prediction (0.9,
    |s| / sqrt 3) evaluate exactly the expressions they had before the function existed."""
    rng = np.random.default_rng(0)
    f, d3, d2 = rng.uniform(400, 1200, 50), rng.uniform(0.2, 3.0, 50), rng.uniform(5, 900, 50)
    assert np.array_equal(single_view_depth(f, d3, d2, 0.8), 0.8 * f * d3 / d2)
    for fi, si, di in zip(f, d3, d2):
        assert single_view_depth(fi, si, di, 0.9, np.sqrt(3.0)) == \
            0.9 * fi * si / np.sqrt(3.0) / di
    assert single_view_depth(1000.0, np.sqrt(3.0), 100.0, 1.0, np.sqrt(3.0)) == \
        pytest.approx(10.0)


def random_lines(rng: np.random.Generator, n: int, noise: float):
    """(n, 3) origins and unit directions of rays towards a random point, ``noise`` off."""
    X = rng.normal(size=3) * 3.0
    origins = rng.normal(size=(n, 3))
    dirs = X - origins + rng.normal(size=(n, 3)) * noise
    return origins, dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", range(5))
def test_normal_equation_triangulation_equals_the_least_squares_one(seed):
    rng = np.random.default_rng(seed)
    for n in (2, 3, 7, 64, 200):
        for noise in (0.0, 0.05, 0.5):
            origins, dirs = random_lines(rng, n, noise)
            fast = triangulate_normal(origins, dirs)
            assert np.allclose(fast, triangulate(origins, dirs), rtol=0, atol=1e-9)
            assert np.allclose(triangulate_normal(origins, dirs, iterations=3, delta=0.1),
                               triangulate(origins, dirs, iterations=3, delta=0.1),
                               rtol=0, atol=1e-9)


def test_normal_equation_triangulation_falls_back_on_parallel_rays():
    """Parallel rays leave the depth free: both give the least-squares minimum-norm point."""
    origins = np.random.default_rng(1).normal(size=(5, 3))
    dirs = np.tile([[0.0, 0.0, 1.0]], (5, 1))
    assert np.allclose(triangulate_normal(origins, dirs), triangulate(origins, dirs),
                       rtol=0, atol=1e-9)
    assert triangulate_normal(origins, dirs)[2] == pytest.approx(0.0, abs=1e-9)


def test_solve_normal_is_a_3x3_solve():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(3, 3))
    M, b, W = B @ B.T, rng.normal(size=3), 7.5
    x = solve_normal(W, M.ravel().tolist(), b.tolist())
    assert np.allclose((W * np.eye(3) - M) @ x, b, rtol=0, atol=1e-12)
