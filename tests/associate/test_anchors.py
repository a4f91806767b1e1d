"""The tracker's per-frame fast paths (associate/anchors.py, the cached class, the collinear
shortcut, the plain quantile) give exactly the numbers of the plain per-track code."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.associate import anchors as anc
from vid2cad_fg.associate import motion, tracker
from vid2cad_fg.associate.motion import predict, single_view_point, track_centre
from vid2cad_fg.associate.tracker import Track, Tracker, TrackParams
from vid2cad_fg.core.config import default_config
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.simulate import generate


@pytest.fixture(scope="module")
def video():
    return parse_detections(generate(None, seed=7, n_objects=8, n_frames=40,
                                     profile="high").detections)


def _same(a: motion.Prediction | None, b: motion.Prediction | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return (a.kind == b.kind and np.array_equal(a.box, b.box)
            and np.array_equal(a.centre, b.centre))


def _reference_link(tracks, dets, camera, p):
    """link() as it was: one predict() per track, the list forms of the cost and gate."""
    preds = [predict(t.obs[-1], t.centre, camera, p.use_3d, p.min_depth) for t in tracks]
    cost, ok = tracker.link_cost(preds, dets, camera, p.min_iou, p.max_centre_dist)
    cost, ok = tracker.class_gate(cost, ok, tracks, dets, preds, p)
    rows, cols = tracker.assign(np.where(ok, cost, tracker.GATED))
    return {int(c): tracks[r] for r, c in zip(rows, cols) if ok[r, c]}


@pytest.mark.parametrize("use_3d", [True, False])
def test_predictions_and_links_equal_the_per_track_code_bit_for_bit(video, use_3d):
    p = TrackParams.from_config({**default_config(), "track": {"use_3d": use_3d}})
    step, kinds, compared = Tracker(p), set(), 0
    for frame in video.frames:
        live = step.live()
        if live:
            got = anc.predict_anchors(tracker.anchor_tracks(live, p), frame.camera,
                                      p.min_depth).as_list()
            for t, q in zip(live, got):
                want = predict(t.obs[-1], t.centre, frame.camera, p.use_3d, p.min_depth)
                assert _same(q, want)
                kinds.add(want.kind if want is not None else None)
                compared += 1
            dets = [d for d in frame.detections if d.score >= p.score_threshold]
            if dets:
                assert (tracker.link(live, dets, frame.camera, p)
                        == _reference_link(live, dets, frame.camera, p))
        step.step(frame.index, frame.camera, frame.detections)
    assert compared > 100
    assert kinds >= ({"triangulated", "ray"} if use_3d else {"2d"})


def test_an_unseen_prediction_is_none_as_before(video):
    frame, later = video.frames[0], video.frames[5]
    det = frame.detections[0]
    behind = type(later.camera)(K=later.camera.K, width=later.camera.width,
                                height=later.camera.height,
                                world_to_camera=np.diag([-1.0, 1.0, -1.0, 1.0])
                                @ frame.camera.world_to_camera)
    a = anc.anchors([(0, frame.camera, det)], [None], True, 0.1)
    got = anc.predict_anchors(a, behind, 0.1)
    assert predict((0, frame.camera, det), None, behind, True, 0.1) is None
    assert not got.seen[0] and got.as_list() == [None]


def test_single_view_points_equal_single_view_point(video):
    frame = video.frames[3]
    dets = list(frame.detections)
    dets[0] = type(dets[0])(cls="x", score=0.9, box=dets[0].box, center=dets[0].center)
    pts = anc.single_view_points([frame.camera] * len(dets), dets)   # one without a scale
    for x, d in zip(pts, dets):
        assert np.array_equal(x, single_view_point(frame.camera, d))
    mixed = [video.frames[k].camera for k in range(len(dets))]
    for x, c, d in zip(anc.single_view_points(mixed, dets), mixed, dets):
        assert np.array_equal(x, single_view_point(c, d))


def test_cached_class_and_anchor_follow_the_track(video):
    frame = video.frames[0]
    p = TrackParams()
    t = Track([], 0)
    d0 = frame.detections[0]
    t.add((0, frame.camera, d0), 0, p)
    assert t.cls == d0.cls and t.anchor(p) is None
    first = tracker.anchor_tracks([t], p)[0]
    assert t.anchor(p) is first                                # cached
    other = type(d0)(cls="zzz", score=1.0, box=d0.box + 1.0, center=d0.center + 1.0)
    t.add((1, frame.camera, other), 1, p)
    assert t.cls == "zzz"                                     # the add reset the class
    assert t.anchor(p) is None                                 # a new newest observation
    assert np.array_equal(tracker.anchor_tracks([t], p)[0].box, other.box)
    t.centre = np.array([0.0, 0.0, 3.0])                      # changed behind its back
    assert t.anchor(p) is None
    assert tracker.anchor_tracks([t], p)[0].kind == "triangulated"
    flat = TrackParams(use_3d=False)
    assert t.anchor(flat) is None                             # other parameters
    assert tracker.anchor_tracks([t], flat)[0].kind == "2d"


def test_collinear_shortcut_gives_the_refit_centres(video):
    """A track fed with its ray directions (the tracker's way) has the centres of one fed
    without (every refit runs track_centre), frame by frame, through degenerate and
    triangulated stretches."""
    p = TrackParams()
    full = tracker.track_detections(video, default_config())
    longest = max(full, key=len)
    fast, slow, states = Track([], 0), Track([], 0), set()
    for k, o in enumerate(longest):
        d = tracker.frame_directions(o[1], [o[2]])[0]
        fast.add(o, k, p, d)
        slow.add(o, k, p)
        assert (fast.centre is None) == (slow.centre is None)
        assert fast.centre is None or np.array_equal(fast.centre, slow.centre)
        states.add(fast.centre is None)
    assert states == {True, False}


def test_all_within_is_the_pairwise_cosine_test():
    """Rows come one by one; after each, both keep the smallest cosine of any two rows."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = int(rng.integers(2, 30))
        d = rng.normal(size=(n, 3)) * [0.03, 0.03, 1.0]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        spread = motion.RaySpread()
        for k, x in enumerate(d):
            spread.add(x)
            least = float(np.min(d[:k + 1] @ d[:k + 1].T))
            assert not spread.all_within(least + 1e-9)
            assert spread.all_within(least - 1e-9) == (k > 0 or least - 1e-9 < 1.0)
        table = motion.RayTable()
        table._grow(n)
        table._a["dirs"][:n], table.n = d, n
        least = float(np.min(d @ d.T))
        assert table.all_within(least - 1e-9) and not table.all_within(least + 1e-9)
        assert not table.take(slice(None)).all_within(-2.0)        # a take knows nothing


def test_track_centre_of_collinear_rays_is_none_with_or_without_the_table():
    obs = [(k, c, d) for k, (c, d) in enumerate(_rotating(6))]
    table = motion.RayTable(obs)
    assert motion.collinear(table, 5.0)
    assert track_centre(obs, 0.02, 5.0, 0.1) is None
    assert track_centre(obs, 0.02, 5.0, 0.1, table=table) is None


def _rotating(n: int):
    from tests.box_world import Obj, camera_at, observe

    obj = Obj("chair", np.array([0.4, 0.1, 3.0]))
    cams = [camera_at([0.01 * k, 0.0, 0.0], np.radians(0.2 * k)) for k in range(n)]
    return [(c, observe(c, obj)) for c in cams]


def test_quantile_is_numpys():
    rng = np.random.default_rng(0)
    for k in range(400):
        v = rng.exponential(size=int(rng.integers(1, 70)))
        if k % 3 == 0:
            v = np.round(v, 1)                                 # ties
        for q in (0.0, 0.1, 0.5, 0.75, 0.9, 1.0):
            assert motion.quantile(v, q) == float(np.quantile(v, q))
    with np.errstate(invalid="ignore"):                       # numpy's: inf - inf
        for v in ([1.0, np.inf, 2.0], [np.inf, 1.0]):
            assert np.array_equal(motion.quantile(np.array(v), 0.75), np.quantile(v, 0.75),
                                  equal_nan=True)


def test_a_frames_rows_equal_the_rows_of_single_observations(video):
    frame = video.frames[2]
    obs = [(frame.index, frame.camera, d) for d in frame.detections]
    table = motion.RayTable(obs)
    dirs = tracker.frame_directions(frame.camera, frame.detections)
    for k, o in enumerate(obs):
        one = motion.RayTable([o])
        for name, _ in motion.RayTable.FIELDS:
            assert np.array_equal(getattr(table, name)[k], getattr(one, name)[0])
        assert np.array_equal(dirs[k], one.dirs[0])
        assert one.box[0] == np.linalg.norm(o[2].box[2:] - o[2].box[:2])
