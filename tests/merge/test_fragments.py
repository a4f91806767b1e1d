"""Fragment merging in vid2cad_fg.solve: an object that leaves the view and comes back."""

from __future__ import annotations

import numpy as np
import pytest

import vid2cad_fg
from tests.box_world import Obj, camera_at, config, make_video
from vid2cad_fg.associate import associate
from vid2cad_fg.associate.tracker import track_detections
from vid2cad_fg.core.geometry import quat_to_matrix, rot_y, rotation_angle
from vid2cad_fg.graph.solve import solve_object
from vid2cad_fg.merge.cluster import ClusterThresholds, Estimate
from vid2cad_fg.merge.fragments import merge_fragments
from vid2cad_fg.pipeline import build_problems, object_json, problem_for

FRAGMENTS = {"max_unseen": 0}     # the chair's out-of-view frames count as misses: two tracks
AUTO = {"association": {"mode": "auto"}, "track": FRAGMENTS}


@pytest.fixture(scope="module")
def video():
    """The camera goes 3 m right and back: the chair is out of view for 11 frames, the table
    never leaves it."""
    cams = [camera_at([0.2 * min(i, 30 - i), 0.0, 0.0]) for i in range(31)]
    objs = [Obj("chair", np.array([0.0, 0.2, 3.0]), s=np.array([0.5, 0.7, 0.6]), R=rot_y(0.5)),
            Obj("table", np.array([1.5, -0.3, 5.0]), s=np.array([1.4, 0.8, 1.0]),
                R=rot_y(-0.3), score=0.8)]
    ds, truth = make_video(objs, cams)
    return ds, truth, objs


def n_detections(truth: dict, j: int) -> int:
    return sum(v == j for v in truth.values())


def test_tracker_splits_the_chair(video):
    ds, truth, _ = video
    chair = [t for t in track_detections(ds, config(**FRAGMENTS)) if t[0][2].cls == "chair"]
    assert len(chair) == 2
    assert sum(len(t) for t in chair) == n_detections(truth, 0)
    whole = [t for t in track_detections(ds, config()) if t[0][2].cls == "chair"]
    assert len(whole) == 1 and len(whole[0]) == n_detections(truth, 0)   # the default


def test_merging_rejoins_the_fragments(video):
    ds, truth, objs = video
    out = vid2cad_fg.solve(ds, AUTO).objects
    assert sorted(o["class"] for o in out) == ["chair", "table"]
    for j, obj in enumerate(objs):
        (res,) = [o for o in out if o["class"] == obj.cls]
        assert res["n_frames"] == n_detections(truth, j)
        assert np.linalg.norm(np.subtract(res["t"], obj.t)) < 0.05
        assert np.degrees(rotation_angle(quat_to_matrix(res["q"]), obj.R)) < 3.0
        assert np.allclose(res["s"], obj.s, rtol=0.05)


def test_without_merging_the_fragments_stay_apart(video):
    ds, truth, _ = video
    out = vid2cad_fg.solve(ds, {**AUTO, "merge": {"enabled": False}}).objects
    chairs = [o for o in out if o["class"] == "chair"]
    assert len(out) == 3 and len(chairs) == 2
    assert sum(o["n_frames"] for o in chairs) == n_detections(truth, 0)
    assert not set(chairs[0]["frames"]) & set(chairs[1]["frames"])


def test_merge_steps_compare_results_as_alignments_json_would(video):
    """The clustering reads solved problems and results directly; its estimate of each is,
    to the bit, the one it read from the object dicts of alignments.json before."""
    ds, _, _ = video
    cfg = config(**FRAGMENTS)
    problems = build_problems(ds, cfg, associate(ds, cfg))
    results = [solve_object(p, cfg) for p in problems]
    for i, (p, r) in enumerate(zip(problems, results)):
        a, b = Estimate.of(p, r), Estimate.from_json(object_json(i, p, r, cfg))
        assert (a.cls, a.symmetry, a.score) == (b.cls, b.symmetry, b.score)
        assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in "tqs")
    build = lambda obs: problem_for(ds, cfg, obs)
    merged, _ = merge_fragments(problems, results, build, lambda p: solve_object(p, cfg),
                                ClusterThresholds.from_config(cfg))
    assert len(problems) == 3 and sorted(p.cls for p in merged) == ["chair", "table"]
