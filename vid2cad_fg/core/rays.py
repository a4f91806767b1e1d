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


def triangulate_normal(origins: np.ndarray, dirs: np.ndarray, iterations: int = 10,
                       delta: float = 0.02) -> np.ndarray:
    """(3,) :func:`triangulate` of (N, 3) lines, from the 3 x 3 normal equations.

    The same IRLS, with ``sum w P`` and ``sum w P o`` formed as ``W I - (w d)^T d`` and
    ``w (o - d (d.o))`` in one product per iteration instead of N projector matrices (and
    the distances from ``|t - o|^2 - (d.(t - o))^2``), solved in closed form (Cramer);
    where the system is near-singular (where :func:`triangulate`'s least squares may
    truncate a singular value) that iteration falls back to the same least squares. Equal to
    :func:`triangulate` to rounding (tests: 1e-9) at a fraction of its cost, for the
    tracker's many small triangulations. The solver's start keeps :func:`triangulate`.
    """
    n = len(origins)
    do = np.einsum("ni,ni->n", dirs, origins)                       # (N,) d.o
    po = origins - dirs * do[:, None]                              # (N, 3) P o
    Z = np.hstack([(dirs[:, :, None] * dirs[:, None, :]).reshape(n, 9), po])  # (N, 12)
    H = np.concatenate([origins, dirs])                            # (2N, 3)
    oo = np.einsum("ni,ni->n", origins, origins)
    w = np.ones(n)
    t = origins.mean(0)
    for _ in range(iterations):
        v = (w @ Z).tolist()                       # sum w d d^T (9), sum w P o (3)
        t = solve_normal(float(w.sum()), v[:9], v[9:])
        h = H @ t                                  # o.t, d.t
        dist2 = (float(t @ t) + oo - 2.0 * h[:n]) - (h[n:] - do) ** 2   # |P (t - o)|^2
        w = 1.0 / np.sqrt(np.maximum(dist2, delta * delta))
    return t


SINGULAR_DET = 1e-13
"""A 3 x 3 normal matrix with ``|det A| <= SINGULAR_DET * |A|_F^3`` is solved by least
squares (this bounds ``s_min / s_max`` from below, far above the ``3 eps`` at which
``numpy.linalg.lstsq`` truncates), else in closed form."""


def solve_normal(W: float, M: list[float], b: list[float]) -> np.ndarray:
    """(3,) solution of ``(W I - M) t = b``, ``M`` a symmetric 3 x 3 matrix as 9 floats (row
    major), ``b`` 3 floats: Cramer's rule in plain floats (a 3 x 3 solve in fewer steps than
    one numpy call), least squares where near-singular."""
    a, d, e, _, f, g, _, _, h = M
    a, f, h = W - a, W - f, W - h                   # A = [[a, -d, -e], [-d, f, -g], [., ., h]]
    d, e, g = -d, -e, -g
    c0, c1, c2 = f * h - g * g, e * g - d * h, d * g - e * f      # cofactors, first row
    det = a * c0 + d * c1 + e * c2
    norm2 = a * a + f * f + h * h + 2.0 * (d * d + e * e + g * g)
    if not abs(det) > SINGULAR_DET * norm2 ** 1.5:
        A = np.array([[a, d, e], [d, f, g], [e, g, h]])
        return np.linalg.lstsq(A, np.array(b), rcond=None)[0]
    x, y, z = b
    inv = [[c0, c1, c2], [c1, a * h - e * e, d * e - a * g], [c2, d * e - a * g, a * f - d * d]]
    return np.array([(r[0] * x + r[1] * y + r[2] * z) / det for r in inv])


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
