"""core/geometry.py: the one closed-form rigid inverse, and the camera pose conversions on it."""

from __future__ import annotations

import numpy as np

from tests.tolerances import ROUNDING
from vid2cad_fg.core.geometry import rigid_inverse, rot_y
from vid2cad_fg.core.types import Camera


def test_rigid_inverse_inverts_and_is_the_cameras():
    T = np.eye(4)
    T[:3, :3] = rot_y(0.7) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    T[:3, 3] = [0.4, -1.2, 2.5]
    inv = rigid_inverse(T)
    assert np.allclose(inv @ T, np.eye(4), atol=ROUNDING)
    assert np.array_equal(inv[3], [0.0, 0.0, 0.0, 1.0])
    cam = Camera(np.eye(3), 640, 480, T)
    assert np.array_equal(cam.camera_to_world, inv)
    assert np.array_equal(cam.center, inv[:3, 3])
    assert np.allclose(cam.center, -np.linalg.inv(T[:3, :3]) @ T[:3, 3])
