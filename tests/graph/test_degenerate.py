"""Degenerate view geometry gets an explicit status and finite numbers, never a crash."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from tests.graph.scenes import config, video_problem
from vid2cad_fg.cad.mesh import load_cad
from vid2cad_fg.core.geometry import matrix_to_quat, project_points, quat_to_matrix
from vid2cad_fg.graph.solve import solve_object


def _keep_first_frame(det):
    det["frames"] = [f for f in det["frames"] if f["detections"]][:1]


def _static_camera(det):
    first = next(f for f in det["frames"] if f["detections"])
    det["frames"] = [dict(copy.deepcopy(first), index=i) for i in range(10)]


def _render(det, gt, tmp, poses, allow_behind=False):
    """Replace the frames by exact detections of ``gt`` from (4, 4) camera-to-world poses."""
    model = load_cad(tmp / det["cad_models"][0]["path"] if det["cad_models"] else None) \
        if det["cad_models"] else None
    R, s, t = quat_to_matrix(gt["q"]), np.asarray(gt["s"]), np.asarray(gt["t"])
    X = t + model.vertices @ (R * s).T
    centre = t + R @ (s * model.box_center)
    template = det["frames"][0]
    K = np.asarray(template["K"])
    frames = []
    for i, T_wc in enumerate(poses):
        T_cw = np.linalg.inv(T_wc)
        uv = project_points(K, T_cw, X)
        d = dict(template["detections"][0] if template["detections"] else {})
        d.update(box=np.r_[uv.min(0), uv.max(0)].tolist(),
                 center=project_points(K, T_cw, centre[None])[0].tolist(),
                 rotation=matrix_to_quat(T_cw[:3, :3] @ R).tolist(), scale=s.tolist(),
                 **{"class": gt["class"], "score": 0.9, "track_id": 0, "cad_id": gt["cad_id"]})
        frames.append(dict(template, index=i, camera_to_world=T_wc.tolist(), detections=[d]))
    det["frames"] = frames


def _first_pose(det):
    return np.asarray(next(f for f in det["frames"] if f["detections"])["camera_to_world"])


@pytest.mark.parametrize("case, hook, status", [
    ("single", _keep_first_frame, "single-frame"),
    ("static", _static_camera, "static-camera"),
])
def test_frame_edits(tmp_path, case, hook, status):
    problem, gt, _ = video_problem(tmp_path, "none", n_frames=20, doc_hook=hook)
    result = solve_object(problem, config())
    assert result.status == status
    _assert_finite(result)
    # box term + scale prior still give a usable single-view estimate (b4 of the paper)
    assert np.linalg.norm(result.t - gt["t"]) < 0.05


def test_collinear_views(tmp_path):
    _, gt, det = video_problem(tmp_path, "none", n_frames=20)
    T0 = _first_pose(det)
    centre = np.asarray(gt["t"])
    poses = []
    for lam in np.linspace(0.8, 1.3, 8):         # slide along the ray through the object
        T = T0.copy()
        T[:3, 3] = centre + lam * (T0[:3, 3] - centre)
        poses.append(T)
    problem, _, _ = video_problem(tmp_path, "none", n_frames=20,
                                  doc_hook=lambda d: _render(d, gt, tmp_path, poses))
    result = solve_object(problem, config())
    assert result.status == "collinear-views"
    _assert_finite(result)


def test_object_behind_every_camera(tmp_path):
    _, gt, det = video_problem(tmp_path, "none", n_frames=20)
    poses = []
    for f in det["frames"][::3]:
        T = np.asarray(f["camera_to_world"]).copy()
        T[:3, :3] = T[:3, :3] @ np.diag([-1.0, 1.0, -1.0])   # turn round: the object is behind
        poses.append(T)
    problem, _, _ = video_problem(tmp_path, "none", n_frames=20,
                                  doc_hook=lambda d: _render(d, gt, tmp_path, poses))
    result = solve_object(problem, config())
    assert result.status == "behind-cameras"
    _assert_finite(result)


def _assert_finite(result):
    for value in (result.t, result.q, result.s, result.R, result.centre):
        assert np.all(np.isfinite(value))
    assert np.isfinite(result.cost)
    assert np.all(result.s > 0)
