"""Camera poses as variables in the online mapper (online/cameras.py, ``cameras.refine``)."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.kit.synth.drift import drift_poses, pose_errors
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.online import OnlineMapper

from .helpers import assert_close_objects, header, video

GIVEN = {"solver": {"workers": 1}, "association": {"mode": "given"}}
REFINE = {**GIVEN, "cameras": {"refine": True}}


def _fed(folder, doc, config):
    mapper = OnlineMapper(header(doc), config, base_dir=folder)
    for frame in doc["frames"]:
        mapper.add_frame(frame)
    return mapper


def _poses(doc: dict) -> np.ndarray:
    return np.stack([np.asarray(c["camera_to_world"]) for c in doc["cameras"]])


def _object_error(doc: dict, scene: dict) -> float:
    """Mean distance (m) of the objects' CAD origins from the truth (given association)."""
    truth = {o["id"]: np.asarray(o["t"]) for o in scene["objects"]}
    return float(np.mean([np.linalg.norm(np.asarray(o["t"]) - truth[o["track_ids"][0]])
                          for o in doc["objects"]]))


@pytest.fixture(scope="module")
def drifted(tmp_path_factory):
    """A low-noise video whose given poses drift (as tests/graph/test_scene.py's)."""
    folder = tmp_path_factory.mktemp("drifted")
    v = generate(folder, seed=1, n_objects=4, n_frames=20, profile="low")
    return folder, v, drift_poses(v.detections, seed=1)


def test_online_refinement_reduces_the_camera_error(drifted):
    folder, v, doc = drifted
    plain, refined = _fed(folder, doc, GIVEN), _fed(folder, doc, REFINE)
    given = np.stack([np.asarray(f["camera_to_world"]) for f in doc["frames"]])
    t0, r0 = pose_errors(given, v.poses)
    online = refined.result()
    assert "cameras" not in plain.result()
    assert [c["frame"] for c in online["cameras"]] == [f["index"] for f in doc["frames"]]
    _, r1 = pose_errors(_poses(online), v.poses)
    assert r1.mean() < 0.9 * r0.mean()
    final = refined.finish()
    t2, r2 = pose_errors(_poses(final), v.poses)
    assert t2.mean() < 0.85 * t0.mean() and r2.mean() < 0.9 * r0.mean()
    assert _object_error(final, v.scene) < 0.9 * _object_error(plain.finish(), v.scene)


def test_halfway_the_cameras_so_far_are_refined(drifted):
    folder, _, doc = drifted
    mapper = OnlineMapper(header(doc), REFINE, base_dir=folder)
    for frame in doc["frames"][:10]:
        mapper.add_frame(frame)
    half = mapper.result()
    assert [c["frame"] for c in half["cameras"]] == [f["index"] for f in doc["frames"][:10]]
    assert half["objects"] and all(o["status"] == "online" for o in half["objects"])


def test_exact_poses_change_nothing(tmp_path):
    """Noise-free detections and exact poses: the online cameras stay at the given poses and
    the objects (online and finished) are the plain mapper's."""
    doc = video(tmp_path, seed=2, n_objects=3, n_frames=12)
    plain, refined = _fed(tmp_path, doc, GIVEN), _fed(tmp_path, doc, REFINE)
    given = np.stack([np.asarray(f["camera_to_world"]) for f in doc["frames"]])
    a, b = plain.result(), refined.result()
    np.testing.assert_allclose(_poses(b), given, atol=1e-5)
    assert_close_objects(a["objects"], b["objects"], 1e-4, 1e-4)
    a, b = plain.finish(), refined.finish()
    np.testing.assert_allclose(_poses(b), given, atol=1e-5)
    assert_close_objects(a["objects"], b["objects"], 1e-4, 1e-4)
    assert [o["status"] for o in a["objects"]] == [o["status"] for o in b["objects"]]


def test_a_refining_mapper_without_frames_has_no_cameras(tmp_path):
    doc = video(tmp_path, seed=2, n_objects=2, n_frames=4)
    mapper = OnlineMapper(header(doc), REFINE, base_dir=tmp_path)
    assert mapper.result()["objects"] == [] and mapper.result().get("cameras", []) == []
    assert mapper.finish()["objects"] == [] and mapper.finish().get("cameras", []) == []


def test_a_rebuilt_estimator_keeps_the_refined_cameras(drifted):
    """A rebuild (the recovery from a failed update) re-enters the cameras at their refined
    estimates, not at the given poses."""
    folder, _, doc = drifted
    mapper = OnlineMapper(header(doc), {**REFINE, "online": {"linearize_every": 1}},
                          base_dir=folder)
    for frame in doc["frames"][:12]:
        mapper.add_frame(frame)
    before = _poses(mapper.result())
    given = np.stack([np.asarray(f["camera_to_world"]) for f in doc["frames"][:12]])
    mapper._rebuild()
    after = _poses(mapper.result())
    moved, refined_by = np.abs(after - before).max(), np.abs(given - before).max()
    assert moved < 0.25 * refined_by, (moved, refined_by)


def test_objects_leave_with_their_history_while_the_cameras_are_refined(tmp_path, monkeypatch):
    """One-detection windows (every older detection in the history factor, on its camera
    keys), rare re-linearisation and no box term: objects leave the estimator with pending
    detections and a history, and take their last step with the cameras held (the
    history's cameras are pinned, not left free); the objects still come out nearer the
    truth than with the drifted cameras as given."""
    from vid2cad_fg.online import mapper as online_mapper

    v = generate(tmp_path, seed=2, n_objects=8, n_frames=40, profile="low")
    doc = drift_poses(v.detections, seed=2)
    settled = []
    step = online_mapper.OnlineMapper._settled

    def spy(self, obj):
        settled.append(obj.pending > 0 and obj.history is not None)
        return step(self, obj)

    monkeypatch.setattr(online_mapper.OnlineMapper, "_settled", spy)
    hostile = {"online": {"window": 1, "linearize_every": 16}, "track": {"max_gap": 1},
               "solver": {"workers": 1, "use_box_term": False}}
    mapper = _fed(tmp_path, doc, {**REFINE, **hostile})
    assert any(settled)
    plain = _fed(tmp_path, doc, {**GIVEN, **hostile})      # the same, cameras as given
    assert _object_error(mapper.result(), v.scene) < _object_error(plain.result(), v.scene)
    assert _object_error(mapper.finish(), v.scene) < _object_error(plain.finish(), v.scene)


def test_covariances_with_refined_cameras_are_finite_and_positive(drifted):
    folder, _, doc = drifted
    mapper = OnlineMapper(header(doc), {**REFINE, "solver": {"workers": 1, "covariance": True}},
                          base_dir=folder)
    for frame in doc["frames"][:10]:
        mapper.add_frame(frame)
    objects = mapper.result()["objects"]
    assert objects
    for o in objects:
        C = np.asarray(o["covariance"])
        assert np.isfinite(C).all() and np.linalg.eigvalsh((C + C.T) / 2).min() > 0
