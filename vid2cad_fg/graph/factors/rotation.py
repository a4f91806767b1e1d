"""Per-frame rotation term ``l_R = || R_i - E_R R ||_F`` (paper eq. 5), symmetry-aware.

For ``rot2``/``rot4`` the residual of each frame is taken at the symmetric copy ``R Ry(2 pi k/n)``
closest to the prediction; for ``inf`` it is ``sqrt(2) (E_R R e_y - R_i e_y)``, whose squared
norm equals ``min_theta || R_i - E_R R Ry(theta) ||_F^2`` exactly.

``E_R`` is the world -> camera rotation of frame i: constant, or that of a ``Pose3`` camera
variable ``T_wc`` (``E_R = R_wc^T``), whose rotation the prediction then also constrains.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ...core.geometry import skew, symmetry_rotations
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

E_Y = np.array([0.0, 1.0, 0.0])


def rows_per_frame(symmetry: str) -> int:
    """Residual rows one frame contributes: 3 for ``inf``, else the 9 matrix entries."""
    return 3 if symmetry == "inf" else 9


def rotation_residual(R: np.ndarray, E_R: np.ndarray, R_pred: np.ndarray,
                      symmetry: str) -> tuple[np.ndarray, np.ndarray]:
    """Stacked residual of all frames and its Jacobian w.r.t. a right perturbation of R.

    Args:
        R: (3, 3) CAD -> world rotation.
        E_R: (N, 3, 3) world -> camera rotations.
        R_pred: (N, 3, 3) predicted CAD -> camera rotations.
        symmetry: ``none``, ``rot2``, ``rot4`` or ``inf``.

    Returns:
        r: (N * rows,) residual, frame-major; rows = :func:`rows_per_frame`.
        J: (N * rows, 3) derivative for ``R -> R Exp(w)``.
    """
    return rotation_rows(E_R @ R, R_pred, symmetry)


def rotation_rows(B: np.ndarray, R_pred: np.ndarray,
                  symmetry: str) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rotation_residual` of the (N, 3, 3) products ``B = E_R R`` (one per frame, so
    that frames of several objects, each with its own ``R``, can be stacked)."""
    if symmetry == "inf":
        r = np.sqrt(2.0) * (B[:, :, 1] - R_pred[:, :, 1])    # (N, 3)
        J = -np.sqrt(2.0) * B @ skew(E_Y)                    # (N, 3, 3)
        return r.reshape(-1), J.reshape(-1, 3)
    S = _closest_copies(B, R_pred, symmetry)                 # (N, 3, 3)
    r = np.swapaxes(B @ S - R_pred, 1, 2)                    # row j = column j of the matrix
    J = -B[:, None] @ skew(np.swapaxes(S, 1, 2))             # (N, 3 cols, 3, 3)
    return r.reshape(-1), J.reshape(-1, 3)


def _closest_copies(B: np.ndarray, R_pred: np.ndarray, symmetry: str) -> np.ndarray:
    """(N, 3, 3) the symmetry rotation S_k minimising ||B S_k - R_pred||_F per frame."""
    copies = symmetry_rotations(symmetry)                    # (n, 3, 3)
    # ||B S - A||^2 = 6 - 2 tr(A^T B S): maximise the trace.
    M = np.einsum("nji,njk->nik", R_pred, B)                 # A^T B, (N, 3, 3)
    traces = np.einsum("nik,cki->nc", M, copies)             # tr(A^T B S_c), (N, n)
    return copies[np.argmax(traces, axis=1)]


def rotation_camera_jacobian(R: np.ndarray, E_R: np.ndarray, R_pred: np.ndarray,
                             symmetry: str) -> np.ndarray:
    """(N, rows, 6) derivative of each frame's rows of :func:`rotation_residual` w.r.t. the
    right perturbation ``T_wc Exp([omega, v])`` of its camera (``E_R -> Exp(-omega) E_R``;
    the ``v`` columns are zero). Arguments as in :func:`rotation_residual`."""
    B = E_R @ R
    if symmetry == "inf":
        J_w = np.sqrt(2.0) * skew(B[:, :, 1])                # (N, 3, 3)
    else:
        C = B @ _closest_copies(B, R_pred, symmetry)         # (N, 3, 3)
        J_w = skew(np.swapaxes(C, 1, 2)).reshape(len(E_R), 9, 3)   # d col_j = [col_j]x omega
    return np.concatenate([J_w, np.zeros_like(J_w)], axis=2)


def rotation_factor(cameras: Cameras, R_pred: np.ndarray, symmetry: str, weight: float,
                    threshold: float, *,
                    keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Stacked robust rotation factor on ``keys.rot`` for N frames (Frobenius units).

    Args:
        cameras: (N, 3, 3) world -> camera rotations ``E_R``, or (N, 4, 4) ``T_cw`` (rotation
            part used), or N ``Pose3`` keys (``T_wc``; the factor then also has those keys,
            Jacobians w.r.t. ``T_wc Exp([omega, v])``).
        R_pred: (N, 3, 3) predicted CAD -> camera rotations.
        symmetry: ``none``, ``rot2``, ``rot4`` or ``inf``.
    """
    rows = rows_per_frame(symmetry) * len(R_pred)
    noise = robust_noise(weight, threshold, np.ones(rows))
    cams = camera_keys(cameras)
    if cams is None:
        E_R = np.asarray(cameras)[:, :3, :3]

        def residual(values: gtsam.Values, _want: bool):
            r, J = rotation_residual(values.atRot3(keys.rot).matrix(), E_R, R_pred, symmetry)
            return r, [J]

        return custom_factor(noise, [keys.rot], [3], residual, "rotation factor")

    def keyed(values: gtsam.Values, want: bool):
        R, E_R = values.atRot3(keys.rot).matrix(), camera_poses(values, cams)[1][:, :3, :3]
        r, J = rotation_residual(R, E_R, R_pred, symmetry)
        if not want:
            return r, []
        return r, [J] + per_camera_blocks(rotation_camera_jacobian(R, E_R, R_pred, symmetry))

    return custom_factor(noise, [keys.rot] + cams, [3] + [6] * len(cams), keyed,
                         "rotation factor")
