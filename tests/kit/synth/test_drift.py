"""Simulated pose drift (synth/drift.py): what moves, by how much, and what does not."""

from __future__ import annotations

import copy

import gtsam
import numpy as np

from vid2cad_fg.kit.synth.drift import DriftModel, drift_poses, drifted_trajectory, pose_errors
from vid2cad_fg.kit.synth.simulate import generate


def line(n: int) -> np.ndarray:
    """(n, 4, 4) camera -> world poses turning and walking along x."""
    return np.stack([gtsam.Pose3(gtsam.Rot3.Yaw(0.05 * k), np.array([0.1 * k, 0.0, 1.5]))
                     .matrix() for k in range(n)])


def tangent_rms(deltas: list[np.ndarray]) -> tuple[float, float]:
    """RMS norms (degrees, metres) of the Pose3 logs of (4, 4) relative motions."""
    logs = np.stack([gtsam.Pose3.Logmap(gtsam.Pose3(d)) for d in deltas])
    return (float(np.degrees(np.sqrt(np.mean(np.sum(logs[:, :3] ** 2, 1))))),
            float(np.sqrt(np.mean(np.sum(logs[:, 3:] ** 2, 1)))))


def test_walk_steps_have_the_stated_size():
    """Without jitter, the error of each relative motion is one walk step: RMS 2 cm, 0.6 deg."""
    true = line(3000)
    got = drifted_trajectory(true, np.random.default_rng(0), DriftModel(0.02, 0.6, 0.0, 0.0))
    errs = [np.linalg.inv(np.linalg.inv(true[k - 1]) @ true[k])
            @ (np.linalg.inv(got[k - 1]) @ got[k]) for k in range(1, len(true))]
    deg, m = tangent_rms(errs)
    assert abs(deg - 0.6) < 0.03 and abs(m - 0.02) < 0.001
    np.testing.assert_allclose(got[0], true[0], atol=1e-12)     # the world is frame 0's
    t, _ = pose_errors(got, true)
    assert t[-1] > 0.3 and t[:10].mean() < t[-100:].mean()      # it accumulates


def test_jitter_alone_does_not_accumulate():
    true = line(3000)
    got = drifted_trajectory(true, np.random.default_rng(1), DriftModel(0.0, 0.0, 0.01, 0.5))
    deg, m = tangent_rms([np.linalg.inv(a) @ b for a, b in zip(true, got)])
    assert abs(deg - 0.5) < 0.03 and abs(m - 0.01) < 0.0005
    t, _ = pose_errors(got, true)
    assert t.max() < 0.05


def test_drift_poses_changes_only_the_poses(tmp_path):
    video = generate(tmp_path, seed=4, n_objects=3, n_frames=10, profile="low")
    doc = drift_poses(video.detections, seed=4)
    assert doc == drift_poses(video.detections, seed=4)                  # seeded
    assert doc != drift_poses(video.detections, seed=5)
    for a, b in zip(video.detections["frames"], doc["frames"]):
        assert a["detections"] == b["detections"] and a["K"] == b["K"]
        assert set(a) == set(b)
    given = np.array([f["camera_to_world"] for f in doc["frames"]])
    t, r = pose_errors(given, video.poses)
    assert 0.0 < t.mean() < 0.2 and 0.0 < r.mean() < 5.0
    assert video.detections["frames"][0]["camera_to_world"] == video.poses[0].tolist()

    inverse = copy.deepcopy(video.detections)           # a file giving world_to_camera
    for f in inverse["frames"]:
        f["world_to_camera"] = np.linalg.inv(np.asarray(f.pop("camera_to_world"))).tolist()
    out = drift_poses(inverse, seed=4)
    assert all("camera_to_world" not in f for f in out["frames"])
    np.testing.assert_allclose([np.linalg.inv(f["world_to_camera"]) for f in out["frames"]],
                               given, atol=1e-9)
