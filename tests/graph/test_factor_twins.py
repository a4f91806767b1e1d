"""Custom factors against a built-in GTSAM twin (the approach of GTSAM's test_custom_factor.py).

Each custom factor is compared with the built-in factor or camera model that measures (nearly)
the same thing: the chordal rotation term with PriorFactorRot3, the scale prior with
PriorFactorVector, the box projection with PinholeCameraCal3_S2, the point-to-ray distance with
TriangulationFactorCal3_S2; then the robust model's documented cost and the guard of
``custom_factor`` (NaN or badly shaped output -> SolverError, never a crash).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import gtsam
import numpy as np
import pytest

from tests.graph.helpers import (
    box_state,
    look_at,
    make_values,
    random_rotation,
)
from vid2cad_fg.core.errors import SolverError
from vid2cad_fg.graph.factors.base import (
    CENTRE,
    LOGSCALE,
    ROT,
    custom_factor,
    robust_noise,
)
from vid2cad_fg.graph.factors.box import box_residual
from vid2cad_fg.graph.factors.centre import (
    centre_rays,
    ray_factor,
    ray_residual,
    reprojection_factors,
)
from vid2cad_fg.graph.factors.rotation import rotation_factor, rotation_residual
from vid2cad_fg.graph.factors.scale import scale_factor

SEEDS = range(5)
ROOT = Path(__file__).resolve().parents[2]   # repository root, for the isolated runs
X1 = gtsam.symbol("x", 1)   # a free Vector1 / Vector3 key for the tests' own factors


def hessian(factor: gtsam.NonlinearFactor, values: gtsam.Values) -> np.ndarray:
    """Gauss-Newton Hessian ``A^T A`` of the whitened linearization."""
    A, _ = factor.linearize(values).jacobian()
    return A.T @ A


def camera_of(K: np.ndarray, T_cw: np.ndarray) -> gtsam.PinholeCameraCal3_S2:
    """GTSAM camera of (3, 3) K and (4, 4) world -> camera."""
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2])
    return gtsam.PinholeCameraCal3_S2(gtsam.Pose3(np.linalg.inv(T_cw)), cal)


# ------------------------------------------------------------------- rotation vs PriorFactorRot3


@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_chordal_vs_prior_rot3(seed):
    """||E_R R - R_pred||_F (chordal) vs Logmap(R_meas^-1 R) (geodesic) with R_meas = E_R^T R_pred:
    same minimum, error ratio 2 at small angles, Gauss-Newton Hessians exactly 2:1 there."""
    rng = np.random.default_rng(7000 + seed)
    E_R, R_pred = random_rotation(rng)[None], random_rotation(rng)[None]
    truth = E_R[0].T @ R_pred[0]

    def pure(v, _want=True):
        r, J = rotation_residual(v.atRot3(ROT).matrix(), E_R, R_pred, "none")
        return r, [J]

    chordal = custom_factor(gtsam.noiseModel.Unit.Create(9), [ROT], [3], pure, "rotation")
    geodesic = gtsam.PriorFactorRot3(ROT, gtsam.Rot3(truth), gtsam.noiseModel.Unit.Create(3))

    at_truth = make_values({ROT: truth})
    assert chordal.error(at_truth) < 1e-20
    assert geodesic.error(at_truth) < 1e-20

    for _ in range(3):
        axis = rng.normal(size=3)
        w = 1e-3 * axis / np.linalg.norm(axis)
        near = make_values({ROT: gtsam.Rot3(truth).retract(w)})
        np.testing.assert_allclose(geodesic.error(near), 0.5 * 1e-6, rtol=1e-9)
        assert chordal.error(near) / geodesic.error(near) == pytest.approx(2.0, rel=1e-6)

    H_geo = hessian(geodesic, at_truth)
    np.testing.assert_allclose(H_geo, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(hessian(chordal, at_truth), 2.0 * H_geo, rtol=1e-12, atol=1e-12)

    # The library's robust rotation factor is the same cost scaled by weight / threshold while
    # every row is below the Huber kink (quadratic branch).
    weight, threshold = 0.1, 0.3
    robust = rotation_factor(E_R, R_pred, "none", weight, threshold)
    near = make_values({ROT: gtsam.Rot3(truth).retract(np.array([1e-3, -2e-3, 5e-4]))})
    np.testing.assert_allclose(robust.error(near), weight / threshold * chordal.error(near),
                               rtol=1e-12)


# ------------------------------------------------------------------ scale vs PriorFactorVector


@pytest.mark.parametrize("seed", SEEDS)
def test_scale_prior_at_unit_scale_vs_prior_factor_vector(seed):
    """At log s = 0 (s = 1, ds/dlog s = 1) the scale prior linearizes exactly as a built-in
    prior on s itself with the same measurement and noise (robust weights included)."""
    rng = np.random.default_rng(7100 + seed)
    s_pred = rng.uniform(0.9, 1.1, size=(1, 3))
    weight, threshold = 1.0, 0.02
    ours = scale_factor(s_pred, weight, threshold)
    twin = gtsam.PriorFactorVector(X1, s_pred[0], robust_noise(weight, threshold, np.ones(3)))

    at_log = make_values({LOGSCALE: np.zeros(3)})
    at_s = make_values({X1: np.ones(3)})
    A, b = ours.linearize(at_log).jacobian()
    A_twin, b_twin = twin.linearize(at_s).jacobian()
    np.testing.assert_allclose(A, A_twin, rtol=1e-14, atol=0)
    np.testing.assert_allclose(b, b_twin, rtol=1e-14, atol=0)
    np.testing.assert_allclose(ours.error(at_log), twin.error(at_s), rtol=1e-14)
    np.testing.assert_allclose(ours.unwhitenedError(at_log), twin.unwhitenedError(at_s),
                               rtol=1e-14, atol=1e-15)


# ---------------------------------------------------------------- box vs PinholeCameraCal3_S2


@pytest.mark.parametrize("seed", SEEDS)
def test_box_projection_vs_pinhole_camera(seed):
    """Sides = min/max of gtsam's projections of every vertex; d side / d centre = the camera's
    point Jacobian row at the extreme vertex (skewed K, all vertices in front)."""
    st = box_state(seed, "amodal", near_case=False)
    K, T, n = st["K"], st["T"], len(st["K"])
    zero_boxes, ones = np.zeros((n, 4)), np.ones((n, 4))
    r, (_, J_t, _) = box_residual(st["R"], st["t"], st["log_s"], st["verts"], K, T,
                                  zero_boxes, ones, st["near"])
    X = st["t"] + (st["verts"] * np.exp(st["log_s"])) @ st["R"].T

    for i in range(n):
        camera = camera_of(K[i], T[i])
        uv = np.stack([camera.project(x) for x in X])
        extremes = [uv[:, 0].argmin(), uv[:, 1].argmin(), uv[:, 0].argmax(), uv[:, 1].argmax()]
        expected = [uv[extremes[j], j % 2] for j in range(4)]
        np.testing.assert_allclose(r[4 * i:4 * i + 4], expected, rtol=0, atol=1e-9)

        for j, m in enumerate(extremes):
            D_point = np.zeros((2, 3), order="F")
            camera.project(X[m], None, D_point)
            # the wrapper's point Jacobian agrees with central differences of project
            numeric = np.stack([(camera.project(X[m] + e) - camera.project(X[m] - e)) / 2e-6
                                for e in 1e-6 * np.eye(3)], axis=1)
            np.testing.assert_allclose(D_point, numeric, rtol=1e-6, atol=1e-6 * abs(numeric).max())
            np.testing.assert_allclose(J_t[4 * i + j], D_point[j % 2], rtol=1e-10,
                                       atol=1e-10 * abs(D_point).max())


# ----------------------------------------------------------- ray vs TriangulationFactorCal3_S2


@pytest.mark.parametrize("seed", SEEDS)
def test_ray_distance_vs_reprojection_error(seed):
    """For a small lateral offset from the ray through c, |ray residual| = |reprojection error|
    * depth / f within 1% (square pixels, zero skew, c near the principal point)."""
    rng = np.random.default_rng(7300 + seed)
    f = rng.uniform(900.0, 1400.0)
    K = np.array([[f, 0.0, 648.0], [0.0, f, 484.0], [0.0, 0.0, 1.0]])
    T = look_at(rng, rng.normal(size=3), 3.0, jitter=0.0)
    c = K[:2, 2] + rng.uniform(-40.0, 40.0, size=2)
    origins, dirs = centre_rays(K[None], T[None], c[None])
    camera = camera_of(K, T)

    ours = ray_factor(origins, dirs, 0.1, 20.0, 0.01)
    twin = gtsam.TriangulationFactorCal3_S2(camera, c, gtsam.noiseModel.Unit.Create(2), CENTRE)
    (library_twin,) = reprojection_factors(K[None], T[None], c[None], 3.0, 0.002,
                                           np.array([[1296.0, 968.0]]))

    for _ in range(4):
        depth = rng.uniform(1.0, 8.0)
        lateral = np.cross(dirs[0], rng.normal(size=3))
        lateral *= rng.uniform(1e-3, 5e-3) / np.linalg.norm(lateral)
        t = origins[0] + depth * dirs[0] + lateral
        values = make_values({CENTRE: t})

        r_ray = ours.unwhitenedError(values)
        np.testing.assert_allclose(r_ray, ray_residual(t, origins, dirs, 0.1)[0], atol=1e-15)
        np.testing.assert_allclose(np.linalg.norm(r_ray), np.linalg.norm(lateral), rtol=1e-9)
        e_reproj = twin.unwhitenedError(values)
        np.testing.assert_allclose(e_reproj, camera.project(t) - c, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(library_twin.unwhitenedError(values), e_reproj, atol=1e-9)
        assert np.linalg.norm(r_ray) == pytest.approx(np.linalg.norm(e_reproj) * depth / f,
                                                      rel=0.01)

    # on the ray both vanish
    values = make_values({CENTRE: origins[0] + 2.0 * dirs[0]})
    np.testing.assert_allclose(ours.unwhitenedError(values), 0.0, atol=1e-12)
    np.testing.assert_allclose(twin.unwhitenedError(values), 0.0, atol=1e-8)


# --------------------------------------------------------------------------------- robust_noise


def one_dim_factor(weight: float, threshold: float, unit_scale: float) -> gtsam.CustomFactor:
    """Residual r = x on a Vector1 key behind ``robust_noise``."""
    noise = robust_noise(weight, threshold, np.array([unit_scale]))
    return custom_factor(noise, [X1], [1], lambda v, _want=True: (v.atVector(X1), [np.eye(1)]),
                         "one-dim")


@pytest.mark.parametrize("weight, threshold, unit_scale",
                         [(20.0, 0.01, 1.0), (3.0, 0.002, 1296.0), (0.1, 0.3, 1.0),
                          (3.0, 0.004, 968.0)])
def test_robust_noise_cost(weight, threshold, unit_scale):
    """Huber: weight * |x| - weight * threshold / 2 beyond the kink (slope ``weight``),
    weight * x^2 / (2 threshold) below it, with x = r / unit_scale."""
    factor = one_dim_factor(weight, threshold, unit_scale)
    noise = factor.noiseModel()
    graph = gtsam.NonlinearFactorGraph()
    graph.add(factor)

    def cost(r: float) -> float:
        values = make_values({X1: np.array([r])})
        assert factor.error(values) == pytest.approx(graph.error(values), rel=1e-14)
        assert noise.loss(noise.squaredMahalanobisDistance(np.array([r]))) == pytest.approx(
            graph.error(values), rel=1e-12)
        return graph.error(values)

    th = threshold * unit_scale   # the kink, in the residual's own units
    for sign in (1.0, -1.0):
        r = sign * 10 * th
        assert cost(r) == pytest.approx(weight * 10 * threshold - weight * threshold / 2,
                                        rel=1e-12)
        h = 1e-3 * th                                  # slope beyond the kink: weight
        assert (cost(r + h) - cost(r - h)) / (2 * h) * unit_scale == pytest.approx(
            sign * weight, rel=1e-6)
        r = sign * th / 10
        assert cost(r) == pytest.approx(weight * (threshold / 10) ** 2 / (2 * threshold),
                                        rel=1e-12)
    # continuous at the kink
    assert cost(th * (1 - 1e-9)) == pytest.approx(cost(th * (1 + 1e-9)), rel=1e-6)
    assert cost(th) == pytest.approx(weight * threshold / 2, rel=1e-9)


def test_robust_noise_rows_are_independent():
    """ReweightScheme.Scalar: an outlier row does not down-weight the other rows, and the
    stacked cost is the sum of the per-row costs."""
    weight, threshold = 2.0, 0.5
    noise = robust_noise(weight, threshold, np.ones(2))
    factor = custom_factor(noise, [X1], [2], lambda v, _want=True: (v.atVector(X1), [np.eye(2)]),
                           "two-dim")
    values = make_values({X1: np.array([10.0, 0.01])})
    expected = weight * (10.0 - threshold / 2) + weight * 0.01**2 / (2 * threshold)
    assert factor.error(values) == pytest.approx(expected, rel=1e-12)
    A, b = factor.linearize(values).jacobian()
    sigma, k = np.sqrt(threshold / weight), np.sqrt(weight * threshold)
    np.testing.assert_allclose(np.diag(A), [np.sqrt(k / (10.0 / sigma)) / sigma, 1.0 / sigma])
    np.testing.assert_allclose(A[1, 1], 1.0 / sigma)   # the inlier row keeps its full weight
    np.testing.assert_allclose(b, -np.diag(A) * values.atVector(X1))


# ----------------------------------------------------------------------- custom_factor's guard

A_KEY, B_KEY = gtsam.symbol("x", 2), gtsam.symbol("y", 2)


def guarded(case: str) -> tuple[gtsam.CustomFactor, gtsam.Values]:
    """A two-key (Vector2, Vector2) custom factor whose residual misbehaves as ``case`` says."""
    def residual(v, _want=True):
        x = v.atVector(A_KEY)
        if case == "nan-residual":
            return np.array([np.nan, 0.0]), [np.eye(2), np.eye(2)]
        if case == "inf-residual":
            return np.array([1.0, np.inf]), [np.eye(2), np.eye(2)]
        if case == "nan-jacobian":
            return x.copy(), [np.full((2, 2), np.nan), np.eye(2)]
        if case == "jacobian-shape":
            return x.copy(), [np.eye(3), np.eye(2)]
        if case == "residual-shape":
            return np.zeros(3), [np.eye(2), np.eye(2)]
        raise AssertionError(case)

    factor = custom_factor(gtsam.noiseModel.Unit.Create(2), [A_KEY, B_KEY], [2, 2], residual,
                           f"guard {case}")
    return factor, make_values({A_KEY: np.array([1.0, 2.0]), B_KEY: np.array([3.0, 4.0])})


@pytest.mark.parametrize("case", ["nan-residual", "inf-residual", "residual-shape"])
def test_guard_bad_residual_raises_from_error_and_linearize(case):
    factor, values = guarded(case)
    with pytest.raises(SolverError, match=f"guard {case}"):
        factor.error(values)
    with pytest.raises(SolverError, match=f"guard {case}"):
        factor.linearize(values)


@pytest.mark.parametrize("case", ["nan-jacobian", "jacobian-shape"])
def test_guard_bad_jacobian_raises_from_linearize(case):
    factor, values = guarded(case)
    assert factor.error(values) == pytest.approx(2.5)   # the residual itself is fine
    with pytest.raises(SolverError, match=f"guard {case}"):
        factor.linearize(values)


def test_guard_on_a_library_factor_and_through_the_optimizer():
    """A NaN measurement in a real factor raises SolverError from the graph and from LM
    instead of GTSAM returning the initial values."""
    factor = scale_factor(np.array([[1.0, np.nan, 1.0]]), 1.0, 0.02)
    values = make_values({LOGSCALE: np.zeros(3)})
    graph = gtsam.NonlinearFactorGraph()
    graph.add(factor)
    with pytest.raises(SolverError, match="scale prior"):
        graph.error(values)
    with pytest.raises(SolverError, match="scale prior"):
        graph.linearize(values)
    with pytest.raises(SolverError, match="scale prior"):
        gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()


def run_isolated(body: str) -> subprocess.CompletedProcess:
    """Run ``body`` in a fresh interpreter (a crash must not take pytest down)."""
    prelude = textwrap.dedent("""
        import sys
        import numpy as np
        from tests.graph.test_factor_twins import guarded
        from vid2cad_fg.core.errors import SolverError
    """)
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(body)],
                          capture_output=True, text=True, cwd=ROOT,
                          check=False)


def test_guard_does_not_crash_the_process():
    proc = run_isolated("""
        for case in ["nan-residual", "inf-residual", "residual-shape", "nan-jacobian",
                     "jacobian-shape"]:
            factor, values = guarded(case)
            try:
                factor.linearize(values)
            except SolverError:
                print("SolverError", case)
        print("done")
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("SolverError") == 5 and proc.stdout.rstrip().endswith("done")


def test_guard_too_few_jacobians():
    proc = run_isolated("""
        import gtsam
        from vid2cad_fg.graph.factors.base import custom_factor
        A, B = gtsam.symbol("x", 2), gtsam.symbol("y", 2)
        factor = custom_factor(gtsam.noiseModel.Unit.Create(2), [A, B], [2, 2],
                               lambda v, _want=True: (v.atVector(A), [np.eye(2)]), "few")
        values = gtsam.Values()
        values.insert(A, np.array([1.0, 2.0]))
        values.insert(B, np.array([3.0, 4.0]))
        try:
            factor.linearize(values)
        except SolverError:
            print("SolverError")
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "SolverError"


def test_guard_traceback_locals_are_safe_to_repr():
    proc = run_isolated("""
        factor, values = guarded("jacobian-shape")
        try:
            factor.linearize(values)
        except SolverError as exc:
            tb = exc.__traceback__
            while tb is not None:
                for value in list(tb.tb_frame.f_locals.values()):
                    repr(value)
                tb = tb.tb_next
        print("survived")
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "survived"
