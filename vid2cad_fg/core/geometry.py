"""Small rotation and projection helpers shared by every stage.

Quaternions are ``[w, x, y, z]``; rotations act on column vectors. Symmetries are rotations
about the CAD's +y axis applied on the right (docs/formats.md).
"""

from __future__ import annotations

import functools

import numpy as np

SYMMETRY_ORDER = {"none": 1, "rot2": 2, "rot4": 4}
SCAN2CAD_SYMMETRY = {
    "__SYM_NONE": "none",
    "__SYM_ROTATE_UP_2": "rot2",
    "__SYM_ROTATE_UP_4": "rot4",
    "__SYM_ROTATE_UP_INF": "inf",
}


def normalize_symmetry(label: str | None) -> str | None:
    """Map a symmetry label (ours or Scan2CAD's) to ``none|rot2|rot4|inf``; None if unknown."""
    if label is None:
        return "none"
    label = SCAN2CAD_SYMMETRY.get(label, label)
    return label if label in ("none", "rot2", "rot4", "inf") else None


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(4,) ``[w, x, y, z]`` quaternion (any norm > 0) -> (3, 3) rotation matrix."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion ``[w, x, y, z]`` with w >= 0."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, dtype=float)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rot_y(theta: float) -> np.ndarray:
    """(3, 3) rotation by ``theta`` radians about +y."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@functools.lru_cache(maxsize=16)
def symmetry_rotations(symmetry: str, inf_steps: int = 36) -> np.ndarray:
    """(n, 3, 3) the rotations ``Ry(2 pi k / n)`` of a symmetry label (read-only, cached).

    ``inf`` is sampled every ``360 / inf_steps`` degrees (36 -> every 10 degrees, as the
    Scan2CAD evaluator does).
    """
    n = inf_steps if symmetry == "inf" else SYMMETRY_ORDER[symmetry]
    out = np.stack([rot_y(2 * np.pi * k / n) for k in range(n)])
    out.setflags(write=False)
    return out


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Geodesic angle in radians between two (3, 3) rotations."""
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def symmetric_rotation_error(R: np.ndarray, R_gt: np.ndarray, symmetry: str) -> float:
    """Angle in radians between R and the closest symmetric copy ``R_gt Ry(2 pi k/n)``.

    ``inf`` is exact: the angle between the two +y axes.
    """
    if symmetry == "inf":
        c = float(np.dot(R[:, 1], R_gt[:, 1]))
        return float(np.arccos(np.clip(c, -1.0, 1.0)))
    return min(rotation_angle(R, R_gt @ S) for S in symmetry_rotations(symmetry))


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) vectors -> (..., 3, 3) cross-product matrices ``[v]x``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def project_orthonormal(M: np.ndarray) -> np.ndarray:
    """Closest (3, 3) rotation to a (3, 3) matrix in Frobenius norm (SVD, det +1)."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def is_rotation(R: np.ndarray, tol: float = 1e-4) -> bool:
    """True for a finite (3, 3) matrix with ``R R^T = I`` and ``det R = +1`` within tol."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return False
    return bool(np.abs(R @ R.T - np.eye(3)).max() < tol and abs(np.linalg.det(R) - 1) < tol)


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """(4, 4) inverse of a rigid (4, 4) transform, in closed form ``[R^T | -R^T t]``."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def project_points(K: np.ndarray, T_cw: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Project (N, 3) world points with (3, 3) K and (4, 4) world->camera; returns (N, 2).

    Points at or behind the camera give non-finite values; callers that need finite output
    clamp depth themselves (see ``graph/factors/box.py``).
    """
    P = X @ T_cw[:3, :3].T + T_cw[:3, 3]
    q = P @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]
