"""The coarse z-buffer: coverage, depth order, occlusion and truncation fractions."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from tests.tolerances import NUMERIC
from vid2cad_fg.kit.synth.camera import INTRINSICS, look_at
from vid2cad_fg.kit.synth.visibility import Canvas, frame_visibility, rasterize

CAM = INTRINSICS["vga"]


def _square(x0, y0, x1, y1, z) -> tuple[np.ndarray, np.ndarray]:
    xy = np.array([[[x0, y0], [x1, y0], [x1, y1]], [[x0, y0], [x1, y1], [x0, y1]]], float)
    return xy, np.full((2, 3), float(z))


def test_rasterize_covers_cell_centres_inside():
    xy, z = _square(10, 5, 20, 15, 2.0)
    cells, depth, tri = rasterize(xy, z, 40, 30)
    assert len(np.unique(cells)) == 100                  # 10 x 10 cell centres
    assert np.allclose(depth, 2.0) and set(tri) <= {0, 1}
    assert set(np.unique(cells) % 40) == set(range(10, 20))


def test_rasterize_interpolates_inverse_depth():
    xy = np.array([[[0, 0], [64, 0], [0, 64]]], float)
    z = np.array([[1.0, 3.0, 1.0]])
    cells, depth, _ = rasterize(xy, z, 64, 64)
    x = cells % 64 + 0.5
    expected = 1.0 / ((1 - x / 64) * 1.0 + (x / 64) / 3.0)   # 1/z is affine in the image
    assert np.allclose(depth, expected, rtol=NUMERIC)


def _box_mesh(centre, size):
    m = trimesh.creation.box(extents=size)
    return np.asarray(m.vertices) + centre, np.asarray(m.faces), True


def _frame(meshes, boxes=None):
    T_wc = look_at(np.array([0.0, -4.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    return frame_visibility(meshes, CAM.K, np.linalg.inv(T_wc), CAM.width, CAM.height, boxes)


def test_unoccluded_object_in_view_is_fully_visible():
    vis = _frame([_box_mesh([0, 0, 1], [0.5, 0.5, 0.5])])
    assert vis.visible[0] == pytest.approx(1.0) and vis.in_image[0] == pytest.approx(1.0)
    assert vis.occlusion[0] == pytest.approx(0.0)


def test_an_object_behind_another_is_occluded():
    far = _box_mesh([0.0, 2.0, 1.0], [0.6, 0.6, 0.6])
    near_full = _box_mesh([0.0, -1.0, 1.0], [0.8, 0.1, 0.8])
    near_half = _box_mesh([-0.4, -1.0, 1.0], [0.8, 0.1, 0.8])   # hides the left half
    full = _frame([far, near_full])
    half = _frame([far, near_half])
    assert full.visible[0] < 0.02 and full.visible[1] == pytest.approx(1.0)
    assert 0.3 < half.visible[0] < 0.7 and 0.3 < half.occlusion[0] < 0.7
    mb = half.modal[0]
    assert mb[0] > CAM.width / 2 - 20                     # only the right part is visible


def test_truncation_at_the_image_border():
    # 4 m away the vga image spans +-2.2 m horizontally; a box centred on the border
    vis = _frame([_box_mesh([2.215, 0.0, 1.0], [0.6, 0.02, 0.6])])
    assert 0.35 < vis.in_image[0] < 0.65 and vis.truncation[0] == pytest.approx(
        1 - vis.in_image[0])
    assert vis.modal[0][2] <= CAM.width + Canvas.for_image(CAM.width, CAM.height).cell + 1e-9


def test_box_share_discounts_what_overflows_the_canvas():
    canvas = Canvas.for_image(640, 480)
    boxes = np.array([[0, 0, 640, 480], [-3200, 0, 640, 480], [np.nan] * 4])
    share = canvas.box_share(boxes)
    assert share[0] == pytest.approx(1.0)
    assert share[1] == pytest.approx((640 + 320) / 3840)
    assert share[2] == 0.0


def test_objects_behind_the_camera_are_invisible():
    vis = _frame([_box_mesh([0.0, -6.0, 1.0], [0.5, 0.5, 0.5])])
    assert vis.visible[0] == 0.0 and np.isnan(vis.modal[0]).all()
