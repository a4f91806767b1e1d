"""The layout prior: the room's wall directions from object yaws, and the scene-prior pass on
a synthetic video where one object's per-frame rotations share a yaw bias."""

from __future__ import annotations

import numpy as np
import pytest

from tests.box_world import Obj, make_video, sideways
from tests.tolerances import NUMERIC, ROUNDING
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import quat_to_matrix, rot_y, rotation_angle
from vid2cad_fg.graph.priors.walls import (
    estimate_layout,
    horizontal_basis,
    nearest_direction,
    offset,
    yaws,
)
from vid2cad_fg.pipeline import solve

FLIP = np.diag([1.0, -1.0, -1.0])  # CAD +y (up) -> world -y (up): the test world is y-down
ROOM = np.radians(25.0)            # how the room is turned about up
BIAS = np.radians(12.0)            # object 0's per-frame yaw error, shared by all its frames


def test_basis_and_yaws_of_upright_objects():
    up = np.array([0.0, -1.0, 0.0])
    basis = horizontal_basis(up)
    np.testing.assert_allclose(basis @ basis.T, np.eye(2), atol=ROUNDING)
    np.testing.assert_allclose(basis @ up, 0.0, atol=ROUNDING)
    Rs = np.stack([FLIP @ rot_y(a) for a in (0.1, 0.7, 2.0)])
    theta, horizontal = yaws(Rs, basis)
    np.testing.assert_allclose(horizontal, 1.0)
    # turning about up by a turns the yaw by a (one sign for all)
    d = np.diff(theta)
    np.testing.assert_allclose(np.abs(d), [0.6, 1.3], atol=ROUNDING)
    assert np.sign(d[0]) == np.sign(d[1])


def test_room_yaw_from_noisy_objects_along_four_walls():
    rng = np.random.default_rng(0)
    theta = ROOM + rng.integers(0, 4, 12) * np.pi / 2 + rng.normal(0, np.radians(3), 12)
    room = estimate_layout(theta, np.ones(12), 0.5)
    assert abs(np.degrees(room - ROOM)) < 2.0
    assert abs(np.degrees(offset(ROOM + np.pi + 0.05, room))) == pytest.approx(
        np.degrees(0.05) + np.degrees(ROOM - room), abs=NUMERIC)
    basis = horizontal_basis(np.array([0.0, 0.0, 1.0]))
    d = nearest_direction(ROOM + np.pi / 2 + 0.1, room, basis)
    assert np.degrees(np.arccos(d @ (np.cos(ROOM + np.pi / 2) * basis[0]
                                     + np.sin(ROOM + np.pi / 2) * basis[1]))) < 2.0


def test_room_yaw_needs_agreement():
    theta = np.radians([0.0, 22.5, 45.0, 67.5])             # 4 x theta spread evenly
    assert estimate_layout(theta, np.ones(4), 0.2) is None
    assert estimate_layout(theta[:0], np.ones(0), 0.2) is None
    assert estimate_layout(theta[:1], np.ones(1), 0.2) == pytest.approx(0.0)


def room_scene(listed: int = 4):
    """``listed`` tables along the walls of a room turned by ROOM, and a chair turned freely;
    table 0's predicted rotations are all turned by BIAS about its up axis."""
    objs = [Obj("table", np.array([-1.2 + 0.8 * k, 0.5, 3.5 + 0.4 * (k % 2)]),
                R=FLIP @ rot_y(ROOM + k * np.pi / 2)) for k in range(listed)]
    objs.append(Obj("chair", np.array([0.4, 0.5, 2.6]), R=FLIP @ rot_y(ROOM + 0.7)))
    ds, truth = make_video(objs, sideways(12, 0.08, yaw_step=0.01, x0=-0.4))
    for frame in ds.frames:
        for det in frame.detections:
            det.track_id = truth[id(det)]
            if det.track_id == 0:
                det.rotation = det.rotation @ rot_y(BIAS)
    return ds, objs


def rotation_errors(result, objs) -> tuple[np.ndarray, list[bool]]:
    by_track = {o["track_ids"][0]: o for o in result.objects}
    err = np.array([np.degrees(rotation_angle(quat_to_matrix(by_track[k]["q"]), o.R))
                    for k, o in enumerate(objs)])
    return err, [by_track[k]["wall_aligned"] for k in range(len(objs))]


FORCED = {"max_cost_increase": 1e9}   # the prior always kept (tests of its mechanics;
                                               # tests/graph/priors/test_scene_pass.py: its acceptance)


def given(**manhattan) -> dict:
    return merge(default_config(), {"association": {"mode": "given"},
                                    "floor": {"enabled": False},
                                    "manhattan": {**FORCED, **manhattan}})


def test_shared_yaw_bias_is_the_objects_own_evidence_by_default():
    """Every frame of table 0 agrees on the biased yaw: that is indistinguishable from a table
    turned by 12 degrees, so by default its data reject the prior and it keeps its yaw."""
    ds, objs = room_scene()
    cfg = merge(default_config(), {"association": {"mode": "given"},
                                   "floor": {"enabled": False}})
    without, _ = rotation_errors(solve(ds, given(enabled=False)), objs)
    default, flags = rotation_errors(solve(ds, cfg), objs)
    assert not flags[0]
    np.testing.assert_allclose(default, without, atol=1e-6)


def test_layout_prior_undoes_a_shared_yaw_bias():
    ds, objs = room_scene()
    without, flags = rotation_errors(solve(ds, given(enabled=False)), objs)
    assert without[0] > 6.0 and not any(flags)        # the bias stays without the prior
    with_prior, flags = rotation_errors(solve(ds, given()), objs)
    assert flags == [True] * 4 + [False]               # chairs turn freely: no prior
    # held along its wall; the room's estimate (a mean over the four) carries a quarter of
    # the bias, and so do the walls the other three are held to
    assert with_prior[0] < 0.35 * without[0]
    assert np.all(with_prior[1:4] < 0.3 * without[0])
    assert with_prior[4] < 1e-3                        # the chair is left alone


def test_layout_prior_is_off_for_too_few_objects_or_no_agreement():
    ds, objs = room_scene(listed=2)
    err, flags = rotation_errors(solve(ds, given()), objs)
    assert err[0] > 6.0 and not any(flags)            # two tables: no wall estimate
    ds, objs = room_scene()
    err, flags = rotation_errors(solve(ds, given(min_coherence=0.999)), objs)
    assert err[0] > 6.0 and not any(flags)            # the biased table disagrees too much
    err, flags = rotation_errors(solve(ds, given(tolerance_deg=5.0)), objs)
    assert err[0] > 6.0 and flags[0] is False and all(flags[1:4])   # too far off: left alone


def test_priors_before_merging_let_disagreeing_fragments_merge():
    """Table 0 is seen in frames 0-5 and 18-23 only (two tracks), and the network turns it
    by +25 degrees in the first and -25 in the second: 50 degrees apart, beyond the merge
    gate of 40. Held to their wall first, the two fragments agree and merge."""
    objs = [Obj("table", np.array([-0.9 + 0.6 * k, 0.5, 3.5 + 0.4 * (k % 2)]),
                R=FLIP @ rot_y(ROOM + k * np.pi / 2)) for k in range(4)]
    drop = {(i, 0) for i in range(6, 18)}
    ds, truth = make_video(objs, sideways(24, 0.03, x0=-0.35), drop=drop)
    for frame in ds.frames:
        for det in frame.detections:
            if truth[id(det)] == 0:
                det.rotation = det.rotation @ rot_y(np.radians(25 if frame.index < 6 else -25))
    # merge.verify would join them too (from their boxes): off, to test the priors alone
    cfg = merge(default_config(), {"floor": {"enabled": False}, "merge": {"verify": False},
                                   "manhattan": FORCED})
    split = solve(ds, merge(cfg, {"merge": {"priors_first": False}}))
    joined = solve(ds, cfg)
    assert len(split.objects) == 5 and len(joined.objects) == 4
    first = next(o for o in joined.objects if 10 not in o["frames"])   # table 0
    assert first["n_frames"] == 12 and first["wall_aligned"]            # both fragments
    assert np.degrees(rotation_angle(quat_to_matrix(first["q"]), objs[0].R)) < 5.0
