"""Simulated camera-pose drift: the poses a SLAM front end would hand the solver.

The detections of a simulated video were made with the true cameras; :func:`drift_poses`
replaces the poses the solver is given by a drifting estimate of them, as visual odometry
makes one: each frame's relative motion picks up a small error that is never corrected (a
random walk along the trajectory, turning and shifting everything after it), and every pose
carries an independent jitter. The first frame's pose is exact but for its jitter: the
world frame is the first camera's, as in SLAM.

Per frame k (in frame order), with ``T_k`` the true camera -> world pose::

    H_0 = T_0,   H_k = H_(k-1) (T_(k-1)^-1 T_k) Exp(w_k)      (the drifting estimate)
    G_k = H_k Exp(j_k)                                         (the pose the solver is given)

``w_k`` and ``j_k`` are ``[omega, v]`` tangent vectors in the camera frame (gtsam's Pose3
right perturbation), each component normal with standard deviation ``magnitude / sqrt(3)``,
so that the RMS norm of a step is the magnitude: ``walk_m`` / ``walk_deg`` per frame and
``jitter_m`` / ``jitter_deg``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import gtsam
import numpy as np

__all__ = ["DriftModel", "drift_poses", "drifted_trajectory", "pose_errors"]


@dataclass(frozen=True)
class DriftModel:
    """RMS norms of the per-frame random-walk step and of the per-frame jitter."""

    walk_m: float = 0.02
    walk_deg: float = 0.6
    jitter_m: float = 0.01
    jitter_deg: float = 0.5


def drifted_trajectory(poses: np.ndarray, rng: np.random.Generator,
                       model: DriftModel = DriftModel()) -> np.ndarray:
    """(T, 4, 4) drifted camera -> world poses of (T, 4, 4) true ones ``poses`` (in frame
    order), drawn from ``rng`` (see the module docstring)."""
    out = np.empty_like(poses, dtype=float)
    H = np.asarray(poses[0], dtype=float)
    for k, T in enumerate(np.asarray(poses, dtype=float)):
        if k:
            rel = np.linalg.inv(poses[k - 1]) @ T
            H = H @ rel @ _exp(rng, model.walk_deg, model.walk_m)
        out[k] = H @ _exp(rng, model.jitter_deg, model.jitter_m)
    return out


def drift_poses(detections: dict, seed: int = 0,
                model: DriftModel = DriftModel()) -> dict:
    """A copy of a detections.json document whose frames' ``camera_to_world`` drift
    (:func:`drifted_trajectory`, frames in the file's order, seeded by ``seed``); detections,
    intrinsics and every other key unchanged. A frame given ``world_to_camera`` keeps that key
    (drifted)."""
    doc = copy.deepcopy(detections)
    frames = doc["frames"]                       # temporal order is the file's (formats.md)
    true = np.stack([_camera_to_world(f) for f in frames])
    drifted = drifted_trajectory(true, np.random.default_rng([seed, 7]), model)
    for frame, pose in zip(frames, drifted):
        if "world_to_camera" in frame:
            frame["world_to_camera"] = np.linalg.inv(pose).tolist()
        else:
            frame["camera_to_world"] = pose.tolist()
    return doc


def pose_errors(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame camera-centre distance (metres) and rotation angle (degrees) between
    (T, 4, 4) camera -> world ``estimate`` and ``truth``: two (T,) arrays."""
    dt = np.linalg.norm(estimate[:, :3, 3] - truth[:, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", estimate[:, :3, :3], truth[:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return dt, np.degrees(np.arccos(cos))


def _camera_to_world(frame: dict) -> np.ndarray:
    if "camera_to_world" in frame:
        return np.asarray(frame["camera_to_world"], dtype=float)
    return np.linalg.inv(np.asarray(frame["world_to_camera"], dtype=float))


def _exp(rng: np.random.Generator, deg: float, metres: float) -> np.ndarray:
    """(4, 4) ``Pose3.Expmap([omega, v])`` of normal components with RMS norms ``deg``
    (rotation) and ``metres`` (translation)."""
    xi = np.r_[rng.normal(0.0, np.radians(deg) / np.sqrt(3.0), 3),
               rng.normal(0.0, metres / np.sqrt(3.0), 3)]
    return gtsam.Pose3.Expmap(xi).matrix()
