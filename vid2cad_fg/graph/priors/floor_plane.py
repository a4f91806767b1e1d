"""The scene's up direction and floor height from the solved objects, for the support prior
(:mod:`.factors.floor`).

Nothing in the input says which way is up (docs/formats.md: any world frame), so both come from
the objects: every CAD's +y is its up axis, so the objects' up axes lifted to the world agree
on the world's up direction; the floor is the (detection-weighted) median height of the
lowest points of the objects of classes that stand on the floor.
"""

from __future__ import annotations

import numpy as np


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


def weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    """The weighted median of (N,) ``x`` with (N,) positive weights ``w``."""
    order = np.argsort(x)
    cum = np.cumsum(np.asarray(w, dtype=float)[order])
    return float(np.asarray(x)[order][np.searchsorted(cum, 0.5 * cum[-1])])
