"""Box reprojection term ``l_sb`` (paper eq. 8): project the CAD's vertex set, take its 2D
bounding box, compare the four sides with the detected box.

Modal boxes: a detected side within ``border_margin`` pixels of the image border is where the
object was truncated, not where it ends, so that side is dropped (its row is a constant zero).
Partly behind the camera: a vertex nearer than ``near_clip`` is projected as if it were at depth
``near_clip`` (its depth derivative is zero there), so the residual stays finite and continuous
however the object sits; the solver's own bound keeps the centre in front.

Cameras are constant (N, 4, 4) ``T_cw`` or ``Pose3`` variables ``T_wc`` (see
:mod:`.base`); the vertices' camera points then also move with the camera.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ...geometry import skew
from .base import (
    DEFAULT_KEYS,
    Cameras,
    ObjectKeys,
    camera_keys,
    camera_point_jacobian,
    camera_poses,
    custom_factor,
    per_camera_blocks,
    robust_noise,
)


def box_mask(boxes: np.ndarray, width: np.ndarray, height: np.ndarray, kind: str,
             margin: float) -> np.ndarray:
    """(N, 4) float mask of the box sides that carry information.

    Args:
        boxes: (N, 4) ``x0, y0, x1, y1`` pixels. width, height: (N,) image sizes.
        kind: ``amodal`` (every side counts) or ``modal`` (drop sides on the border).
    """
    if kind == "amodal":
        return np.ones_like(boxes)
    border = np.stack([np.zeros_like(width), np.zeros_like(height), width, height], axis=1)
    return (np.abs(boxes - border) > margin).astype(float)


def box_residual(R: np.ndarray, t: np.ndarray, log_s: np.ndarray, verts: np.ndarray,
                 K: np.ndarray, T_cw: np.ndarray, boxes: np.ndarray, mask: np.ndarray,
                 near: float, jacobians: bool = True,
                 camera_jacobian: bool = False) -> tuple[np.ndarray, list[np.ndarray]]:
    """Projected-box minus detected-box sides, stacked over frames.

    Args:
        R: (3, 3) rotation. t: (3,) box centre. log_s: (3,) log-scale.
        verts: (M, 3) CAD vertices relative to the CAD's box centre.
        K: (N, 3, 3). T_cw: (N, 4, 4). boxes: (N, 4) pixels. mask: (N, 4) from :func:`box_mask`.
        near: depth clamp in metres.
        jacobians: compute the Jacobians too (else an empty list is returned).
        camera_jacobian: with ``jacobians``, append the (N, 4, 6) derivative of each frame's
            four sides w.r.t. the right perturbation ``T_wc Exp([omega, v])`` of its camera.

    Returns:
        r: (4N,) pixels, and Jacobians (4N, 3) w.r.t. rotation (right perturbation),
        centre, and log-scale (then the camera one, if asked).
    """
    n = len(K)
    sv = verts * np.exp(log_s)                                  # (M, 3)
    P = (t + sv @ R.T) @ T_cw[:, :3, :3].transpose(0, 2, 1) + T_cw[:, None, :3, 3]  # (N, M, 3)
    z = np.maximum(P[..., 2], near)
    u = (K[:, None, 0, 0] * P[..., 0] + K[:, None, 0, 1] * P[..., 1]) / z + K[:, None, 0, 2]
    v = (K[:, None, 1, 1] * P[..., 1]) / z + K[:, None, 1, 2]
    idx = np.stack([u.argmin(1), v.argmin(1), u.argmax(1), v.argmax(1)], axis=1)  # (N, 4)
    rows = np.arange(n)[:, None]
    side = np.where(np.arange(4) % 2 == 0, u[rows, idx], v[rows, idx])
    r = (side - boxes) * mask
    if not jacobians:
        return r.reshape(-1), []
    D = _side_derivative(P[rows, idx], near, K) * mask[..., None, None]
    E_R = T_cw[:, None, :3, :3]                                 # (N, 1, 3, 3)
    J_rot = D @ (-(E_R @ R) @ skew(sv[idx]))                    # (N, 4, 1, 3)
    J_t = D @ E_R
    J_s = D @ (E_R @ R) @ (np.eye(3) * sv[idx][..., None, :])
    jac = [J.reshape(4 * n, 3) for J in (J_rot, J_t, J_s)]
    if camera_jacobian:
        jac.append((D @ camera_point_jacobian(P[rows, idx])).reshape(n, 4, 6))
    return r.reshape(-1), jac


def _side_derivative(P: np.ndarray, near: float, K: np.ndarray) -> np.ndarray:
    """(N, 4, 1, 3) derivative of each side's coordinate w.r.t. its extreme camera point.

    P: (N, 4, 3) camera points of the extreme vertices. Sides 0, 2 are
    ``u = (fx x + skew y) / z + cx``; sides 1, 3 are ``v = fy y / z + cy``, with
    ``z = max(depth, near)`` (zero depth derivative where clamped).
    """
    zc = np.maximum(P[..., 2], near)
    is_u = (np.arange(4) % 2 == 0)[None, :]
    a = np.where(is_u, K[:, None, 0, 0], 0.0)
    b = np.where(is_u, K[:, None, 0, 1], K[:, None, 1, 1])
    out = np.zeros(P.shape[:2] + (1, 3))
    out[..., 0, 0] = a / zc
    out[..., 0, 1] = b / zc
    out[..., 0, 2] = np.where(P[..., 2] > near, -(a * P[..., 0] + b * P[..., 1]) / zc**2, 0.0)
    return out


def box_factor(verts: np.ndarray, K: np.ndarray, cameras: Cameras, boxes: np.ndarray,
               mask: np.ndarray, near: float, weight: float, threshold: float,
               unit_scale: np.ndarray, *,
               keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Stacked robust box factor (pixels, divided per row by ``unit_scale``) on ``keys``
    (rot, centre, logscale), and on the cameras when they are variables.

    Args:
        verts: (M, 3) CAD vertices about the CAD's box centre. K: (N, 3, 3).
        cameras: (N, 4, 4) constant ``T_cw``, or N ``Pose3`` keys (``T_wc``).
        boxes: (N, 4) detected ``x0, y0, x1, y1`` pixels. mask: (N, 4) from :func:`box_mask`.
        near: depth clamp, metres. unit_scale: (N, 4) (image width/height, or ones).
    """
    noise = robust_noise(weight, threshold, unit_scale.reshape(-1))
    cams = camera_keys(cameras)
    obj = [keys.rot, keys.centre, keys.logscale]

    def state(values: gtsam.Values):
        return (values.atRot3(keys.rot).matrix(), values.atPoint3(keys.centre),
                values.atVector(keys.logscale))

    if cams is None:
        def residual(values: gtsam.Values, want: bool):
            return box_residual(*state(values), verts, K, cameras, boxes, mask, near, want)

        return custom_factor(noise, obj, [3, 3, 3], residual, "box factor")

    def keyed(values: gtsam.Values, want: bool):
        T_cw = camera_poses(values, cams)[1]
        r, jac = box_residual(*state(values), verts, K, T_cw, boxes, mask, near, want, want)
        return r, (jac[:3] + per_camera_blocks(jac[3]) if want else [])

    return custom_factor(noise, obj + cams, [3, 3, 3] + [6] * len(cams), keyed, "box factor")
