"""Handheld trajectories: inside the room, eye height, pitch, smooth; intrinsics presets."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.core.errors import Vid2CadError
from vid2cad_fg.core.geometry import rotation_angle
from vid2cad_fg.kit.synth.camera import (
    INTRINSICS,
    handheld_trajectory,
    intrinsics,
    sample_frames,
    smooth_noise,
)
from vid2cad_fg.kit.synth.room import place_objects


@pytest.fixture(scope="module")
def walks(library):
    out = []
    for seed, n in [(0, 1), (1, 3), (2, 8), (3, 12), (4, 6)]:
        room, objects = place_objects(np.random.default_rng(seed), library, n)
        out.append((room, objects, handheld_trajectory(np.random.default_rng(seed), room,
                                                       objects, 40)))
    return out


def test_cameras_stay_inside_the_room(walks):
    for room, _, traj in walks:
        assert room.contains(traj.poses[:, :2, 3], 0.19).all()


def test_cameras_stay_out_of_the_furniture(walks):
    for _, objects, traj in walks:
        for o in objects:
            assert not o.footprint().contains(traj.poses[:, :2, 3], 0.0).any()


def test_eye_height_and_pitch(walks):
    for room, _, traj in walks:
        height = traj.poses[:, 2, 3] - room.floor
        assert height.min() >= 1.2 - 1e-9 and height.max() <= 1.7 + 1e-9
        forward = traj.poses[:, :3, 2]
        pitch = np.degrees(np.arcsin(-forward[:, 2]))
        assert pitch.min() >= 10 - 1e-6 and pitch.max() <= 35 + 1e-6


def test_poses_are_rigid_and_opencv(walks):
    for _, _, traj in walks:
        R = traj.poses[:, :3, :3]
        assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=NUMERIC)
        assert np.allclose(np.linalg.det(R), 1.0)
        assert np.all(R[:, 2, 1] < -0.8)          # image +y (down) points down in the world
        assert np.all(np.abs(R[:, 2, 0]) < 0.2)   # image +x stays near horizontal (roll)


def test_motion_is_smooth_handheld(walks):
    for _, _, traj in walks:
        P = traj.poses
        step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
        turn = [np.degrees(rotation_angle(a, b)) for a, b in zip(P[:-1, :3, :3], P[1:, :3, :3])]
        assert step.max() / traj.dt < 2.0                 # under 2 m/s
        assert max(turn) / traj.dt < 180.0                # under 180 deg/s
        assert len(P) * traj.dt > 10.0                    # a long video, sampled later


def test_single_object_is_seen_from_a_walk_around_it(walks):
    _room, (obj,), traj = walks[0]
    frames = traj.poses[sample_frames(len(traj.poses), 20)]
    rel = frames[:, :2, 3] - obj.centre_world()[:2]
    azimuth = np.degrees(np.unwrap(np.arctan2(rel[:, 1], rel[:, 0])))
    assert np.ptp(azimuth) > 30.0                           # parallax for triangulation
    assert np.all(np.linalg.norm(rel, axis=1) > 0.8)


def test_sample_frames_spreads_distinct_indices():
    idx = sample_frames(1000, 40)
    assert len(idx) == 40 and idx[0] == 0 and idx[-1] == 999 and np.all(np.diff(idx) > 0)
    assert len(sample_frames(50, 50)) == 50


def test_trajectory_is_dense_enough_for_many_frames(library):
    room, objects = place_objects(np.random.default_rng(0), library, 2)
    traj = handheld_trajectory(np.random.default_rng(0), room, objects, 5000)
    assert len(sample_frames(len(traj.poses), 5000)) == 5000


def test_intrinsics_presets():
    sc, vga = INTRINSICS["scannet"], INTRINSICS["vga"]
    assert (sc.width, sc.height) == (1296, 968) and abs(sc.K[0, 0] - 1170) < 5
    assert (vga.width, vga.height) == (640, 480) and abs(vga.K[0, 0] - 577) < 2
    half = intrinsics("scannet", width=648)
    assert half.height == 484 and np.isclose(half.K[0, 0], sc.K[0, 0] / 2)
    with pytest.raises(Vid2CadError, match="unknown intrinsics"):
        intrinsics("kinect")


def test_smooth_noise_has_the_requested_spread():
    x = smooth_noise(np.random.default_rng(0), 20000, 0.5, 10.0)[:, 0]
    assert 0.4 < x.std() < 0.6
    assert np.corrcoef(x[:-1], x[1:])[0, 1] > 0.9
