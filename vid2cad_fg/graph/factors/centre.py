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
``TriangulationFactorCal3_S2`` per frame.
"""

from __future__ import annotations

import gtsam
import numpy as np

from .base import CENTRE, beta_key, custom_factor, kappa_key, robust_noise


def centre_rays(K: np.ndarray, T_cw: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rays through the predicted centres.

    Args:
        K: (N, 3, 3) intrinsics. T_cw: (N, 4, 4) world -> camera. c: (N, 2) pixels.

    Returns:
        origins (N, 3) camera centres; directions (N, 3) unit vectors.
    """
    E_R, e_t = T_cw[:, :3, :3], T_cw[:, :3, 3]
    origins = -np.einsum("nji,nj->ni", E_R, e_t)
    pix = np.concatenate([c, np.ones((len(c), 1))], axis=1)
    cam = np.linalg.solve(K, pix[..., None])[..., 0]
    d = np.einsum("nji,nj->ni", E_R, cam)
    return origins, d / np.linalg.norm(d, axis=1, keepdims=True)


def ray_residual(t: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                 min_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """Offset of ``t`` from the nearest point of each ray at depth >= ``min_depth``.

    Args:
        t: (3,) box centre. origins, dirs: (N, 3) rays (unit directions).

    Returns:
        r: (3N,) ``t - o_i - beta_i d_i`` in metres; J: (3N, 3) derivative w.r.t. t.
    """
    rel = t[None, :] - origins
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
        r: (3N,) metres at ``ref_depth``; J: (3N, 3) derivative w.r.t. t.
    """
    rel = t[None, :] - origins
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


def ray_factor(origins: np.ndarray, dirs: np.ndarray, min_depth: float, weight: float,
               threshold: float, ref_depth: float | None = None) -> gtsam.CustomFactor:
    """Stacked point-to-ray factor on :data:`CENTRE` ((N, 3) rays, weight a_t, metres);
    angular (:func:`angular_ray_residual`) when ``ref_depth`` is given."""
    noise = robust_noise(weight, threshold, np.ones(3 * len(origins)))

    def residual(values: gtsam.Values, _want: bool):
        t = values.atPoint3(CENTRE)
        if ref_depth is None:
            r, J = ray_residual(t, origins, dirs, min_depth)
        else:
            r, J = angular_ray_residual(t, origins, dirs, min_depth, ref_depth)
        return r, [J]

    return custom_factor(noise, [CENTRE], [3], residual, "ray factor")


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


def paper_centre_factors(K: np.ndarray, T_cw: np.ndarray, c: np.ndarray, cfg: dict,
                         unit_scale: np.ndarray) -> list[gtsam.NonlinearFactor]:
    """Per-frame l_kappa (built-in prior) and l_t (custom) factors for (N, ...) frames."""
    w, rb, min_depth = cfg["weights"], cfg["robust"], cfg["solver"]["min_depth"]
    t_noise = robust_noise(w["t"], rb["t"], np.ones(3))
    factors: list[gtsam.NonlinearFactor] = []
    for i in range(len(K)):
        k_noise = robust_noise(w["kappa"], rb["kappa"], unit_scale[i])
        factors.append(gtsam.PriorFactorVector(kappa_key(i), c[i], k_noise))
        factors.append(_translation_factor(i, K[i], T_cw[i], min_depth, t_noise))
    return factors


def _translation_factor(i: int, K: np.ndarray, T_cw: np.ndarray, min_depth: float,
                        noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    keys = [kappa_key(i), beta_key(i), CENTRE]

    def residual(values: gtsam.Values, _want: bool):
        kappa, u = values.atVector(keys[0]), values.atVector(keys[1])[0]
        return translation_residual(kappa, u, values.atPoint3(CENTRE), K, T_cw, min_depth)

    return custom_factor(noise, keys, [2, 1, 3], residual, f"translation factor {i}")


def reprojection_factors(K: np.ndarray, T_cw: np.ndarray, c: np.ndarray, weight: float,
                         threshold: float, unit_scale: np.ndarray) -> list[gtsam.NonlinearFactor]:
    """Built-in ``TriangulationFactorCal3_S2`` per frame: project t, compare with c_i (px)."""
    factors = []
    for i in range(len(K)):
        cal = gtsam.Cal3_S2(K[i][0, 0], K[i][1, 1], K[i][0, 1], K[i][0, 2], K[i][1, 2])
        pose = gtsam.Pose3(np.linalg.inv(T_cw[i]))
        camera = gtsam.PinholeCameraCal3_S2(pose, cal)
        noise = robust_noise(weight, threshold, unit_scale[i])
        factors.append(gtsam.TriangulationFactorCal3_S2(camera, c[i], noise, CENTRE))
    return factors
