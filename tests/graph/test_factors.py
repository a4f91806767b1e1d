"""Analytic Jacobians of every custom factor against numerical Jacobians taken through GTSAM.

For each factor and several seeded random states:

* ``factor.unwhitenedError(values)`` equals the pure residual function's ``r``;
* central differences of ``factor.unwhitenedError`` on ``values.retract(delta)`` equal the pure
  residual function's analytic Jacobians (relative 1e-6);
* ``factor.linearize(values)`` is the analytic system whitened by the documented robust model,
  ``A_k = diag(sqrt(w_i) / sigma_i) J_k`` and ``b = -diag(sqrt(w_i) / sigma_i) r``;
* the same residual behind a Unit noise model linearizes to exactly ``A_k = J_k``, ``b = -r``.

States avoid the non-smooth points on purpose (a symmetric copy or a box's extreme vertex that
is nearly tied, a depth next to a clamp), and each test asserts that margin first.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np
import pytest

from tests.graph.helpers import (
    assert_jacobians_close,
    box_state,
    camera_points,
    huber_whitening,
    linearized_blocks,
    make_values,
    numerical_factor_jacobians,
    project,
    random_cameras,
    random_rotation,
    small_rotation,
)
from tests.tolerances import JACOBIAN_RTOL
from vid2cad_fg.core.geometry import rot_y, symmetry_rotations
from vid2cad_fg.graph.factors.base import (
    CENTRE,
    LOGSCALE,
    ROT,
    beta_key,
    custom_factor,
    kappa_key,
)
from vid2cad_fg.graph.factors.box import box_factor, box_residual
from vid2cad_fg.graph.factors.centre import (
    angular_ray_residual,
    centre_rays,
    paper_centre_factors,
    ray_factor,
    ray_residual,
    translation_residual,
)
from vid2cad_fg.graph.factors.floor import floor_factor, floor_residual
from vid2cad_fg.graph.factors.manhattan import manhattan_factor, manhattan_residual
from vid2cad_fg.graph.factors.rotation import rotation_factor, rotation_residual, rows_per_frame
from vid2cad_fg.graph.factors.scale import scale_factor, scale_residual

SEEDS = range(6)
RTOL = JACOBIAN_RTOL

# pure(values, want_jacobians=True) -> (r, [J_k]): the residual function behind a factor, called
# the way custom_factor calls it.
PureResidual = Callable[..., tuple[np.ndarray, list[np.ndarray]]]


def check_factor(factor: gtsam.NonlinearFactor, values: gtsam.Values, pure: PureResidual,
                 dims: Sequence[int], weight: float, threshold: float,
                 unit_scale: np.ndarray | float = 1.0, eps: float = 1e-6) -> None:
    """The four checks of the module docstring for one factor at one state."""
    r, jacs = pure(values)
    m = len(r)
    assert factor.dim() == m
    np.testing.assert_allclose(factor.unwhitenedError(values), r, rtol=1e-12, atol=1e-12)

    assert_jacobians_close(numerical_factor_jacobians(factor, values, eps), jacs, RTOL)

    row = huber_whitening(r, weight, threshold, unit_scale)
    A, b = linearized_blocks(factor, values, dims)
    for k, (A_k, J_k) in enumerate(zip(A, jacs)):
        np.testing.assert_allclose(A_k, row[:, None] * J_k, rtol=1e-9,
                                   atol=1e-9 * max(np.abs(A_k).max(), 1e-12), err_msg=f"A{k}")
    np.testing.assert_allclose(b, -row * r, rtol=1e-9, atol=1e-9 * max(np.abs(b).max(), 1e-12))

    unit = custom_factor(gtsam.noiseModel.Unit.Create(m), list(factor.keys()), dims, pure, "unit")
    A, b = linearized_blocks(unit, values, dims)
    for A_k, J_k in zip(A, jacs):
        np.testing.assert_array_equal(A_k, J_k)
    np.testing.assert_array_equal(b, -r)


def assert_mixed_weights(r: np.ndarray, threshold: float, unit_scale=1.0) -> None:
    """The state exercises both branches of the Huber model (some rows beyond the kink)."""
    x = np.abs(r / unit_scale)
    assert np.any(x > threshold * 1.01) and np.any(x < threshold * 0.99)


# ------------------------------------------------------------------------------------- rotation


def rotation_state(seed: int, symmetry: str, n: int = 5):
    """R, E_R (n,3,3), R_pred (n,3,3) with each R_pred a noisy symmetric copy of E_R R."""
    rng = np.random.default_rng(1000 + seed)
    while True:
        R = random_rotation(rng)
        E_R = np.stack([random_rotation(rng) for _ in range(n)])
        B = E_R @ R
        if symmetry == "inf":
            copies = np.stack([rot_y(rng.uniform(0, 2 * np.pi)) for _ in range(n)])
        else:
            S = symmetry_rotations(symmetry)
            copies = S[rng.integers(len(S), size=n)]
        noise = np.stack([small_rotation(rng, a) for a in rng.uniform(0.05, 1.2, size=n)])
        R_pred = B @ copies @ noise
        if symmetry in ("none", "inf"):
            return R, E_R, R_pred
        traces = np.einsum("nji,njk,ckl->ncil", R_pred, B, S).trace(axis1=2, axis2=3)
        top2 = np.sort(traces, axis=1)[:, -2:]
        if np.all(top2[:, 1] - top2[:, 0] > 1e-3):   # the closest copy is unambiguous
            return R, E_R, R_pred


@pytest.mark.parametrize("symmetry", ["none", "rot2", "rot4", "inf"])
@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_factor_jacobians(symmetry, seed):
    R, E_R, R_pred = rotation_state(seed, symmetry)
    weight, threshold = 0.1, 0.3
    factor = rotation_factor(E_R, R_pred, symmetry, weight, threshold)
    values = make_values({ROT: R})

    def pure(v, _want=True):
        r, J = rotation_residual(v.atRot3(ROT).matrix(), E_R, R_pred, symmetry)
        return r, [J]

    r, _ = pure(values)
    assert len(r) == rows_per_frame(symmetry) * len(E_R)
    assert_mixed_weights(r, threshold)
    check_factor(factor, values, pure, [3], weight, threshold)


@pytest.mark.parametrize("symmetry", ["none", "rot2", "rot4", "inf"])
def test_rotation_residual_is_the_closest_copy(symmetry):
    """|r_i|^2 is the minimum over symmetric copies of ||R_i - E_R R S||_F^2 (dense for inf)."""
    R, E_R, R_pred = rotation_state(0, symmetry)
    r, _ = rotation_residual(R, E_R, R_pred, symmetry)
    per_frame = (r.reshape(len(E_R), -1) ** 2).sum(axis=1)
    S = np.stack([rot_y(a) for a in np.linspace(0, 2 * np.pi, 20001)]) if symmetry == "inf" \
        else symmetry_rotations(symmetry)
    dist = ((R_pred[:, None] - (E_R @ R)[:, None] @ S[None]) ** 2).sum(axis=(2, 3))
    np.testing.assert_allclose(per_frame, dist.min(axis=1), rtol=1e-6, atol=1e-9)


# ---------------------------------------------------------------------------------------- scale


@pytest.mark.parametrize("seed", SEEDS)
def test_scale_factor_jacobians(seed):
    rng = np.random.default_rng(2000 + seed)
    log_s = rng.normal(scale=0.5, size=3)
    s_pred = np.exp(log_s + rng.normal(scale=0.05, size=(4, 3)))
    weight, threshold = 1.0, 0.02
    factor = scale_factor(s_pred, weight, threshold)
    values = make_values({LOGSCALE: log_s})

    def pure(v, _want=True):
        r, J = scale_residual(v.atVector(LOGSCALE), s_pred)
        return r, [J]

    assert_mixed_weights(pure(values)[0], threshold)
    check_factor(factor, values, pure, [3], weight, threshold)


# ---------------------------------------------------------------------------------------- floor


@pytest.mark.parametrize("seed", SEEDS)
def test_floor_factor_jacobians(seed):
    rng = np.random.default_rng(2500 + seed)
    while True:
        R, t, log_s = random_rotation(rng), rng.normal(size=3), rng.normal(scale=0.3, size=3)
        verts = rng.uniform(-0.5, 0.5, size=(30, 3))
        up = rng.normal(size=3)
        up /= np.linalg.norm(up)
        heights = np.sort((verts * np.exp(log_s)) @ R.T @ up)
        if heights[1] - heights[0] > 1e-3:                   # a unique lowest vertex
            break
    weight, threshold = 20.0, 0.02
    for height in (float(up @ t + heights[0]) - 0.005, float(up @ t) - 2.0):   # both branches
        factor = floor_factor(verts, up, height, weight, threshold)
        values = make_values({ROT: R, CENTRE: t, LOGSCALE: log_s})

        def pure(v, _want=True, height=height):
            return floor_residual(v.atRot3(ROT).matrix(), v.atPoint3(CENTRE),
                                  v.atVector(LOGSCALE), verts, up, height)

        check_factor(factor, values, pure, [3, 3, 3], weight, threshold)


@pytest.mark.parametrize("seed", SEEDS)
def test_manhattan_factor_jacobians(seed):
    rng = np.random.default_rng(2700 + seed)
    R = random_rotation(rng)
    up = rng.normal(size=3)
    up /= np.linalg.norm(up)
    weight, threshold = 10.0, 0.02
    for yaw_deg in (0.5, 30.0):                                     # both Huber branches
        x = R[:, 0] - (R[:, 0] @ up) * up                            # R's x axis, horizontal
        x /= np.linalg.norm(x)
        a = np.radians(yaw_deg)                                      # the target: x turned
        direction = np.cos(a) * x + np.sin(a) * np.cross(up, x)     # by -yaw about up
        factor = manhattan_factor(direction, up, weight, threshold)
        normal = np.cross(up, direction)
        normal /= np.linalg.norm(normal)
        values = make_values({ROT: R})

        def pure(v, _want=True, normal=normal):
            return manhattan_residual(v.atRot3(ROT).matrix(), normal)

        r, _ = pure(values)
        horizontal = np.linalg.norm(R[:, 0] - (R[:, 0] @ up) * up)
        assert r[0] == pytest.approx(-np.sin(a) * horizontal)      # sin(yaw), tilt-scaled
        check_factor(factor, values, pure, [3], weight, threshold)


# ------------------------------------------------------------------------------------------ ray


def ray_state(seed: int, clamped: bool, n: int = 6, min_depth: float = 0.1):
    """t, origins, dirs; ``clamped`` puts some frames' foot of perpendicular below min_depth."""
    rng = np.random.default_rng(3000 + seed)
    while True:
        t = rng.normal(size=3)
        K, T = random_cameras(rng, n, t)
        if clamped:   # two cameras very close to t (0 < beta < min_depth), one looking away
            for i, d in ((0, 0.04), (1, 0.07)):
                T[i] = random_cameras(rng, 1, t, distance=(d, d))[1][0]
        c = project(K, T, t[None])[:, 0] + rng.normal(scale=3.0, size=(n, 2))
        origins, dirs = centre_rays(K, T, c)
        if clamped:
            dirs[2] = -dirs[2]
        beta = np.einsum("ni,ni->n", t - origins, dirs)
        if np.all(np.abs(beta - min_depth) > 1e-3):
            return t, origins, dirs, beta


@pytest.mark.parametrize("clamped", [False, True], ids=["free", "clamped"])
@pytest.mark.parametrize("seed", SEEDS)
def test_ray_factor_jacobians(seed, clamped):
    min_depth, weight, threshold = 0.1, 20.0, 0.01
    t, origins, dirs, beta = ray_state(seed, clamped, min_depth=min_depth)
    assert np.any(beta < min_depth) == clamped
    assert np.any(beta > min_depth)
    factor = ray_factor(origins, dirs, min_depth, weight, threshold)
    values = make_values({CENTRE: t})

    def pure(v, _want=True):
        r, J = ray_residual(v.atPoint3(CENTRE), origins, dirs, min_depth)
        return r, [J]

    r, (J,) = pure(values)
    if clamped:   # clamped frames: r = t - o - min_depth d, J = I
        for i in np.flatnonzero(beta < min_depth):
            np.testing.assert_allclose(r[3 * i:3 * i + 3], t - origins[i] - min_depth * dirs[i])
            np.testing.assert_array_equal(J[3 * i:3 * i + 3], np.eye(3))
    check_factor(factor, values, pure, [3], weight, threshold)


@pytest.mark.parametrize("clamped", [False, True], ids=["free", "clamped"])
@pytest.mark.parametrize("seed", SEEDS)
def test_angular_ray_factor_jacobians(seed, clamped):
    min_depth, weight, threshold, ref = 0.1, 7.0, 0.01, 2.5
    t, origins, dirs, _ = ray_state(seed, clamped, min_depth=min_depth)
    factor = ray_factor(origins, dirs, min_depth, weight, threshold, ref)
    values = make_values({CENTRE: t})

    def pure(v, _want=True):
        r, J = angular_ray_residual(v.atPoint3(CENTRE), origins, dirs, min_depth, ref)
        return r, [J]

    check_factor(factor, values, pure, [3], weight, threshold)


def test_angular_ray_residual_is_the_metric_one_over_depth():
    t, origins, dirs, beta = ray_state(0, clamped=True)
    metric, _ = ray_residual(t, origins, dirs, 0.1)
    angular, _ = angular_ray_residual(t, origins, dirs, 0.1, 2.5)
    depth = np.maximum(beta, 0.1)
    np.testing.assert_allclose(angular.reshape(-1, 3),
                               2.5 * metric.reshape(-1, 3) / depth[:, None], rtol=1e-12)
    # its length is ref_depth * tan(angle between the ray and t) for unclamped rays
    free = beta > 0.1
    rel = t - origins[free]
    sin = np.linalg.norm(np.cross(rel, dirs[free]), axis=1) / np.linalg.norm(rel, axis=1)
    cos = np.einsum("ni,ni->n", rel, dirs[free]) / np.linalg.norm(rel, axis=1)
    np.testing.assert_allclose(np.linalg.norm(angular.reshape(-1, 3)[free], axis=1),
                               2.5 * sin / cos, rtol=1e-9)


def _triangulated_depth(origins, dirs, ref_depth):
    graph = gtsam.NonlinearFactorGraph()
    graph.add(ray_factor(origins, dirs, 0.1, 7.0, 0.01, ref_depth))
    start = make_values({CENTRE: np.array([0.0, 0.0, 3.0])})
    return gtsam.LevenbergMarquardtOptimizer(graph, start).optimize().atPoint3(CENTRE)[2]


def test_angular_ray_term_does_not_pull_noisy_centres_towards_the_cameras():
    """Eight cameras on a 0.6 m baseline 3 m from the object, 1.5 degrees of centre noise: the
    metric term places the object closer than the truth on average, the angular one does not."""
    rng = np.random.default_rng(7)
    truth = np.array([0.0, 0.0, 3.0])
    origins = np.stack([np.linspace(-0.3, 0.3, 8), np.zeros(8), np.zeros(8)], axis=1)
    errors = {None: [], 2.5: []}
    for _ in range(60):
        d = truth - origins
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        dirs = d + np.radians(1.5) * rng.normal(size=d.shape)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        for ref, found in errors.items():
            found.append(_triangulated_depth(origins, dirs, ref) - truth[2])
    metric, angular = np.mean(errors[None]), np.mean(errors[2.5])
    assert metric < -0.1
    assert abs(angular) < abs(metric) / 3


# ------------------------------------------------------------------- paper's per-frame l_t, l_k

CFG = {"weights": {"t": 20.0, "kappa": 3.0}, "robust": {"t": 0.01, "kappa": 0.002},
       "solver": {"min_depth": 0.1}}


@pytest.mark.parametrize("seed", SEEDS)
def test_paper_translation_factor_jacobians(seed):
    rng = np.random.default_rng(4000 + seed)
    n, min_depth = 4, CFG["solver"]["min_depth"]
    t_true = rng.normal(size=3)
    K, T = random_cameras(rng, n, t_true)
    c = project(K, T, t_true[None])[:, 0] + rng.normal(scale=3.0, size=(n, 2))
    kappa = c + rng.normal(scale=4.0, size=(n, 2))
    depth = np.linalg.norm(camera_points(T, t_true[None])[:, 0], axis=1)
    u = np.log(depth * rng.uniform(0.8, 1.2, size=n) - min_depth)
    t = t_true + rng.normal(scale=0.05, size=3)
    unit_scale = np.stack([2 * K[:, 0, 2], 2 * K[:, 1, 2]], axis=1)   # (N, 2) image sizes

    factors = paper_centre_factors(K, T, c, CFG, unit_scale)
    assert len(factors) == 2 * n
    items = {CENTRE: t}
    for i in range(n):
        items[kappa_key(i)] = kappa[i]
        items[beta_key(i)] = np.array([u[i]])
    values = make_values(items)

    for i in range(n):
        prior, trans = factors[2 * i], factors[2 * i + 1]
        assert isinstance(prior, gtsam.PriorFactorVector)
        assert isinstance(trans, gtsam.CustomFactor)
        assert list(trans.keys()) == [kappa_key(i), beta_key(i), CENTRE]

        def pure(v, _want=True, *, i=i):
            kv, uv = v.atVector(kappa_key(i)), v.atVector(beta_key(i))[0]
            return translation_residual(kv, uv, v.atPoint3(CENTRE), K[i], T[i], min_depth)

        check_factor(trans, values, pure, [2, 1, 3], CFG["weights"]["t"], CFG["robust"]["t"])

        def prior_pure(v, _want=True, *, i=i):
            return v.atVector(kappa_key(i)) - c[i], [np.eye(2)]

        check_factor(prior, values, prior_pure, [2], CFG["weights"]["kappa"],
                     CFG["robust"]["kappa"], unit_scale[i])


def test_paper_translation_residual_is_zero_on_the_ray():
    """At kappa = projection of t and beta = its distance along d(kappa), l_t vanishes."""
    rng = np.random.default_rng(4100)
    t = rng.normal(size=3)
    K, T = random_cameras(rng, 1, t)
    kappa = project(K, T, t[None])[0, 0]
    z = camera_points(T, t[None])[0, 0, 2]           # beta scales K^-1 [k; 1], whose z is 1
    r, _ = translation_residual(kappa, np.log(z - 0.1), t, K[0], T[0], 0.1)
    np.testing.assert_allclose(r, 0.0, atol=1e-9)


# ------------------------------------------------------------------------------------------ box


@pytest.mark.parametrize("near_case", [False, True], ids=["in-front", "behind-near-clip"])
@pytest.mark.parametrize("kind", ["amodal", "modal"])
@pytest.mark.parametrize("seed", SEEDS)
def test_box_factor_jacobians(seed, kind, near_case):
    st = box_state(seed, kind, near_case)
    weight, threshold = 3.0, 0.004
    if kind == "modal":
        expected = np.ones((4, 4))
        expected[0, 0] = expected[1, 3] = expected[2, 2] = 0.0
        np.testing.assert_array_equal(st["mask"], expected)
    else:
        np.testing.assert_array_equal(st["mask"], 1.0)
    args = (st["verts"], st["K"], st["T"], st["boxes"], st["mask"], st["near"])
    factor = box_factor(*args, weight, threshold, st["unit_scale"])
    values = make_values({ROT: st["R"], CENTRE: st["t"], LOGSCALE: st["log_s"]})

    def pure(v, _want=True):
        return box_residual(v.atRot3(ROT).matrix(), v.atPoint3(CENTRE),
                            v.atVector(LOGSCALE), *args)

    r, jacs = pure(values)
    dropped = st["mask"].reshape(-1) == 0
    assert np.all(r[dropped] == 0.0)
    for J in jacs:
        assert np.all(J[dropped] == 0.0)
    check_factor(factor, values, pure, [3, 3, 3], weight, threshold,
                 st["unit_scale"].reshape(-1))


def test_box_residual_masked_rows_match_amodal():
    """The modal residual is the amodal one with the border sides zeroed."""
    st = box_state(0, "modal", False)
    common = (st["R"], st["t"], st["log_s"], st["verts"], st["K"], st["T"], st["boxes"])
    r_m, J_m = box_residual(*common, st["mask"], st["near"])
    r_a, J_a = box_residual(*common, np.ones_like(st["mask"]), st["near"])
    keep = st["mask"].reshape(-1) == 1
    np.testing.assert_array_equal(r_m[keep], r_a[keep])
    for Jm, Ja in zip(J_m, J_a):
        np.testing.assert_array_equal(Jm[keep], Ja[keep])
