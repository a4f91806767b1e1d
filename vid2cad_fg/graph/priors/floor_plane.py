"""The scene's up direction and floor height from the solved objects, for the support prior
(:mod:`.factors.floor`).

Nothing in the input says which way is up (docs/formats.md: any world frame), so both come from
the objects: every CAD's +y is its up axis, so the objects' up axes lifted to the world agree
on the world's up direction; the floor is the (detection-weighted) median height of the
lowest points of the objects of classes that stand on the floor.
"""

from __future__ import annotations

import numpy as np

from .walls import horizontal_basis


def estimate_up(rotations: np.ndarray, weights: np.ndarray,
                max_angle_deg: float) -> np.ndarray | None:
    """(3,) unit world up, or None when the objects do not agree.

    Args:
        rotations: (N, 3, 3) CAD -> world rotations. weights: (N,) non-negative.
        max_angle_deg: objects whose up axis is further than this from the estimate are
            outliers; None unless the inliers hold more than half the weight.
    """
    Y = rotations[:, :, 1]                                       # (N, 3) CAD +y in the world
    w = np.asarray(weights, dtype=float)
    if len(Y) == 0 or w.sum() <= 0:
        return None
    up = Y.T @ w
    cos = np.cos(np.radians(max_angle_deg))
    for _ in range(3):                                           # re-estimate on the inliers
        if np.linalg.norm(up) < 1e-9:
            return None
        up = up / np.linalg.norm(up)
        inlier = Y @ up >= cos
        if w[inlier].sum() <= 0.5 * w.sum():
            return None
        up = Y[inlier].T @ w[inlier]
    return up / np.linalg.norm(up)


def bottom_height(R: np.ndarray, centre: np.ndarray, s: np.ndarray, verts: np.ndarray,
                  up: np.ndarray) -> float:
    """Height along ``up`` of the lowest of the (M, 3) CAD vertices (about the box centre)
    placed by (3, 3) ``R``, (3,) ``centre`` and (3,) scale ``s``."""
    return float(np.min((centre + (verts * s) @ R.T) @ up))


def lowest_point(R: np.ndarray, centre: np.ndarray, s: np.ndarray, verts: np.ndarray,
                 up: np.ndarray) -> np.ndarray:
    """(3,) world position of the lowest along ``up`` of the (M, 3) CAD vertices (about the
    box centre) placed by (3, 3) ``R``, (3,) ``centre`` and (3,) scale ``s``."""
    pts = centre + (verts * s) @ R.T
    return pts[int(np.argmin(pts @ up))]


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    """The weighted median of (N,) ``x`` with (N,) positive weights ``w``."""
    order = np.argsort(x)
    cum = np.cumsum(np.asarray(w, dtype=float)[order])
    return float(np.asarray(x)[order][np.searchsorted(cum, 0.5 * cum[-1])])


def up_sigma(rotations: np.ndarray, weights: np.ndarray, up: np.ndarray,
             max_angle_deg: float) -> float:
    """Standard error (radians, per horizontal axis) of :func:`estimate_up`'s ``up`` from
    its inliers' (N, 3, 3) rotations and (N,) weights: the weighted scatter of their up axes
    about it, over their effective number (``(sum w)^2 / sum w^2``)."""
    Y = rotations[:, :, 1]
    w = np.asarray(weights, dtype=float) * (Y @ up >= np.cos(np.radians(max_angle_deg)))
    perp = np.sum((Y - np.outer(Y @ up, up)) ** 2, axis=1)      # (N,) squared tilt
    scatter = float(w @ perp) / (2.0 * w.sum())
    return float(np.sqrt(scatter * (w @ w) / w.sum() ** 2))


def fit_floor(points: np.ndarray, weights: np.ndarray, up: np.ndarray, tolerance: float,
              sigma_up: float, rounds: int = 5) -> tuple[np.ndarray, float]:
    """The floor plane under (N, 3) objects' lowest points: (3,) unit normal, height along it.

    Starts at the plane normal to ``up`` through the (N,) ``weights``-weighted median
    height; then, ``rounds`` times, a robust (Tukey biweight) weighted least-squares plane
    through the points within ``tolerance`` (metres) of the current one, its normal held to
    ``up`` by a Gaussian prior of ``sigma_up`` radians per axis (:func:`up_sigma`), the
    points' noise their robust scatter about the current plane (1.4826 x the median
    absolute residual, at least 1 cm). With fewer than 3 points of non-zero weight the plane
    stays as it is.
    """
    w = np.asarray(weights, dtype=float)
    normal, height = up, weighted_median(points @ up, w)
    basis = horizontal_basis(up)
    tight = max(sigma_up, 1e-6) ** -2
    for _ in range(rounds):
        r = points @ normal - height
        near = np.abs(r) <= tolerance
        if near.sum() < 3:
            break
        sigma_b = max(1.4826 * float(np.median(np.abs(r[near]))), 0.01)
        u = r / (4.685 * sigma_b)
        W = near * w / w[near].mean() * np.clip(1.0 - u ** 2, 0.0, None) ** 2 / sigma_b ** 2
        if np.count_nonzero(W) < 3:
            break
        A = np.stack([points @ basis[0], points @ basis[1], -np.ones(len(points))], axis=1)
        M = A.T @ (A * W[:, None]) + np.diag([tight, tight, 0.0])
        a, b, h = np.linalg.solve(M, A.T @ (W * -(points @ up)))
        n = up + a * basis[0] + b * basis[1]
        normal, height = n / np.linalg.norm(n), float(h / np.linalg.norm(n))
    return normal, height
