"""The tracker's per-frame step (track/tracker.py ``Tracker``), which the online mapper uses:
it depends only on the frames so far, and stepping a whole video is the batch tracker."""

from __future__ import annotations

from vid2cad_fg.associate.tracker import Tracker, TrackParams, track_detections
from vid2cad_fg.core.config import default_config
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.simulate import generate


def _video():
    return parse_detections(generate(None, seed=4, n_objects=6, n_frames=30,
                                     profile="medium").detections)


def _step(detections, n):
    tracker = Tracker(TrackParams.from_config(default_config()))
    for frame in detections.frames[:n]:
        tracker.step(frame.index, frame.camera, frame.detections)
    return tracker


def test_a_prefix_of_the_video_gives_prefixes_of_the_tracks():
    detections = _video()
    half, full = _step(detections, 15), _step(detections, 30)
    assert len(half.tracks) >= 3
    for early, late in zip(half.tracks, full.tracks):
        assert [id(o[2]) for o in early.obs] == [id(o[2]) for o in late.obs[:len(early.obs)]]


def test_stepping_every_frame_equals_the_batch_tracker():
    detections = _video()
    batch = track_detections(detections, default_config())
    stepped = _step(detections, len(detections.frames)).finished()
    assert [[id(o[2]) for o in t] for t in stepped] == [[id(o[2]) for o in t] for t in batch]


def test_step_returns_the_tracks_it_extended_and_live_forgets_old_tracks():
    detections = _video()
    tracker = _step(detections, 1)
    first = list(tracker.tracks)
    frame = detections.frames[1]
    touched = tracker.step(frame.index, frame.camera, frame.detections)
    assert touched and all(len(t.obs) >= 1 for t in touched)
    assert any(t in first for t in touched)           # continued, not restarted
    gap = tracker.params.max_gap
    assert tracker.live(tracker.frames + gap + 1) == []
    assert set(map(id, tracker.live())) >= set(map(id, touched))
