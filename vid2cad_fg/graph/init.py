"""Data-driven initialisation of one object (the degeneracy test and the triangulation it uses,
:func:`geometry_status` and :func:`triangulate`, are :mod:`vid2cad_fg.core.rays`').

Instead of the paper's constant start (t = 0, s = 1, R = I) the solver starts from
  * the robust (IRLS, L1-like) intersection of the centre rays,
  * a symmetry- and flip-aware robust mean of the per-frame rotations lifted to the world,
  * the median predicted scale, or else the scale that makes the CAD's projected boxes match.
"""

from __future__ import annotations

import numpy as np

from ..core.geometry import project_orthonormal, symmetry_rotations
from ..core.rays import geometry_status, single_view_depth, triangulate
from .factors.box import box_mask, box_residual
from .problem import ObjectProblem

ROT_TRUNCATION = np.deg2rad(30.0)   # frames further than this from the candidate are outliers
BOX_DEPTH_RATIO = 0.8               # :func:`box_depth_centre`'s single-view depth ratio (the
                                    #   tracker's prediction uses 0.9: associate/motion.py)

__all__ = ["BOX_DEPTH_RATIO", "ROT_TRUNCATION", "box_depth_centre", "geometry_status",
           "init_rotation", "init_scale", "symmetry_distance", "triangulate"]


def box_depth_centre(problem: ObjectProblem, origins: np.ndarray, dirs: np.ndarray,
                     scale: np.ndarray) -> np.ndarray:
    """(3,) centre from single-frame depths (:func:`~vid2cad_fg.core.rays.single_view_depth`
    at :data:`BOX_DEPTH_RATIO`): object size over box size along each ray, median point."""
    extent = problem.verts.max(0) - problem.verts.min(0)
    diag3d = np.linalg.norm(extent * scale)
    diag2d = np.linalg.norm(problem.boxes[:, 2:] - problem.boxes[:, :2], axis=1)
    f = 0.5 * (problem.K[:, 0, 0] + problem.K[:, 1, 1])
    depth = single_view_depth(f, diag3d, np.maximum(diag2d, 1.0), BOX_DEPTH_RATIO)
    z_dir = np.einsum("nj,nj->n", problem.T_cw[:, 2, :3], dirs)  # camera z of each ray
    lam = depth / np.maximum(z_dir, 1e-3)
    return np.median(origins + lam[:, None] * dirs, axis=0)


def symmetry_distance(A: np.ndarray, W: np.ndarray, symmetry: str) -> np.ndarray:
    """(C, N) angle in radians between (C, 3, 3) A and the closest copy of each (N, 3, 3) W."""
    if symmetry == "inf":
        return np.arccos(np.clip(np.einsum("ci,ni->cn", A[:, :, 1], W[:, :, 1]), -1.0, 1.0))
    best = _best_traces(A, W, symmetry).max(axis=2)
    return np.arccos(np.clip((best - 1.0) / 2.0, -1.0, 1.0))


def _best_traces(A: np.ndarray, W: np.ndarray, symmetry: str) -> np.ndarray:
    """(C, N, n) ``tr(A_c^T W_i S_k)`` for every symmetric copy S_k."""
    M = np.einsum("cji,njk->cnik", A, W)                       # A^T W
    return np.einsum("cnik,ski->cns", M, symmetry_rotations(symmetry))


def init_rotation(problem: ObjectProblem, symmetry: str) -> np.ndarray:
    """(3, 3) robust, symmetry- and flip-aware mean of the lifted per-frame rotations."""
    has = problem.has_rotation
    if not has.any():
        return np.eye(3)
    W = np.einsum("nji,njk->nik", problem.T_cw[has, :3, :3], problem.rotations[has])
    w = problem.scores[has]
    cand = W[:: max(1, len(W) // 64)]
    D = symmetry_distance(cand, W, symmetry)
    best = cand[np.argmin((np.minimum(D, ROT_TRUNCATION) * w).sum(1))]
    inlier = symmetry_distance(best[None], W, symmetry)[0] < ROT_TRUNCATION
    return _mean_aligned(best, W[inlier], w[inlier], symmetry)


def _mean_aligned(best: np.ndarray, W: np.ndarray, w: np.ndarray, symmetry: str) -> np.ndarray:
    """Chordal mean of W (N, 3, 3), each taken at its symmetric copy closest to ``best``."""
    if symmetry == "inf":
        y = (w[:, None] * W[:, :, 1]).sum(0)
        y /= np.linalg.norm(y)
        x = best[:, 0] - np.dot(best[:, 0], y) * y
        x /= np.linalg.norm(x)
        return np.stack([x, y, np.cross(x, y)], axis=1)
    copies = symmetry_rotations(symmetry)
    k = _best_traces(best[None], W, symmetry)[0].argmax(axis=1)
    return project_orthonormal(np.einsum("n,nij->ij", w, W @ copies[k]))


def init_scale(problem: ObjectProblem, R: np.ndarray, t: np.ndarray, near: float) -> np.ndarray:
    """(3,) median predicted scale, or the isotropic scale that makes projected boxes fit."""
    if problem.has_scale.any():
        return np.median(problem.scales[problem.has_scale], axis=0)
    mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1], "amodal", 0.0)
    r, _ = box_residual(R, t, np.zeros(3), problem.verts, problem.K, problem.T_cw,
                        problem.boxes, mask, near)
    proj = (r.reshape(-1, 4) + problem.boxes)
    ratio = np.linalg.norm(problem.boxes[:, 2:] - problem.boxes[:, :2], axis=1) / np.maximum(
        np.linalg.norm(proj[:, 2:] - proj[:, :2], axis=1), 1e-6)
    return np.full(3, float(np.clip(np.median(ratio), 1e-2, 1e2)))
