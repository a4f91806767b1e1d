"""Split, never drop: a track that jumps to a same-class neighbour is split where it stops
being one object, and both objects come out of the pipeline right."""

from __future__ import annotations

import numpy as np

import vid2cad_fg
from tests.box_world import Obj, config, errors, labels, make_video, sideways
from vid2cad_fg.associate import split, tracker
from vid2cad_fg.associate.motion import static_error
from vid2cad_fg.associate.tracker import track_detections

N = 24            # frames; the left sofa is detected in the first half, the right in the second


def neighbours():
    """Two sofas side by side 0.5 m apart: the left one is seen (then hidden), then only the
    right one, whose box appears where the tracker predicts the left one."""
    objs = [Obj("sofa", np.array([0.0, 0.2, 4.0]), s=np.full(3, 0.5)),
            Obj("sofa", np.array([0.5, 0.2, 4.0]), s=np.full(3, 0.5))]
    drop = {(i, 0) for i in range(N // 2, N)} | {(i, 1) for i in range(N // 2)}
    return make_video(objs, sideways(N, 0.04), drop=drop)


def test_the_tracker_switches_and_the_whole_track_fails_the_static_check(monkeypatch):
    ds, truth = neighbours()
    limit = tracker.MAX_STATIC_ERROR
    monkeypatch.setattr(tracker, "MAX_STATIC_ERROR", None)
    (track,) = track_detections(ds, config())
    assert labels([track], truth) == [[0] * (N // 2) + [1] * (N // 2)]     # one switch
    assert static_error(track, 0.02, 0.1) > limit


def test_switched_track_is_split_at_the_switch():
    ds, truth = neighbours()
    tracks = track_detections(ds, config())
    assert errors(tracks, truth) == (0, 0, 0)                # two clean tracks, none lost
    assert sorted(lab[0] for lab in labels(tracks, truth)) == [0, 1]


def test_both_objects_come_out_right():
    ds, _ = neighbours()
    objs = vid2cad_fg.solve(ds, {"solver": {"workers": 1}}).objects
    truth = [np.array([0.0, 0.2, 4.0]), np.array([0.5, 0.2, 4.0])]
    found = sorted(objs, key=lambda o: o["box_centre"][0])
    assert len(found) == 2
    for o, t in zip(found, truth):
        assert np.linalg.norm(np.subtract(o["box_centre"], t)) < 0.02
        assert np.allclose(o["s"], 0.5, rtol=0.02)


def test_a_short_intruder_run_is_recorded_as_not_static():
    """8 frames of the left sofa, then 3 (< MIN_PART) of the right one continuing its track:
    the track is split, and the detections that fit no part (the intruders and the one left
    detection that the last part needs to reach MIN_PART) become one not-static record."""
    n_left, n_right = 8, 3
    assert n_right < split.MIN_PART
    n = n_left + n_right
    objs = [Obj("sofa", np.array([0.0, 0.2, 4.0]), s=np.full(3, 0.5)),
            Obj("sofa", np.array([0.5, 0.2, 4.0]), s=np.full(3, 0.5))]
    drop = {(i, 0) for i in range(n_left, n)} | {(i, 1) for i in range(n_left)}
    ds, truth = make_video(objs, sideways(n, 0.04), drop=drop)
    dropped: list[dict] = []
    tracks = track_detections(ds, config(), dropped)
    assert labels(tracks, truth) == [[0] * (n - split.MIN_PART)]       # left sofa, clean
    assert dropped == [{"stage": "track", "reason": "not-static", "class": "sofa",
                        "n_detections": split.MIN_PART,
                        "frames": list(range(n - split.MIN_PART, n)), "mean_score": 0.9}]
    assert sum(map(len, tracks)) + dropped[0]["n_detections"] == n     # nothing lost unsaid
    assert dropped[0] in vid2cad_fg.solve(ds, {"solver": {"workers": 1}}).dropped


def _mixed(part) -> float:
    """Toy static error: the share of a part's detections not of its majority label."""
    labels_ = [x for x, _, _ in part]
    return 1.0 - max(labels_.count(x) for x in set(labels_)) / len(labels_)


def test_split_track_cuts_at_the_switch_and_drops_what_fits_no_part():
    a, b, c = [(0, None, None)] * 9, [(1, None, None)] * 6, [(2, None, None)] * 2
    assert split.split_track(a + b, _mixed, 0.05) == [a, b]
    assert split.split_track(a, _mixed, 0.05) == [a]                  # consistent: whole
    assert split.split_track(a + b + c, _mixed, 0.3) == [a, b + c]    # within the error
    assert split.split_track(b[:3] + c + b[:3], _mixed, 0.05) == []   # too short to split
    # like the static error's 3/4 quantile, a tolerance for a few wrong links keeps a long
    # track with a 2-detection intruder whole
    assert split.split_track(a + c + a, _mixed, 0.25) == [a + c + a]


def test_cut_positions_are_bounded():
    assert split.cut_positions(2 * split.MIN_PART - 1) == []
    assert split.cut_positions(2 * split.MIN_PART) == [split.MIN_PART]
    cuts = split.cut_positions(1000)
    assert len(cuts) <= split.MAX_CUTS and cuts[0] == split.MIN_PART
    assert cuts[-1] == 1000 - split.MIN_PART
