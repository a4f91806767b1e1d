"""Image terms with the cameras as ``Pose3`` variables ``T_wc``, and factors on any object's keys.

For each image term with camera keys and several seeded states, :func:`check_factor` asserts
that the factor's error is the pure residual, that central differences through
``values.retract`` (``Pose3``: ``T_wc Exp([omega, v])``) equal the analytic Jacobians w.r.t. the
object and every camera, and that the linearization is the analytic system whitened by the
robust model. The keyed factor's error also equals the constant-camera factor's at the same
cameras, and the camera-point Jacobian equals GTSAM's ``Pose3.transformTo`` derivative.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from tests.graph.helpers import box_state, make_values, project, random_cameras
from tests.graph.test_factors import CFG, check_factor, rotation_state
from vid2cad_fg.graph.factors.base import (
    DEFAULT_KEYS,
    ObjectKeys,
    beta_key,
    camera_keys,
    camera_point_jacobian,
    camera_poses,
    kappa_key,
    per_camera_blocks,
)
from vid2cad_fg.graph.factors.box import box_factor, box_residual
from vid2cad_fg.graph.factors.centre import (
    angular_ray_residual,
    centre_ray_factor,
    centre_rays,
    paper_centre_factors,
    ray_camera_jacobian,
    ray_residual,
    reprojection_factors,
    translation_camera_jacobian,
    translation_residual,
)
from vid2cad_fg.graph.factors.floor import floor_factor
from vid2cad_fg.graph.factors.manhattan import manhattan_factor
from vid2cad_fg.graph.factors.rotation import (
    rotation_camera_jacobian,
    rotation_factor,
    rotation_residual,
)
from vid2cad_fg.graph.factors.scale import scale_factor

SEEDS = range(4)
OBJ = ObjectKeys.for_object(3)          # not the batch solve's keys


def X(j: int) -> int:
    """Key of camera j's Pose3 variable."""
    return gtsam.symbol("x", j)


def with_cameras(items: dict, T_cw: np.ndarray) -> tuple[gtsam.Values, list[int]]:
    """Values of ``items`` plus Pose3 ``T_wc = T_cw^-1`` under keys x0..x{N-1}."""
    cams = [X(j) for j in range(len(T_cw))]
    poses = {k: gtsam.Pose3(np.linalg.inv(T)) for k, T in zip(cams, T_cw)}
    return make_values({**items, **poses}), cams


def assert_same_error(keyed: gtsam.NonlinearFactor, constant: gtsam.NonlinearFactor,
                      values: gtsam.Values) -> None:
    np.testing.assert_allclose(keyed.unwhitenedError(values), constant.unwhitenedError(values),
                               rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------------- helpers


def test_camera_point_jacobian_is_gtsams_transform_to_derivative():
    rng = np.random.default_rng(0)
    for _ in range(5):
        pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3))
        H_pose, H_point = np.zeros((3, 6), order="F"), np.zeros((3, 3), order="F")
        P_c = pose.transformTo(rng.normal(size=3) * 3, H_pose, H_point)
        np.testing.assert_allclose(camera_point_jacobian(P_c), H_pose, atol=1e-12)


def test_per_camera_blocks_place_each_frames_rows():
    J = np.arange(2 * 3 * 6, dtype=float).reshape(2, 3, 6) + 1
    first, second = per_camera_blocks(J)
    np.testing.assert_array_equal(first[:3], J[0])
    np.testing.assert_array_equal(second[3:], J[1])
    assert not first[3:].any() and not second[:3].any()


def test_object_keys_are_distinct_per_object_and_default_to_the_batch_keys():
    assert ObjectKeys.for_object(0) == DEFAULT_KEYS
    assert [DEFAULT_KEYS.kappa(i) for i in range(3)] == [kappa_key(i) for i in range(3)]
    assert [DEFAULT_KEYS.beta(i) for i in range(3)] == [beta_key(i) for i in range(3)]
    keys = set()
    for i in range(5):
        k = ObjectKeys.for_object(i)
        keys |= {k.rot, k.centre, k.logscale} | {k.kappa(f) for f in range(4)} \
            | {k.beta(f) for f in range(4)}
    assert len(keys) == 5 * (3 + 8)
    with pytest.raises(ValueError):
        DEFAULT_KEYS.kappa(2**32)
    with pytest.raises(ValueError):
        ObjectKeys.for_object(2**24).beta(0)


def test_camera_keys_tell_constant_poses_from_keys():
    assert camera_keys(np.tile(np.eye(4), (2, 1, 1))) is None
    assert camera_keys(np.array([X(0), X(1)])) == [X(0), X(1)]
    assert camera_keys([X(2)]) == [X(2)]
    with pytest.raises(ValueError):
        camera_keys([X(0), X(0)])


def test_every_constructor_uses_the_keys_it_is_given():
    rng = np.random.default_rng(1)
    K, T = random_cameras(rng, 2, np.zeros(3))
    verts = rng.uniform(-1, 1, size=(8, 3))
    up, units = np.array([0.0, 0.0, 1.0]), np.ones((2, 4))
    obj3 = [OBJ.rot, OBJ.centre, OBJ.logscale]
    made = {
        "rotation": (rotation_factor(T, np.tile(np.eye(3), (2, 1, 1)), "none", 1, 1, keys=OBJ),
                     [OBJ.rot]),
        "ray": (centre_ray_factor(K, T, np.zeros((2, 2)), 0.1, 1, 1, keys=OBJ), [OBJ.centre]),
        "box": (box_factor(verts, K, T, np.zeros((2, 4)), units, 0.05, 1, 1, units, keys=OBJ),
                obj3),
        "scale": (scale_factor(np.ones((2, 3)), 1, 1, keys=OBJ), [OBJ.logscale]),
        "floor": (floor_factor(verts, up, 0.0, 1, 1, keys=OBJ), obj3),
        "manhattan": (manhattan_factor(np.array([1.0, 0, 0]), up, 1, 1, keys=OBJ), [OBJ.rot]),
        "reprojection": (reprojection_factors(K, T, np.zeros((2, 2)), 1, 1, units[:, :2],
                                              keys=OBJ)[0], [OBJ.centre]),
    }
    for name, (factor, expected) in made.items():
        assert list(factor.keys()) == expected, name
    default = scale_factor(np.ones((2, 3)), 1, 1)
    assert list(default.keys()) == [DEFAULT_KEYS.logscale]


# ------------------------------------------------------------------------------------ rotation


def camera_stack(rng: np.random.Generator, E_R: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_cw with rotations E_R and random translations."""
    T = np.tile(np.eye(4), (len(E_R), 1, 1))
    T[:, :3, :3] = E_R
    T[:, :3, 3] = rng.normal(size=(len(E_R), 3))
    return T


@pytest.mark.parametrize("symmetry", ["none", "rot2", "rot4", "inf"])
@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_factor_camera_jacobians(symmetry, seed):
    R, E_R, R_pred = rotation_state(seed, symmetry)
    T_cw = camera_stack(np.random.default_rng(seed), E_R)
    values, cams = with_cameras({OBJ.rot: R}, T_cw)
    weight, threshold = 0.1, 0.3
    factor = rotation_factor(cams, R_pred, symmetry, weight, threshold, keys=OBJ)
    assert list(factor.keys()) == [OBJ.rot] + cams

    def pure(v, _want=True):
        Rv, E = v.atRot3(OBJ.rot).matrix(), camera_poses(v, cams)[1][:, :3, :3]
        r, J = rotation_residual(Rv, E, R_pred, symmetry)
        return r, [J] + per_camera_blocks(rotation_camera_jacobian(Rv, E, R_pred, symmetry))

    check_factor(factor, values, pure, [3] + [6] * len(cams), weight, threshold)
    assert_same_error(factor, rotation_factor(T_cw, R_pred, symmetry, weight, threshold,
                                              keys=OBJ), values)
    _, jacs = pure(values)
    assert all(not J[:, 3:].any() for J in jacs[1:])     # the camera position does not enter


# ----------------------------------------------------------------------------------- centre rays


def keyed_ray_state(seed: int, clamped: bool, n: int = 5, min_depth: float = 0.1):
    """t, K, T_cw, noisy pixel centres; ``clamped``: two cameras 4 and 7 cm from t and a third
    turned away from it, so their foot of perpendicular lies below ``min_depth``."""
    rng = np.random.default_rng(6000 + seed)
    while True:
        t = rng.normal(size=3)
        K, T = random_cameras(rng, n, t)
        if clamped:
            for i, d in ((0, 0.04), (1, 0.07)):
                T[i] = random_cameras(rng, 1, t, distance=(d, d))[1][0]
        c = project(K, T, t[None])[:, 0] + rng.normal(scale=3.0, size=(n, 2))
        if clamped:               # turn camera 2 by 180 degrees about its y axis
            T[2] = np.diag([-1.0, 1.0, -1.0, 1.0]) @ T[2]
        origins, dirs = centre_rays(K, T, c)
        beta = np.einsum("ni,ni->n", t - origins, dirs)
        if np.all(np.abs(beta - min_depth) > 1e-3) and np.any(beta > min_depth):
            assert np.any(beta < min_depth) == clamped
            return t, K, T, c


@pytest.mark.parametrize("ref_depth", [None, 2.5], ids=["ray", "angular"])
@pytest.mark.parametrize("clamped", [False, True], ids=["free", "clamped"])
@pytest.mark.parametrize("seed", SEEDS)
def test_centre_ray_factor_camera_jacobians(seed, clamped, ref_depth):
    min_depth, weight, threshold = 0.1, 7.0, 0.01
    t, K, T_cw, c = keyed_ray_state(seed, clamped, min_depth=min_depth)
    values, cams = with_cameras({OBJ.centre: t}, T_cw)
    factor = centre_ray_factor(K, cams, c, min_depth, weight, threshold, ref_depth, keys=OBJ)
    assert list(factor.keys()) == [OBJ.centre] + cams

    def pure(v, _want=True):
        T_wc, T = camera_poses(v, cams)
        origins, dirs = centre_rays(K, T, c)
        tv = v.atPoint3(OBJ.centre)
        if ref_depth is None:
            r, J = ray_residual(tv, origins, dirs, min_depth)
        else:
            r, J = angular_ray_residual(tv, origins, dirs, min_depth, ref_depth)
        J_cam = ray_camera_jacobian(tv, origins, dirs, T_wc[:, :3, :3], min_depth, ref_depth)
        return r, [J] + per_camera_blocks(J_cam)

    check_factor(factor, values, pure, [3] + [6] * len(cams), weight, threshold)
    assert_same_error(factor, centre_ray_factor(K, T_cw, c, min_depth, weight, threshold,
                                                ref_depth, keys=OBJ), values)


# ---------------------------------------------------------------------------- paper l_t, l_kappa


@pytest.mark.parametrize("seed", SEEDS)
def test_paper_translation_factor_camera_jacobians(seed):
    rng = np.random.default_rng(7000 + seed)
    n, min_depth = 4, CFG["solver"]["min_depth"]
    t_true = rng.normal(size=3)
    K, T = random_cameras(rng, n, t_true)
    c = project(K, T, t_true[None])[:, 0] + rng.normal(scale=3.0, size=(n, 2))
    unit_scale = np.stack([2 * K[:, 0, 2], 2 * K[:, 1, 2]], axis=1)
    aux = [10, 11, 40, 41]                                    # global frame indices
    items = {OBJ.centre: t_true + rng.normal(scale=0.05, size=3)}
    for i in range(n):
        items[OBJ.kappa(aux[i])] = c[i] + rng.normal(scale=4.0, size=2)
        items[OBJ.beta(aux[i])] = np.array([np.log(rng.uniform(2.0, 5.0))])
    values, cams = with_cameras(items, T)
    factors = paper_centre_factors(K, cams, c, CFG, unit_scale, keys=OBJ, aux_ids=aux)
    constant = paper_centre_factors(K, T, c, CFG, unit_scale, keys=OBJ, aux_ids=aux)
    for i in range(n):
        prior, trans = factors[2 * i], factors[2 * i + 1]
        assert list(prior.keys()) == [OBJ.kappa(aux[i])]
        assert list(trans.keys()) == [OBJ.kappa(aux[i]), OBJ.beta(aux[i]), OBJ.centre, cams[i]]

        def pure(v, _want=True, *, i=i):
            kv, uv = v.atVector(OBJ.kappa(aux[i])), v.atVector(OBJ.beta(aux[i]))[0]
            T_cw = v.atPose3(cams[i]).inverse().matrix()
            r, jac = translation_residual(kv, uv, v.atPoint3(OBJ.centre), K[i], T_cw, min_depth)
            return r, jac + [translation_camera_jacobian(kv, uv, K[i], T_cw, min_depth)]

        check_factor(trans, values, pure, [2, 1, 3, 6], CFG["weights"]["t"], CFG["robust"]["t"])
        assert_same_error(trans, constant[2 * i + 1], values)


# --------------------------------------------------------------------------------- reprojection


@pytest.mark.parametrize("seed", SEEDS)
def test_reprojection_with_camera_keys_is_the_triangulation_factor(seed):
    """GenericProjectionFactor on (T_wc, t) gives TriangulationFactor's error at the same pose."""
    rng = np.random.default_rng(8000 + seed)
    t = rng.normal(size=3)
    K, T = random_cameras(rng, 3, t)
    c = project(K, T, t[None])[:, 0] + rng.normal(scale=3.0, size=(3, 2))
    units = np.ones((3, 2))
    values, cams = with_cameras({OBJ.centre: t + rng.normal(scale=0.05, size=3)}, T)
    keyed = reprojection_factors(K, cams, c, 3.0, 0.002, units, keys=OBJ)
    for i, (fk, fc) in enumerate(zip(keyed, reprojection_factors(K, T, c, 3.0, 0.002, units,
                                                                 keys=OBJ))):
        assert list(fk.keys()) == [cams[i], OBJ.centre]
        assert_same_error(fk, fc, values)


# ------------------------------------------------------------------------------------------ box


@pytest.mark.parametrize("near_case", [False, True], ids=["in-front", "behind-near-clip"])
@pytest.mark.parametrize("kind", ["amodal", "modal"])
@pytest.mark.parametrize("seed", SEEDS)
def test_box_factor_camera_jacobians(seed, kind, near_case):
    st = box_state(seed, kind, near_case)
    weight, threshold = 3.0, 0.004
    rest = (st["boxes"], st["mask"], st["near"])
    values, cams = with_cameras({OBJ.rot: st["R"], OBJ.centre: st["t"],
                                 OBJ.logscale: st["log_s"]}, st["T"])
    factor = box_factor(st["verts"], st["K"], cams, *rest, weight, threshold,
                        st["unit_scale"], keys=OBJ)
    assert list(factor.keys()) == [OBJ.rot, OBJ.centre, OBJ.logscale] + cams

    def pure(v, _want=True):
        T_cw = camera_poses(v, cams)[1]
        r, jac = box_residual(v.atRot3(OBJ.rot).matrix(), v.atPoint3(OBJ.centre),
                              v.atVector(OBJ.logscale), st["verts"], st["K"], T_cw, *rest,
                              camera_jacobian=True)
        return r, jac[:3] + per_camera_blocks(jac[3])

    _, jacs = pure(values)
    dropped = st["mask"].reshape(-1) == 0
    assert all(not J[dropped].any() for J in jacs)
    check_factor(factor, values, pure, [3, 3, 3] + [6] * len(cams), weight, threshold,
                 st["unit_scale"].reshape(-1))
    assert_same_error(factor, box_factor(st["verts"], st["K"], st["T"], *rest, weight,
                                         threshold, st["unit_scale"], keys=OBJ), values)
