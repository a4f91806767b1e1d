"""The drift model of the given camera trajectory (``cameras.model: drift``; docs/refine.md).

A SLAM or odometry trajectory errs in two ways: each frame's relative motion picks up a small
error that is never corrected (a random walk: the drift), and every pose carries its own
jitter. With ``X_k`` the true camera -> world pose of the k-th frame (the variable the
objects' image terms use), ``Y_k`` the drifting estimate without the jitter and ``G_k`` the
given pose::

    Y_0 = X_0,   Y_(k-1)^-1 Y_k = (X_(k-1)^-1 X_k) Exp(w_k)     (the walk, w_k ~ N(0, walk))
    G_k = Y_k Exp(j_k)                                          (the jitter, j_k ~ N(0, jitter))

(tangent vectors ``[omega, v]`` in the camera frame, gtsam's right perturbation; the model
:func:`vid2cad_fg.kit.synth.drift.drifted_trajectory` simulates). The graph holds ``X_k`` and
``Y_k`` (k >= 1; ``Y_0`` is ``X_0``): a ``PriorFactorPose3`` at ``G_k`` on ``Y_k`` (``X_0``)
with the jitter sigmas and a :func:`walk_factor` on ``(X_(k-1), X_k, Y_(k-1), Y_k)`` with the
walk sigmas (for k = 1 ``Y_0 = X_0`` cancels: ``Log(X_1^-1 Y_1)``, a built-in between-factor).
Unlike a between-factor at the given relative motion ``G_(k-1)^-1 G_k`` (which
holds the walk step and two jitters, shared by neighbouring factors) the jitter stays a
per-frame error that the objects can remove without bending the trajectory.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from .factors.base import custom_factor

__all__ = ["add_drift_factors", "drift_key", "insert_drift_values", "walk_factor",
           "walk_residual"]


def drift_key(position: int) -> int:
    """gtsam key ``y<position>`` of the ``Pose3`` drifting estimate ``Y`` (camera -> world,
    the given pose without its jitter) of the frame at ``position`` (>= 1; ``Y_0`` is the
    first camera's own variable)."""
    return gtsam.symbol("y", int(position))


def walk_residual(X1: gtsam.Pose3, X2: gtsam.Pose3, Y1: gtsam.Pose3, Y2: gtsam.Pose3,
                  want: bool = True) -> tuple[np.ndarray, list[np.ndarray]]:
    """The walk step ``Log((X1^-1 X2)^-1 (Y1^-1 Y2))`` (6,) [omega, v] and its (6, 6)
    Jacobians w.r.t. right perturbations of X1, X2, Y1, Y2 (empty unless ``want``)."""
    A1, A2, B1, B2, C1, C2, L = (np.zeros((6, 6), order="F") for _ in range(7))
    rel_x = X1.between(X2, A1, A2)
    rel_y = Y1.between(Y2, B1, B2)
    r = gtsam.Pose3.Logmap(rel_x.between(rel_y, C1, C2), L)
    if not want:
        return r, []
    LC1, LC2 = L @ C1, L @ C2
    return r, [LC1 @ A1, LC1 @ A2, LC2 @ B1, LC2 @ B2]


def walk_factor(keys: Sequence[int], sigmas: np.ndarray) -> gtsam.CustomFactor:
    """The walk step of frame k >= 2: ``keys`` = (X_(k-1), X_k, Y_(k-1), Y_k), four
    distinct ``Pose3`` keys; (6,) ``sigmas`` (rad, m) of the step, Gaussian."""
    keys = [int(k) for k in keys]
    if len(set(keys)) != 4:
        raise ValueError("the walk factor needs four distinct keys")

    def residual(values: gtsam.Values, want: bool):
        return walk_residual(*(values.atPose3(k) for k in keys), want)

    noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas, dtype=float))
    return custom_factor(noise, keys, [6] * 4, residual, "walk")


def add_drift_factors(graph: gtsam.NonlinearFactorGraph, cameras: Sequence[int],
                      poses: np.ndarray, walk: np.ndarray, jitter: np.ndarray) -> None:
    """The drift model of the (T, 4, 4) given camera -> world ``poses`` of the T camera keys
    ``cameras`` (in the video's order): a prior at each given pose on ``Y_k``
    (:func:`drift_key`; ``Y_0`` = the first camera) with the (6,) ``jitter`` sigmas and a
    walk step per frame k >= 1 with the (6,) ``walk`` sigmas: :func:`walk_factor`, for
    k = 1 (``Y_0 = X_0`` cancels) ``BetweenFactorPose3(X_1, Y_1)`` at the identity."""
    jitter_noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(jitter, dtype=float))
    walk_noise = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(walk, dtype=float))
    y = [int(cameras[0])] + [drift_key(k) for k in range(1, len(poses))]
    for k, T in enumerate(poses):
        graph.add(gtsam.PriorFactorPose3(y[k], gtsam.Pose3(T), jitter_noise))
        if k == 1:
            graph.add(gtsam.BetweenFactorPose3(cameras[1], y[1], gtsam.Pose3(), walk_noise))
        elif k:
            graph.add(walk_factor([cameras[k - 1], cameras[k], y[k - 1], y[k]], walk))


def insert_drift_values(values: gtsam.Values, poses: np.ndarray) -> None:
    """``Y_k`` (k >= 1) into ``values`` at the (T, 4, 4) given poses."""
    for k in range(1, len(poses)):
        values.insert(drift_key(k), gtsam.Pose3(poses[k]))
