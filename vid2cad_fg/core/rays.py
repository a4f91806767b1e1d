"""Centre rays of detections and what they say about a static point: the multi-view geometry
that both association (the tracker's motion model) and the solver's initialisation use.

Cameras are ``(N, 4, 4)`` world -> camera transforms ``T_cw`` and ``(N, 3, 3)`` intrinsics
``K`` (OpenCV pinhole); a ray is an origin (the camera centre) and a unit direction, world frame.
"""

from __future__ import annotations

import numpy as np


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


def geometry_status(origins: np.ndarray, dirs: np.ndarray, min_baseline: float,
                    min_parallax_deg: float) -> str | None:
    """Name the degenerate case of N rays ((N, 3) origins and unit directions), or None.

    ``single-frame``: one ray. ``static-camera``: camera centres within ``min_baseline``.
    ``collinear-views``: every ray within ``min_parallax_deg`` of every other, so depth along
    the common line is unobservable.
    """
    if len(origins) < 2:
        return "single-frame"
    if np.linalg.norm(origins - origins.mean(0), axis=1).max() < min_baseline:
        return "static-camera"
    cos = np.clip(dirs @ dirs.T, -1.0, 1.0)
    if np.rad2deg(np.arccos(cos.min())) < min_parallax_deg:
        return "collinear-views"
    return None


def triangulate(origins: np.ndarray, dirs: np.ndarray, iterations: int = 10,
                delta: float = 0.02) -> np.ndarray:
    """(3,) robust least-squares intersection of (N, 3) lines (IRLS with L1-like weights)."""
    w = np.ones(len(origins))
    P = np.eye(3)[None] - dirs[:, :, None] * dirs[:, None, :]   # (N, 3, 3) projectors
    t = origins.mean(0)
    for _ in range(iterations):
        A = np.einsum("n,nij->ij", w, P)
        b = np.einsum("n,nij,nj->i", w, P, origins)
        t = np.linalg.lstsq(A, b, rcond=None)[0]
        dist = np.linalg.norm(np.einsum("nij,nj->ni", P, t - origins), axis=1)
        w = 1.0 / np.maximum(dist, delta)
    return t


def single_view_depth(focal: np.ndarray | float, size: np.ndarray | float,
                      box_diag: np.ndarray | float, ratio: float,
                      size_per_diag: float = 1.0) -> np.ndarray | float:
    """Depth along the optical axis from one view: object size over box size.

    ``ratio * focal * size / size_per_diag / box_diag``, where the object's 3D diagonal is
    ``size / size_per_diag`` metres, ``box_diag`` is its detected box diagonal in pixels and
    ``ratio`` is the projected box diagonal over ``focal * 3D diagonal / depth`` (below 1: a
    box's image diagonal is shorter than its 3D diagonal seen face on). Element-wise over
    arrays of equal shape. The callers keep their own, measured ratios (the solver's start
    0.8, the tracker's prediction 0.9); the operations are in this order so that each gives
    exactly the numbers it gave before it called this function.
    """
    return ratio * focal * size / size_per_diag / box_diag
