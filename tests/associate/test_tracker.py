"""track_detections on a camera moving past static 3D boxes (noise-free projections)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.box_world import (
    Obj,
    camera_at,
    config,
    errors,
    labels,
    make_video,
    observe,
    project,
    sideways,
)
from tests.tolerances import NUMERIC
from vid2cad_fg.associate import motion, tracker
from vid2cad_fg.associate.anchors import Predictions
from vid2cad_fg.associate.boxes import iou_matrix, scale_about
from vid2cad_fg.associate.motion import predict, single_view_point, track_centre
from vid2cad_fg.associate.tracker import Track, TrackParams, track_detections
from vid2cad_fg.core.config import default_config
from vid2cad_fg.core.types import Camera, Detection, DetectionSet, Frame
from vid2cad_fg.merge.cluster import ClusterThresholds
from vid2cad_fg.merge.verify import VerifyGates

ALL = {"min_length": 1, "min_mean_score": 0.0}      # keep every track, for counting fragments


def three_objects() -> list[Obj]:
    """Three objects that stay in view of :func:`sideways` cameras for the first metre."""
    return [Obj("chair", np.array([-0.3, 0.3, 3.0])),
            Obj("table", np.array([0.5, -0.2, 4.0]), s=np.full(3, 1.2)),
            Obj("chair", np.array([1.0, 0.2, 2.5]))]


def crossing() -> list[Obj]:
    """A near and a far chair whose boxes coincide when the camera is at x = 1.5."""
    return [Obj("chair", np.array([1.5, 0.0, 2.0]), s=np.full(3, 0.6)),
            Obj("chair", np.array([1.5, 0.05, 6.0]), s=np.full(3, 1.8))]


def ring(n: int = 12, radius: float = 3.0) -> list[Obj]:
    """``n`` chairs 15 degrees apart on a circle around the first camera."""
    a = np.radians(15.0) * np.arange(n)
    return [Obj("chair", np.array([radius * np.sin(x), 0.3 * (k % 2 - 0.5), radius * np.cos(x)]),
                s=np.full(3, 0.7)) for k, x in enumerate(a)]


def pure(tracks, truth) -> bool:
    return all(len(set(lab)) == 1 for lab in labels(tracks, truth))


# --- the tracker ------------------------------------------------------------------------------

def test_one_track_per_object_in_frame_order():
    ds, truth = make_video(three_objects(), sideways(20, 0.05))
    tracks = track_detections(ds, config())
    assert sorted(lab[0] for lab in labels(tracks, truth)) == [0, 1, 2]
    assert pure(tracks, truth)
    assert sum(len(t) for t in tracks) == len(truth)
    for t in tracks:
        assert [f for f, _, _ in t] == sorted(f for f, _, _ in t)
        assert all(cam is ds.frames[f].camera for f, cam, _ in t)


def test_crossing_objects_stay_two_tracks():
    ds, truth = make_video(crossing(), sideways(15, 0.2))
    tracks = track_detections(ds, config())
    assert len(tracks) == 2 and pure(tracks, truth)
    assert sorted(len(t) for t in tracks) == sorted(
        sum(truth[id(d)] == j for f in ds.frames for d in f.detections) for j in (0, 1))
    # the 2D prediction (last box) swaps them where their boxes coincide
    flat = track_detections(ds, config(use_3d=False))
    assert errors(flat, truth)[1] > 0


def test_gap_of_three_frames_is_bridged():
    drop = {(i, 0) for i in (8, 9, 10)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), drop=drop)
    tracks = track_detections(ds, config(max_gap=3))
    assert len(tracks) == 3 and pure(tracks, truth)
    first = next(t for t, lab in zip(tracks, labels(tracks, truth)) if lab[0] == 0)
    assert [f for f, _, _ in first] == [i for i in range(20) if i not in (8, 9, 10)]


def test_gap_longer_than_max_gap_splits():
    """Misses in view end a track after ``max_gap`` frames, however long it may wait out of
    view (``max_unseen``)."""
    drop = {(i, 0) for i in range(8, 12)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), drop=drop)
    assert errors(track_detections(ds, config(max_gap=3, max_unseen=300)), truth) == (1, 0, 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_false_positives_do_not_corrupt_tracks(seed):
    """3 random boxes of random classes per frame: every true detection in its own track."""
    rng = np.random.default_rng(seed)
    extra = {i: [random_detection(rng) for _ in range(3)] for i in range(20)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), extra=extra)
    tracks = track_detections(ds, config())
    real = [t for t, lab in zip(tracks, labels(tracks, truth)) if -1 not in lab]
    assert len(real) == 3 and errors(real, truth) == (0, 0, 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_false_positives_are_filtered(seed):
    """1 random box per frame: no track of 3+ false positives survives (no static 3D point
    explains it). (Tracks of 2 are kept for merging; the pipeline drops those that merge with
    nothing: tests/test_pipeline.py.)"""
    rng = np.random.default_rng(seed)
    extra = {i: [random_detection(rng)] for i in range(20)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), extra=extra)
    tracks = track_detections(ds, config(min_length=3))
    assert len(tracks) == 3 and errors(tracks, truth) == (0, 0, 0)


def test_static_check_filters_false_positive_tracks(monkeypatch):
    """3 random boxes per frame link into tracks of 3+; the static-object check drops them."""
    rng = np.random.default_rng(0)
    extra = {i: [random_detection(rng) for _ in range(3)] for i in range(20)}
    ds, _ = make_video(three_objects(), sideways(20, 0.05), extra=extra)
    assert len(track_detections(ds, config(min_length=3))) == 3
    monkeypatch.setattr(tracker, "MAX_STATIC_ERROR", None)
    loose = config(min_length=3, max_gap=5, min_relative_score=0.0)    # the check alone
    assert len(track_detections(ds, loose)) == 3 + 8


def random_detection(rng: np.random.Generator) -> Detection:
    x, y = rng.uniform([0, 0], [600, 440])
    w, h = rng.uniform(20, 120, size=2)
    box = np.array([x - w / 2, y - h / 2, x + w / 2, y + h / 2])
    return Detection(cls=str(rng.choice(["chair", "table", "sofa"])),
                     score=float(rng.uniform(0.2, 0.6)), box=box, center=np.array([x, y]))


def test_object_leaving_the_view_stays_one_track():
    """The camera goes 3 m right and back: the chair at x = 0 is out of view for 11 frames,
    which its 3D estimate predicts (``max_unseen``): one track. With ``max_unseen`` 0 they
    count as misses and end its track."""
    cams = [camera_at([0.2 * min(i, 30 - i), 0.0, 0.0]) for i in range(31)]
    obj = [Obj("chair", np.array([0.0, 0.0, 3.0]))]
    ds, truth = make_video(obj, cams)
    tracks = track_detections(ds, config())
    assert len(tracks) == 1 and len(tracks[0]) == len(truth)
    tracks = track_detections(ds, config(max_unseen=0))
    assert len(tracks) == 2 and pure(tracks, truth)
    assert tracks[0][-1][0] < 15 < tracks[1][0][0]


def test_classes_at_the_same_place_are_not_mixed():
    objs = [Obj("chair", np.array([1.0, 0.0, 3.0]), s=np.full(3, 0.6)),
            Obj("table", np.array([1.0, 0.05, 3.0]), s=np.full(3, 0.8), score=0.7)]
    ds, truth = make_video(objs, sideways(20, 0.05))
    tracks = track_detections(ds, config())
    assert len(tracks) == 2 and pure(tracks, truth)
    assert {t[0][2].cls for t in tracks} == {"chair", "table"}


def confused_video(every: int = 3):
    """One chair whose every ``every``-th detection is reported as a sofa, and a table."""
    objs = [Obj("chair", np.array([0.0, 0.0, 3.0])),
            Obj("table", np.array([1.2, 0.1, 3.5]), s=np.full(3, 0.8))]
    ds, truth = make_video(objs, sideways(20, 0.05))
    for k, frame in enumerate(ds.frames):
        for det in frame.detections:
            if truth[id(det)] == 0 and k % every == 1:
                det.cls = "sofa"
    return ds, truth


def test_class_confusions_stay_on_their_object():
    ds, truth = confused_video()
    tracks = track_detections(ds, config())
    assert len(tracks) == 2 and pure(tracks, truth)
    chair = next(t for t in tracks if truth[id(t[0][2])] == 0)
    assert len(chair) == 20 and {d.cls for _, _, d in chair} == {"chair", "sofa"}


def test_strict_class_gate_splits_confusions_off():
    ds, truth = confused_video()
    tracks = track_detections(ds, config(class_switch=False, **ALL))
    assert pure(tracks, truth)
    chair = [t for t in tracks if truth[id(t[0][2])] == 0]
    assert max(len(t) for t in chair) == 13           # the 7 sofa detections are elsewhere
    assert all(len({d.cls for _, _, d in t}) == 1 for t in tracks)


def test_class_switch_needs_overlap():
    """A sofa detection next to (not on) a chair track's prediction is not linked to it."""
    cam = camera_at([0.0, 0.0, 0.0])
    track = Track([], 0)
    p = TrackParams(use_3d=False)
    box = np.array([100.0, 100.0, 200.0, 200.0])
    track.add((0, cam, Detection(cls="chair", score=0.9, box=box, center=box.reshape(2, 2)
                                 .mean(0))), 0, p)
    near = Detection(cls="sofa", score=0.9, box=box + 80.0, center=box.reshape(2, 2).mean(0) + 80)
    on = Detection(cls="sofa", score=0.9, box=box + 10.0, center=box.reshape(2, 2).mean(0) + 10)
    assert tracker.link([track], [near], cam, p) == {}             # IoU 0.03, centres close
    assert tracker.link([track], [on], cam, p) == {0: track}
    assert tracker.link([track], [on], cam, TrackParams(use_3d=False, class_switch=False)) == {}


@pytest.mark.parametrize("yaw_deg, step", [(6.0, 0.05), (10.0, 0.05), (10.0, 0.0)])
def test_3d_prediction_beats_2d_on_a_fast_pan(yaw_deg, step, monkeypatch):
    """A row of chairs 15 deg apart, the camera turning ``yaw_deg`` and moving ``step`` m per
    frame. Metric: (fragments, ID switches, missed detections) with every track kept. The
    last box (2D) slides from chair to chair; the reprojected 3D centre keeps one track per
    chair. Without the single-view ray prediction, a track links like 2D until its rays have
    5 degrees of parallax (never, for a pure pan) and the static-object check drops it."""
    ds, truth = make_video(ring(), sideways(int(160 / yaw_deg), step, np.radians(yaw_deg)))
    flat = errors(track_detections(ds, config(use_3d=False, **ALL)), truth)
    deep = errors(track_detections(ds, config(use_3d=True, **ALL)), truth)
    assert deep == (0, 0, 0)
    assert min(flat[:2]) >= 10 and flat[2] == 0
    monkeypatch.setattr(motion, "RAY_PREDICTION", False)
    tri_only = errors(track_detections(ds, config(use_3d=True, **ALL)), truth)
    assert tri_only[2] > 0


@pytest.mark.parametrize("noise", [2.0, 8.0, 12.0, 16.0])
def test_noisy_detections(noise):
    """Box and centre noise (px, 640 x 480 images) neither splits nor drops real tracks."""
    rng = np.random.default_rng(1)
    extra = {i: [random_detection(rng)] for i in range(20)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), extra=extra, noise=noise)
    tracks = track_detections(ds, config(min_length=3))
    assert errors(tracks, truth) == (0, 0, 0) and len(tracks) == 3


def test_noisy_low_parallax_triangulation_is_not_trusted(monkeypatch):
    """Noisy rays of a few degrees parallax can meet near the cameras; such a centre
    reprojects badly and is not used for prediction, else the track breaks."""
    rng = np.random.default_rng(1)
    extra = {i: [random_detection(rng)] for i in range(20)}
    ds, truth = make_video(three_objects(), sideways(20, 0.05), extra=extra, noise=16.0)
    assert errors(track_detections(ds, config()), truth) == (0, 0, 0)
    monkeypatch.setattr(motion, "MAX_CENTRE_ERROR", np.inf)
    assert errors(track_detections(ds, config()), truth) != (0, 0, 0)


def test_track_inconsistent_with_a_static_point_is_dropped(monkeypatch):
    """A box that moves with the camera (a reflection, a screen) is no static object."""
    box, c = np.array([280.0, 200.0, 360.0, 280.0]), np.array([320.0, 240.0])
    shift = np.array([20.0, 0.0])
    ds = DetectionSet(frames=[Frame(index=i, camera=cam, detections=[
        Detection(cls="chair", score=0.9, box=box + np.tile(i * shift, 2), center=c + i * shift)])
        for i, cam in enumerate(sideways(10, 0.1))])
    assert track_detections(ds, config()) == []
    assert len(track_detections(ds, config(use_3d=False))) == 1
    monkeypatch.setattr(tracker, "MAX_STATIC_ERROR", None)
    assert len(track_detections(ds, config())) == 1


def test_score_threshold_and_mean_score():
    objs = three_objects()
    objs[0].score, objs[1].score = 0.1, 0.25
    ds, truth = make_video(objs, sideways(20, 0.05))
    tracks = track_detections(ds, config(score_threshold=0.2, min_mean_score=0.3))
    assert [lab[0] for lab in labels(tracks, truth)] == [2]
    tracks = track_detections(ds, config(score_threshold=0.2, min_mean_score=0.2))
    assert sorted(lab[0] for lab in labels(tracks, truth)) == [1, 2]


def test_min_length():
    ds, _ = make_video(three_objects(), sideways(6, 0.05), drop={(i, 0) for i in range(2)})
    assert len(track_detections(ds, config(min_length=4))) == 3
    assert len(track_detections(ds, config(min_length=5))) == 2
    # a video shorter than min_length keeps its full-length tracks
    assert len(track_detections(ds, config(min_length=50))) == 2
    ds.frames = ds.frames[:1]
    assert len(track_detections(ds, config(min_length=3))) == 2


def test_track_ids_are_ignored_and_result_is_deterministic():
    ds, truth = make_video(crossing(), sideways(15, 0.2))
    ref = labels(track_detections(ds, config()), truth)
    for k, det in enumerate(d for f in ds.frames for d in f.detections):
        det.track_id = k % 2
    assert labels(track_detections(ds, config()), truth) == ref
    assert labels(track_detections(ds, config()), truth) == ref


def test_gap_counts_frames_not_index_values():
    ds, _ = make_video(three_objects(), sideways(12, 0.05))
    for k, frame in enumerate(ds.frames):
        frame.index = 100 * k
    tracks = track_detections(ds, config(max_gap=0))
    assert len(tracks) == 3 and [f for f, _, _ in tracks[0]] == [100 * k for k in range(12)]


def test_empty_inputs():
    assert track_detections(DetectionSet(frames=[]), config()) == []
    cams = sideways(3, 0.1)
    ds = DetectionSet(frames=[Frame(index=i, camera=c) for i, c in enumerate(cams)])
    assert track_detections(ds, config()) == []


def test_partial_config_uses_defaults():
    ds, _ = make_video(three_objects(), sideways(10, 0.05))
    assert len(track_detections(ds, {"track": {"min_length": 2}})) == 3
    assert TrackParams.from_config({}) == TrackParams()


# --- motion model -----------------------------------------------------------------------------

def test_triangulated_prediction_is_exact_on_noise_free_data():
    obj = Obj("chair", np.array([0.4, 0.1, 3.0]))
    cams = sideways(4, 0.1, np.radians(3.0))
    obs = [(i, c, observe(c, obj)) for i, c in enumerate(cams[:3])]
    X = track_centre(obs, 0.02, 2.0, 0.1)
    assert np.allclose(X, obj.t, atol=NUMERIC)
    pred = predict(obs[-1], X, cams[3], True, 0.1)
    truth = observe(cams[3], obj)
    assert pred.kind == "triangulated"
    assert np.allclose(pred.centre, truth.center, atol=1e-6)
    assert np.abs(pred.box - truth.box).max() < 2.0     # weak perspective for the box


def noisy_track(n: int = 90, seed: int = 0) -> list:
    """``n`` observations of one chair by :func:`sideways` cameras, centres ~2 px off."""
    rng = np.random.default_rng(seed)
    obj = Obj("chair", np.array([0.4, 0.1, 3.0]))
    obs = []
    for i, c in enumerate(sideways(n, 0.02)):
        d = observe(c, obj)
        d.center = d.center + rng.normal(scale=2.0, size=2)
        obs.append((i, c, d))
    return obs


def test_ray_table_rows_are_the_rays_and_scales_of_each_observation():
    obs = noisy_track(20)
    table = motion.RayTable(obs[:5])
    table.extend(obs[5:])                                # grown past its first capacity
    assert len(table) == 20
    for k, (_, cam, det) in enumerate(obs):
        o, d = motion.centre_rays(cam.K[None], cam.world_to_camera[None], det.center[None])
        assert np.array_equal(table.origins[k], o[0]) and np.array_equal(table.dirs[k], d[0])
        assert np.array_equal(table.T_cw[k], cam.world_to_camera)
        assert table.box[k] == np.linalg.norm(det.box[2:] - det.box[:2])
    part = table.take(slice(3, 8))
    assert len(part) == 5 and np.array_equal(part.centres, table.centres[3:8])
    assert np.array_equal(table.take(np.array([0, 7])).dirs, table.dirs[[0, 7]])


def test_track_centre_and_static_error_are_the_same_from_a_kept_table():
    obs = noisy_track()
    table = motion.RayTable(obs)
    X = track_centre(obs, 0.02, 2.0, 0.1)
    assert X is not None and np.array_equal(X, track_centre(obs, 0.02, 2.0, 0.1,
                                                            table=table))
    part = obs[10:40]
    assert (motion.static_error(part, 0.02, 0.1)
            == motion.static_error(part, 0.02, 0.1, table.take(slice(10, 40))))
    assert motion.reprojection_error(obs, X) == motion._reprojection_error(table, X)


def test_a_track_keeps_its_table_in_step_with_its_observations():
    obs, p = noisy_track(30), TrackParams()
    track = Track([], 0)
    for k, o in enumerate(obs):
        track.add(o, k, p)
    assert len(track.rays) == 24                       # synced at the last refit (8 | 24)
    assert np.array_equal(track.centre, track_centre(obs[:24], p.min_baseline,
                                                     p.min_parallax_deg, p.min_depth,
                                                     motion.MAX_CENTRE_ERROR))
    assert len(track.table()) == 30
    track.obs = obs[:10]                                 # changed behind its back: rebuilt
    assert np.array_equal(track.table().centres, motion.RayTable(obs[:10]).centres)


def test_track_centre_needs_parallax():
    obj = Obj("chair", np.array([0.4, 0.1, 3.0]))
    cams = [camera_at([0.0, 0.0, 0.0], np.radians(a)) for a in (0.0, 5.0)]   # rotation only
    obs = [(i, c, observe(c, obj)) for i, c in enumerate(cams)]
    assert track_centre(obs, 0.02, 2.0, 0.1) is None
    assert track_centre(obs[:1], 0.02, 2.0, 0.1) is None


def test_ray_prediction_is_exact_for_a_rotating_camera():
    obj = Obj("chair", np.array([0.4, 0.1, 3.0]))
    cams = [camera_at([0.0, 0.0, 0.0], np.radians(a)) for a in (0.0, 12.0)]
    pred = predict((0, cams[0], observe(cams[0], obj)), None, cams[1], True, 0.1)
    assert pred.kind == "ray"
    assert np.allclose(pred.centre, observe(cams[1], obj).center, atol=1e-6)


def test_single_view_depth_from_box_size():
    obj = Obj("chair", np.array([0.0, 0.0, 3.0]))
    cam = camera_at([0.0, 0.0, 0.0])
    X = single_view_point(cam, observe(cam, obj))
    assert abs(X[2] - 3.0) < 0.3 and np.allclose(X[:2], 0.0, atol=NUMERIC)


def test_prediction_behind_the_camera_is_not_visible():
    obj = Obj("chair", np.array([0.0, 0.0, 3.0]))
    cam0 = camera_at([0.0, 0.0, 0.0])
    behind = camera_at([0.0, 0.0, 0.0], np.pi)
    det = observe(cam0, obj)
    assert predict((0, cam0, det), obj.t, behind, True, 0.1) is None
    assert predict((0, cam0, det), None, behind, True, 0.1) is None
    assert predict((0, cam0, det), obj.t, behind, False, 0.1).kind == "2d"


def test_majority_class_is_score_weighted():
    cam = camera_at([0.0, 0.0, 0.0])
    box, c = np.array([0.0, 0.0, 10.0, 10.0]), np.array([5.0, 5.0])
    t = Track([], 0)
    p = TrackParams(use_3d=False)
    for cls, score in [("chair", 0.4), ("sofa", 0.9), ("chair", 0.4)]:
        t.add((0, cam, Detection(cls=cls, score=score, box=box, center=c)), 0, p)
    assert t.cls == "sofa"
    t.add((0, cam, Detection(cls="chair", score=0.2, box=box, center=c)), 0, p)
    assert t.cls == "chair"


# --- boxes ------------------------------------------------------------------------------------

def test_iou_matrix():
    a = np.array([[0, 0, 10, 10], [0, 0, 0, 0]], float)
    b = np.array([[5, 0, 15, 10], [0, 0, 10, 10], [20, 20, 30, 30]], float)
    assert np.allclose(iou_matrix(a, b), [[1 / 3, 1, 0], [0, 0, 0]])
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 3)


def test_scale_about():
    box = np.array([0.0, 0.0, 4.0, 2.0])
    out = scale_about(box, np.array([2.0, 1.0]), 0.5, np.array([10.0, 10.0]))
    assert np.allclose(out, [9.0, 9.5, 11.0, 10.5])


def test_project_helper_matches_observe():
    obj = Obj("chair", np.array([0.3, 0.0, 2.0]))
    cam = camera_at([0.1, 0.0, 0.0], 0.1)
    (c,), (z,) = project(cam, obj.t[None])
    assert np.allclose(observe(cam, obj).center, c) and z > 0


def test_one_source_of_defaults():
    """TrackParams' defaults are configs/default.yaml's: an empty config tracks as the CLI."""
    cfg = default_config()
    assert TrackParams() == TrackParams.from_config(cfg) == TrackParams.from_config({})
    assert TrackParams().max_gap == cfg["track"]["max_gap"]
    assert TrackParams().min_length == cfg["track"]["min_length"]
    m = cfg["merge"]
    assert ClusterThresholds() == ClusterThresholds(m["t"], m["r_deg"], m["s"])
    assert VerifyGates() == VerifyGates(m["verify_radius"], m["verify_max_drop"])
    ds, _ = make_video(three_objects(), sideways(12, 0.05),
                       drop={(i, 0) for i in range(3, 9)})          # a 6-frame gap
    ids = [[id(d) for _, _, d in t] for t in track_detections(ds, {})]
    assert ids == [[id(d) for _, _, d in t] for t in track_detections(ds, cfg)]
    assert len(ids) == 3                                  # max_gap 8 bridges the gap


# --- issue 20: a gated, sparse assignment for crowded frames ---------------------------------

def _total(cost: np.ndarray, links: list) -> float:
    """Cost of a partial assignment: its links plus 1 per unlinked row and column."""
    return sum(cost[r, c] for r, c in links) + sum(cost.shape) - 2 * len(links)


def test_sparse_assignment_reaches_the_dense_optimum():
    rng = np.random.default_rng(0)
    for _ in range(30):
        T, D = rng.integers(1, 12, size=2)
        cost = rng.uniform(0, 2, (T, D))
        ok = rng.random((T, D)) < 0.4
        dense = tracker.assign(np.where(ok, cost, tracker.GATED))
        dense_links = [(r, c) for r, c in zip(*dense) if ok[r, c]]
        rows, cols = np.nonzero(ok)
        sparse = list(zip(*tracker.assign_sparse(T, D, rows, cols, cost[rows, cols])))

        assert _total(cost, sparse) == pytest.approx(_total(cost, dense_links), abs=NUMERIC)


def _crowd(n: int, seed: int = 0) -> DetectionSet:
    from vid2cad_fg.core.types import Camera

    rng = np.random.default_rng(seed)
    K = np.array([[1000.0, 0, 648], [0, 1000, 484], [0, 0, 1]])
    frames = []
    for f in range(3):
        T = np.eye(4)
        T[0, 3] = 0.01 * f
        xy = rng.uniform(0, 1200, (n, 2)) * [1, 0.75]
        wh = rng.uniform(10, 80, (n, 2))
        dets = [Detection(cls=str(rng.choice(["chair", "table"])), score=0.9,
                          box=np.r_[p, p + s], center=p + s / 2) for p, s in zip(xy, wh)]
        frames.append(Frame(index=f, camera=Camera(K=K, width=1296, height=968,
                                                   world_to_camera=T), detections=dets))
    return DetectionSet(frames=frames)


@pytest.mark.parametrize("profile", ["mask2cad", "high"])
def test_sparse_and_dense_links_agree_on_videos(tmp_path, monkeypatch, profile):
    from vid2cad_fg.io import parse_detections
    from vid2cad_fg.kit.synth.simulate import synth_video

    det, _ = synth_video(tmp_path, seed=4, n_objects=10, n_frames=20, profile=profile)
    video = parse_detections(det, base_dir=tmp_path)
    dense = track_detections(video, config())
    monkeypatch.setattr(tracker, "DENSE_MAX", 0)
    sparse = track_detections(video, config())
    assert [[(o[0], id(o[2])) for o in t] for t in sparse] == \
        [[(o[0], id(o[2])) for o in t] for t in dense]


def test_a_crowded_frame_never_builds_the_dense_matrix(monkeypatch):
    ds = _crowd(520)                       # 520 tracks + 520 detections > DENSE_MAX
    monkeypatch.setattr(tracker, "assign", lambda c: pytest.fail(f"dense {c.shape}"))
    tracks = track_detections(ds, config())
    linked = sum(len(t) for t in tracks if len(t) > 1)
    assert tracks and linked > 0


# --- issue 20: an object that leaves the view and comes back is one track -----------------

def look_away(yaw: float, n: int = 44, away=(12, 32)) -> list[Camera]:
    """``n`` cameras moving along +x (5 cm a frame, then 1 cm from the first frame of
    ``away`` on), turned by ``yaw`` radians (the objects out of view) in the frames ``away``
    and looking ahead otherwise."""
    def x(i: int) -> float:
        return 0.05 * min(i, away[0]) + 0.01 * max(i - away[0], 0)
    return [camera_at([x(i), 0.0, 0.0], yaw if away[0] <= i < away[1] else 0.0)
            for i in range(n)]


@pytest.mark.parametrize("yaw", [np.pi, 1.2])           # behind the camera; off to the side
def test_object_out_of_view_longer_than_max_gap_stays_one_track(yaw):
    ds, truth = make_video(three_objects(), look_away(yaw))
    assert all(not f.detections for f in ds.frames[12:32])          # 20 frames out of view
    tracks = track_detections(ds, config(**ALL))
    assert len(tracks) == 3 and pure(tracks, truth)
    assert sorted(map(len, tracks)) == sorted(
        sum(truth[id(d)] == j for f in ds.frames for d in f.detections) for j in range(3))
    # the aging counts those frames as misses without it: each object becomes two tracks
    assert errors(track_detections(ds, config(**ALL, max_unseen=0)), truth)[0] == 3


def test_out_of_view_frames_are_bounded_by_max_unseen():
    ds, truth = make_video(three_objects(), look_away(np.pi))
    short = track_detections(ds, config(**ALL, max_gap=3, max_unseen=10))   # 20 > 3 + 10
    assert errors(short, truth)[0] == 3 and pure(short, truth)
    assert len(track_detections(ds, config(**ALL, max_gap=3, max_unseen=17))) == 3


def test_only_a_located_track_waits_out_of_view():
    """A track whose rays spread but meet in no static point (two objects' detections) has
    no 3D estimate to say it left the view: its frames out of view count as misses."""
    p = TrackParams()
    a, b = three_objects()[0], three_objects()[2]
    one, mixed = Track([], 0), Track([], 0)
    for i, cam in enumerate(sideways(12, 0.05)):
        one.add((i, cam, observe(cam, a)), i, p)
        mixed.add((i, cam, observe(cam, a if i % 2 else b)), i, p)
    assert one.centre is not None and one.located
    assert mixed.centre is None and not mixed.located
    first = Track([], 0)
    first.add((0, camera_at([0.0, 0.0, 0.0]), observe(camera_at([0.0, 0.0, 0.0]), a)), 0, p)
    assert first.centre is None and first.located        # one view: its ray point stands


def test_a_weak_track_does_not_wait_out_of_view():
    """A track below ``min_mean_score`` (most often a false positive) is no evidence of an
    object that left the view: its frames out of view count as misses, so it cannot wait for
    a real object's re-entry and take its detections (seed 1 of `medium` split a table so)."""
    p = TrackParams()
    a = three_objects()[0]
    cams = sideways(2, 0.05)
    weak, strong = Track([], 0), Track([], 0)
    weak.add((0, cams[0], replace(observe(cams[0], a), score=0.24)), 0, p)
    strong.add((0, cams[0], replace(observe(cams[0], a), score=0.9)), 0, p)
    assert weak.located and strong.located
    away = Predictions(box=np.zeros((2, 4)), centre=np.full((2, 2), -50.0),
                       seen=np.ones(2, dtype=bool), kinds=["ray", "ray"])
    tracker.age_unseen([weak, strong], {}, away, cams[1], p.min_mean_score)
    assert (weak.away, strong.away) == (0, 1)
    tracker.age_unseen([weak, strong], {}, away, cams[1])       # no floor: both wait
    assert (weak.away, strong.away) == (1, 2)


def test_weak_detections_leave_a_well_detected_track():
    """Two detections of object 0 score 0.3 against the track's 0.9 (a false positive linked
    into it would): with ``min_relative_score`` 0.5 they leave the track, recorded as
    ``weak-in-track``; a track that is weak throughout (object 1, 0.35) keeps every
    detection, and with the rule off nothing changes."""
    objs = three_objects()
    objs[1].score = 0.35
    ds, truth = make_video(objs, sideways(20, 0.05))
    for frame in (5, 12):
        (det,) = [d for d in ds.frames[frame].detections if truth[id(d)] == 0]
        det.score = 0.3
    dropped: list[dict] = []
    tracks = track_detections(ds, config(min_relative_score=0.5), dropped)
    sizes = {lab[0]: len(lab) for lab in labels(tracks, truth)}
    assert sizes == {0: 18, 1: 20, 2: 20}
    assert all(d.score > 0.3 for t in tracks for _, _, d in t if truth[id(d)] == 0)
    (rec,) = [r for r in dropped if r["reason"] == "weak-in-track"]
    assert (rec["stage"], rec["n_detections"], rec["frames"]) == ("track", 2, [5, 12])
    off = track_detections(ds, config(min_relative_score=0.0))
    assert sorted(len(t) for t in off) == [20, 20, 20]


def test_without_weak_keeps_short_and_uniform_tracks():
    p = TrackParams(min_relative_score=0.5)
    obs = [(i, None, Detection(cls="chair", score=s, box=np.zeros(4), center=np.zeros(2)))
           for i, s in enumerate([0.9, 0.3])]
    kept = lambda o, q=p: [id(x) for x in tracker.without_weak(o, q)]
    assert kept(obs[1:]) == [id(obs[1])]                          # one detection: kept
    assert kept(obs) == [id(o) for o in obs]                      # median 0.6: 0.3 is half
    assert kept(obs + obs[:1]) == [id(obs[0])] * 2                # median 0.9: 0.3 leaves
    off = TrackParams(min_relative_score=0.0)
    assert kept(obs + obs[:1], off) == [id(o) for o in obs + obs[:1]]
