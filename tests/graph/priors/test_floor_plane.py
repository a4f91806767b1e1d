"""The support prior: up and floor estimates, and the floor pass of the pipeline on a synthetic
video where a short camera baseline leaves an object's depth to its (biased) scale."""

from __future__ import annotations

import numpy as np
import pytest

from tests.box_world import Obj, make_video, sideways
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.graph.priors.floor_plane import bottom_height, estimate_up, weighted_median
from vid2cad_fg.pipeline import solve

FLOOR_Y = 1.4                      # the test world is y-down: the floor is 1.4 m below the camera
FLIP = np.diag([1.0, -1.0, -1.0])  # CAD +y (up) -> world -y (up)
HALF = 0.5 / np.sqrt(3.0)          # half extent of the unit-diagonal cube


def tilt(R: np.ndarray, deg: float, axis: int = 0) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ R
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ R


def test_estimate_up_from_object_axes_with_an_outlier():
    rng = np.random.default_rng(0)
    Rs = [tilt(tilt(FLIP @ rot_y(rng.uniform(0, 6.3)), rng.normal(0, 2)), rng.normal(0, 2), 2)
          for _ in range(6)]
    Rs.append(tilt(FLIP, 90.0))                          # an object on its side
    up = estimate_up(np.stack(Rs), np.ones(7), 20.0)
    assert np.degrees(np.arccos(up @ [0.0, -1.0, 0.0])) < 2.0


def test_estimate_up_needs_a_majority():
    Rs = np.stack([FLIP, FLIP, tilt(FLIP, 90.0), tilt(FLIP, 90.0, 2)])
    assert estimate_up(Rs, np.ones(4), 20.0) is None
    assert estimate_up(Rs[:0], np.ones(0), 20.0) is None


def test_bottom_height_and_weighted_median():
    verts = np.array([[0.0, -0.2, 0.0], [0.0, 0.3, 0.0]])
    up = np.array([0.0, 0.0, 1.0])
    R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])    # CAD +y -> world +z
    assert bottom_height(R, np.array([0.0, 0.0, 1.0]), np.full(3, 2.0), verts, up) == \
        pytest.approx(0.6)
    assert weighted_median(np.array([3.0, 1.0, 2.0]), np.array([1.0, 1.0, 1.0])) == 2.0
    assert weighted_median(np.array([3.0, 1.0, 2.0]), np.array([5.0, 1.0, 1.0])) == 3.0


def floor_scene(bias: float, n_chairs: int = 4):
    """Chairs standing on the floor, seen over a 4.5 cm baseline; chair 0's predicted scale is
    ``bias`` times its true scale. Returns (DetectionSet with track ids, objects)."""
    s = np.full(3, 0.8)
    xs = np.linspace(-0.9, 0.9, n_chairs)
    objs = [Obj("chair", np.array([x, FLOOR_Y - HALF * s[1], 3.0 + 0.3 * k]), s=s.copy(),
                R=FLIP @ rot_y(0.4 * k)) for k, x in enumerate(xs)]
    ds, truth = make_video(objs, sideways(10, 0.005, x0=-0.02))
    for frame in ds.frames:
        for det in frame.detections:
            det.track_id = truth[id(det)]
            if det.track_id == 0:
                det.scale = det.scale * bias
    return ds, objs


def centre_errors(result, objs) -> np.ndarray:
    by_track = {o["track_ids"][0]: o for o in result.objects}
    return np.array([np.linalg.norm(np.subtract(by_track[k]["box_centre"], o.t))
                     for k, o in enumerate(objs)])


FORCED = {"max_cost_increase": 1e9}   # the prior always kept (tests of its mechanics;
                                               # tests/graph/priors/test_scene_pass.py: its acceptance)


def given(**floor) -> dict:
    return merge(default_config(), {"association": {"mode": "given"},
                                    "floor": {**FORCED, **floor}})


def test_floor_prior_recovers_the_depth_a_biased_scale_gets_wrong():
    ds, objs = floor_scene(bias=1.15)
    without = centre_errors(solve(ds, given(enabled=False)), objs)
    with_floor = centre_errors(solve(ds, given()), objs)
    assert without[0] > 0.3                        # depth follows the 15 % scale bias
    assert with_floor[0] < 0.05                    # the base held to the floor fixes it
    assert np.all(with_floor[1:] < 0.02) and np.all(without[1:] < 0.02)


def test_agreeing_frames_reject_the_floor_by_default():
    """Chair 0's frames agree on its (biased) scale, and with it on a depth that puts its
    base 0.2 m below the floor: by default that evidence wins, the others keep the floor."""
    ds, objs = floor_scene(bias=1.15)
    cfg = merge(default_config(), {"association": {"mode": "given"}})
    result = solve(ds, cfg)
    np.testing.assert_allclose(centre_errors(result, objs),
                               centre_errors(solve(ds, given(enabled=False)), objs), atol=1e-6)
    by_track = {o["track_ids"][0]: o for o in result.objects}
    assert [by_track[k]["on_floor"] for k in range(4)] == [False, True, True, True]


def test_floor_prior_is_off_for_too_few_objects_or_far_from_the_floor():
    ds, objs = floor_scene(bias=1.15, n_chairs=2)
    e = centre_errors(solve(ds, given()), objs)
    assert e[0] > 0.3                              # two chairs: no floor estimate
    ds, objs = floor_scene(bias=1.15)
    e = centre_errors(solve(ds, given(tolerance=0.1)), objs)
    assert e[0] > 0.3                              # its base is 0.2 m off: left alone
