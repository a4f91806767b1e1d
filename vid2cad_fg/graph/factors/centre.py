"""Centre and translation terms (paper eqs. 3-4) in three interchangeable forms.

``paper``: the faithful form, with per-frame auxiliaries kappa_i (2D, pixels) and
beta_i = min_depth + exp(u_i) > min_depth (the hard bound beta_i > 0.1 m):
    l_kappa = || kappa_i - c_i ||_1            (a built-in PriorFactorVector)
    l_t     = || o_i + beta_i d(kappa_i) - t ||_1, with d(k) = E_R^T K^-1 [k; 1]
``ray``: the auxiliaries eliminated in closed form. Moving kappa by one pixel moves the
back-projected point by ``beta / f`` metres, so while ``a_t * beta / f < a_kappa`` (any depth
below ~175 m at the paper's weights and f ~ 1170 px) the optimum keeps ``kappa_i = c_i`` and the
term is ``a_t`` times the distance of ``t`` to the ray through ``c_i``; beta_i is the foot of the
perpendicular, clamped to ``min_depth``. One stacked factor instead of 2N variables. This is the
exact elimination only with kappa in pixels: with ``solver.image_units: normalized`` one unit of
kappa is a whole image width and the paper's optimum moves kappa_i onto the projection of t
instead, so there ``ray`` is a (benchmarked) departure, not a rewrite.
``angular`` (the default): the ``ray`` residual of each frame divided by its depth beta_i
(and multiplied by a reference depth, so that the weights keep their metric meaning there).
The metric distance to a ray grows with depth for the same error of a predicted centre, so the
metric form lowers its cost by moving the object towards the cameras: with noisy centres and
short baselines it places objects too close, and the box term then makes them too small.
``reprojection``: the image-space alternative the paper argues against, with GTSAM's built-in
``TriangulationFactorCal3_S2`` per frame (``GenericProjectionFactorCal3_S2`` when the cameras
are ``Pose3`` variables).

Cameras are constant (N, 4, 4) ``T_cw`` or ``Pose3`` variables ``T_wc`` (see :mod:`.base`);
with variables the rays move with their camera: the origin is the camera centre, the
direction ``R_wc K^-1 [c; 1]`` (normalised).
"""

from __future__ import annotations

import gtsam
import numpy as np

from ...core.geometry import skew
from ...core.rays import centre_rays
from .base import (
    DEFAULT_KEYS,
    Cameras,
    ObjectKeys,
    camera_keys,
    camera_poses,
    custom_factor,
    per_camera_blocks,
    robust_noise,
)


def ray_residual(t: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                 min_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """Offset of ``t`` from the nearest point of each ray at depth >= ``min_depth``.

    Args:
        t: (3,) box centre, or (N, 3) one per ray. origins, dirs: (N, 3) rays (unit
            directions).

    Returns:
        r: (3N,) ``t - o_i - beta_i d_i`` in metres; J: (3N, 3) derivative w.r.t. t (each
        ray's own ``t`` when ``t`` is (N, 3)).
    """
    rel = t - origins
    beta = np.einsum("ni,ni->n", rel, dirs)
    free = beta > min_depth
    beta = np.where(free, beta, min_depth)
    r = rel - beta[:, None] * dirs
    J = np.eye(3)[None] - free[:, None, None] * dirs[:, :, None] * dirs[:, None, :]
    return r.reshape(-1), J.reshape(-1, 3)


def angular_ray_residual(t: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                         min_depth: float, ref_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ray_residual` of each ray divided by its depth ``beta_i`` and multiplied by
    ``ref_depth``: its length is ``ref_depth * tan(angle between the ray and t)``.

    The metric distance to a ray grows with depth for the same angular error of a predicted
    centre, so the metric form pulls noisy objects towards the cameras (closer and smaller);
    this form does not.

    Returns:
        r: (3N,) metres at ``ref_depth``; J: (3N, 3) derivative w.r.t. t (each ray's own
        ``t`` when ``t`` is (N, 3)).
    """
    rel = t - origins
    beta = np.einsum("ni,ni->n", rel, dirs)
    free = beta > min_depth
    beta = np.where(free, beta, min_depth)
    p = rel - beta[:, None] * dirs                               # (N, 3) offset from the ray
    dp = np.eye(3)[None] - free[:, None, None] * dirs[:, :, None] * dirs[:, None, :]
    dbeta = free[:, None] * dirs                                 # (N, 3)
    r = ref_depth * p / beta[:, None]
    J = ref_depth * (dp / beta[:, None, None]
                     - p[:, :, None] * dbeta[:, None, :] / beta[:, None, None] ** 2)
    return r.reshape(-1), J.reshape(-1, 3)


def ray_camera_jacobian(t: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                        R_wc: np.ndarray, min_depth: float,
                        ref_depth: float | None = None) -> np.ndarray:
    """(N, 3, 6) derivative of each frame's rows of :func:`ray_residual` (or, with
    ``ref_depth``, :func:`angular_ray_residual`) w.r.t. the right perturbation
    ``T_wc Exp([omega, v])`` of its camera.

    The origin moves by ``R_wc v`` and the direction ``d = R_wc m`` by ``-R_wc [m]x omega``
    (``m`` the unit camera-frame direction). ``R_wc``: (N, 3, 3) camera -> world rotations.
    """
    rel = t[None, :] - origins
    beta = np.einsum("ni,ni->n", rel, dirs)
    free = beta > min_depth
    beta = np.where(free, beta, min_depth)
    p = rel - beta[:, None] * dirs                                   # (N, 3)
    dp_drel = np.eye(3)[None] - free[:, None, None] * dirs[:, :, None] * dirs[:, None, :]
    b = beta[:, None, None]
    dp_dd = -(free[:, None, None] * dirs[:, :, None] * rel[:, None, :]) - b * np.eye(3)
    if ref_depth is None:
        dr_drel, dr_dd = dp_drel, dp_dd
    else:                                    # r = ref p / beta, d beta = free (d.drel + rel.dd)
        db_drel, db_dd = free[:, None] * dirs, free[:, None] * rel
        dr_drel = ref_depth * (dp_drel / b - p[:, :, None] * db_drel[:, None, :] / b**2)
        dr_dd = ref_depth * (dp_dd / b - p[:, :, None] * db_dd[:, None, :] / b**2)
    m = np.einsum("nji,nj->ni", R_wc, dirs)                          # camera-frame directions
    return np.concatenate([dr_dd @ (-R_wc @ skew(m)), dr_drel @ (-R_wc)], axis=2)


def _ray(t: np.ndarray, origins: np.ndarray, dirs: np.ndarray, min_depth: float,
         ref_depth: float | None) -> tuple[np.ndarray, np.ndarray]:
    if ref_depth is None:
        return ray_residual(t, origins, dirs, min_depth)
    return angular_ray_residual(t, origins, dirs, min_depth, ref_depth)


def ray_factor(origins: np.ndarray, dirs: np.ndarray, min_depth: float, weight: float,
               threshold: float, ref_depth: float | None = None, *,
               keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Stacked point-to-ray factor on ``keys.centre`` for constant (N, 3) world rays (origins,
    unit directions; weight a_t, metres); angular (:func:`angular_ray_residual`) when
    ``ref_depth`` is given."""
    noise = robust_noise(weight, threshold, np.ones(3 * len(origins)))

    def residual(values: gtsam.Values, _want: bool):
        r, J = _ray(values.atPoint3(keys.centre), origins, dirs, min_depth, ref_depth)
        return r, [J]

    return custom_factor(noise, [keys.centre], [3], residual, "ray factor")


def centre_ray_factor(K: np.ndarray, cameras: Cameras, c: np.ndarray, min_depth: float,
                      weight: float, threshold: float, ref_depth: float | None = None, *,
                      keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """The ``ray`` (or, with ``ref_depth``, ``angular``) centre term of (N, 2) predicted
    centres ``c`` (pixels) seen with (N, 3, 3) intrinsics ``K``, on ``keys.centre``.

    ``cameras``: (N, 4, 4) constant ``T_cw`` (then this is :func:`ray_factor` of
    :func:`centre_rays`), or N ``Pose3`` keys (``T_wc``), which the factor then also has
    (Jacobians w.r.t. ``T_wc Exp([omega, v])``). Residual (3N,) metres (at ``ref_depth``).
    """
    cams = camera_keys(cameras)
    if cams is None:
        origins, dirs = centre_rays(K, cameras, c)
        return ray_factor(origins, dirs, min_depth, weight, threshold, ref_depth, keys=keys)
    noise = robust_noise(weight, threshold, np.ones(3 * len(c)))

    def keyed(values: gtsam.Values, want: bool):
        T_wc, T_cw = camera_poses(values, cams)
        origins, dirs = centre_rays(K, T_cw, c)
        t = values.atPoint3(keys.centre)
        r, J = _ray(t, origins, dirs, min_depth, ref_depth)
        if not want:
            return r, []
        J_cam = ray_camera_jacobian(t, origins, dirs, T_wc[:, :3, :3], min_depth, ref_depth)
        return r, [J] + per_camera_blocks(J_cam)

    return custom_factor(noise, [keys.centre] + cams, [3] + [6] * len(cams), keyed,
                         "ray factor")


def translation_residual(kappa: np.ndarray, u: float, t: np.ndarray, K: np.ndarray,
                         T_cw: np.ndarray, min_depth: float):
    """The paper's l_t for one frame: ``o + beta E_R^T K^-1 [kappa; 1] - t``.

    Args:
        kappa: (2,) pixels. u: log of ``beta - min_depth``. t: (3,). K: (3, 3). T_cw: (4, 4).

    Returns:
        r: (3,) metres, and Jacobians (3, 2) w.r.t. kappa, (3, 1) w.r.t. u, (3, 3) w.r.t. t.
    """
    E_R, e_t = T_cw[:3, :3], T_cw[:3, 3]
    A = E_R.T @ np.linalg.inv(K)                          # pixel -> world direction, (3, 3)
    ray = A @ np.array([kappa[0], kappa[1], 1.0])
    beta = min_depth + np.exp(u)
    r = -E_R.T @ e_t + beta * ray - t
    return r, [beta * A[:, :2], (np.exp(u) * ray)[:, None], -np.eye(3)]


def translation_camera_jacobian(kappa: np.ndarray, u: float, K: np.ndarray,
                                T_cw: np.ndarray, min_depth: float) -> np.ndarray:
    """(3, 6) derivative of :func:`translation_residual` w.r.t. the right perturbation
    ``T_wc Exp([omega, v])`` of the camera: ``[-beta R_wc [a]x, R_wc]``, ``a = K^-1 [kappa; 1]``.
    """
    R_wc = T_cw[:3, :3].T
    a = np.linalg.solve(K, np.array([kappa[0], kappa[1], 1.0]))
    beta = min_depth + np.exp(u)
    return np.concatenate([-beta * R_wc @ skew(a), R_wc], axis=1)


def paper_centre_factors(K: np.ndarray, cameras: Cameras, c: np.ndarray, cfg: dict,
                         unit_scale: np.ndarray, *, keys: ObjectKeys = DEFAULT_KEYS,
                         aux_ids: np.ndarray | None = None) -> list[gtsam.NonlinearFactor]:
    """Per-frame l_kappa (built-in prior, image units) and l_t (custom, metres) factors.

    Args:
        K: (N, 3, 3). cameras: (N, 4, 4) constant ``T_cw`` or N ``Pose3`` keys (``T_wc``).
        c: (N, 2) predicted centres, pixels. cfg: ``weights``/``robust`` ``t``, ``kappa`` and
            ``solver.min_depth``. unit_scale: (N, 2) (image width/height, or ones).
        keys: the object's keys; frame i's auxiliaries are ``keys.kappa(aux_ids[i])`` and
            ``keys.beta(aux_ids[i])``.
        aux_ids: (N,) ints naming the frames' auxiliaries (default 0 .. N-1); pass global
            frame indices when frames of one object are added one at a time.
    """
    w, rb, min_depth = cfg["weights"], cfg["robust"], cfg["solver"]["min_depth"]
    t_noise = robust_noise(w["t"], rb["t"], np.ones(3))
    cams = camera_keys(cameras)
    ids = range(len(K)) if aux_ids is None else [int(a) for a in aux_ids]
    factors: list[gtsam.NonlinearFactor] = []
    for i, aux in enumerate(ids):
        k_noise = robust_noise(w["kappa"], rb["kappa"], unit_scale[i])
        factors.append(gtsam.PriorFactorVector(keys.kappa(aux), c[i], k_noise))
        camera = cameras[i] if cams is None else cams[i]
        factors.append(_translation_factor(aux, K[i], camera, min_depth, t_noise, keys))
    return factors


def _translation_factor(aux: int, K: np.ndarray, camera: np.ndarray | int, min_depth: float,
                        noise: gtsam.noiseModel.Base, obj: ObjectKeys) -> gtsam.CustomFactor:
    keys = [obj.kappa(aux), obj.beta(aux), obj.centre]
    name = f"translation factor {aux}"
    if isinstance(camera, np.ndarray):
        def residual(values: gtsam.Values, _want: bool):
            kappa, u = values.atVector(keys[0]), values.atVector(keys[1])[0]
            return translation_residual(kappa, u, values.atPoint3(obj.centre), K, camera,
                                        min_depth)

        return custom_factor(noise, keys, [2, 1, 3], residual, name)

    def keyed(values: gtsam.Values, want: bool):
        kappa, u = values.atVector(keys[0]), values.atVector(keys[1])[0]
        T_cw = values.atPose3(camera).inverse().matrix()
        r, jac = translation_residual(kappa, u, values.atPoint3(obj.centre), K, T_cw, min_depth)
        return r, jac + [translation_camera_jacobian(kappa, u, K, T_cw, min_depth)]

    return custom_factor(noise, keys + [camera], [2, 1, 3, 6], keyed, name)


def reprojection_factors(K: np.ndarray, cameras: Cameras, c: np.ndarray, weight: float,
                         threshold: float, unit_scale: np.ndarray, *,
                         keys: ObjectKeys = DEFAULT_KEYS) -> list[gtsam.NonlinearFactor]:
    """Built-in factors per frame projecting ``keys.centre`` and comparing it with ``c_i``
    (pixels, divided by ``unit_scale`` (N, 2)): ``TriangulationFactorCal3_S2`` for constant
    (N, 4, 4) ``T_cw``, ``GenericProjectionFactorCal3_S2`` for N ``Pose3`` keys (``T_wc``)."""
    cams = camera_keys(cameras)
    factors = []
    for i in range(len(K)):
        cal = gtsam.Cal3_S2(K[i][0, 0], K[i][1, 1], K[i][0, 1], K[i][0, 2], K[i][1, 2])
        noise = robust_noise(weight, threshold, unit_scale[i])
        if cams is not None:
            factors.append(gtsam.GenericProjectionFactorCal3_S2(c[i], noise, cams[i],
                                                                keys.centre, cal))
            continue
        pose = gtsam.Pose3(np.linalg.inv(cameras[i]))
        camera = gtsam.PinholeCameraCal3_S2(pose, cal)
        factors.append(gtsam.TriangulationFactorCal3_S2(camera, c[i], noise, keys.centre))
    return factors
