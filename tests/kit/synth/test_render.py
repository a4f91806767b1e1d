"""The CPU renderer: objects stay inside their projected boxes, the room is the background,
the output is deterministic, and a VGA frame of a 10-object room draws every object in view
(its speed is a benchmark: tools/bench_render.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.core.geometry import project_points
from vid2cad_fg.kit.synth.render import augment, default_style, render, render_frames
from vid2cad_fg.kit.synth.simulate import generate


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("render"), seed=11, n_objects=6, n_frames=4,
                    profile="clean", intrinsics="vga", width=320, height=240)


def _amodal(video, i: int, k: int) -> np.ndarray | None:
    T_cw = np.linalg.inv(video.poses[k])
    X = video.objects[i].world_vertices()
    if (X @ T_cw[2, :3] + T_cw[2, 3]).min() < 0.05:
        return None
    uv = project_points(video.camera.K, T_cw, X)
    return np.concatenate([uv.min(0), uv.max(0)])


def test_object_pixels_lie_inside_their_amodal_box(video):
    cam, style = video.camera, default_style(video.room, video.objects)
    checked = 0
    for k in range(len(video.poses)):
        empty = render((video.room, []), cam.K, video.poses[k], cam.width, cam.height,
                       style=style)
        for i in range(len(video.objects)):
            box = _amodal(video, i, k)
            if box is None:
                continue
            one = render((video.room, [video.objects[i]]), cam.K, video.poses[k], cam.width,
                         cam.height, style=_single(style, i))
            ys, xs = np.nonzero(np.any(one != empty, axis=-1))
            if len(xs) == 0:
                continue
            checked += 1
            assert xs.min() >= np.floor(box[0]) - 1 and xs.max() + 1 <= np.ceil(box[2]) + 1
            assert ys.min() >= np.floor(box[1]) - 1 and ys.max() + 1 <= np.ceil(box[3]) + 1
    assert checked >= 3


def _single(style, i):
    from dataclasses import replace

    return replace(style, objects=style.objects[i:i + 1])


def test_background_is_the_room(video):
    cam = video.camera
    style = default_style(video.room, video.objects)
    empty = render((video.room, []), cam.K, video.poses[0], cam.width, cam.height, style=style)
    assert empty.shape == (cam.height, cam.width, 3) and empty.dtype == np.uint8
    assert empty.min() > 0                                 # every pixel hits a room surface
    # a camera looking down sees the floor at the bottom rows: a floor tone, not a wall's
    bottom = empty[-5:].reshape(-1, 3).astype(float).mean(0) / 255
    floor_like = np.min([np.abs(bottom / f - bottom.mean() / f.mean()).sum()
                         for f in style.floor])
    wall_like = np.min([np.abs(bottom / w - bottom.mean() / w.mean()).sum()
                        for w in style.walls])
    assert floor_like < wall_like
    full = render(video, cam.K, video.poses[0], cam.width, cam.height)
    assert np.any(full != empty)                           # the objects are drawn on top


def test_render_is_deterministic(video):
    a = render_frames(video, frames=[1])[0]
    b = render_frames(video, frames=[1])[0]
    np.testing.assert_array_equal(a, b)
    rng1, rng2 = np.random.default_rng(3), np.random.default_rng(3)
    np.testing.assert_array_equal(augment(a, rng1), augment(a, rng2))
    assert augment(a, np.random.default_rng(4)).shape == a.shape


def test_vga_frame_of_ten_objects_draws_each_object_in_view(tmp_path):
    v = generate(tmp_path, seed=3, n_objects=10, n_frames=2, profile="clean",
                 intrinsics="vga")
    style = default_style(v.room, v.objects)
    image = render(v, v.camera.K, v.poses[1], 640, 480, style=style)
    empty = render((v.room, []), v.camera.K, v.poses[1], 640, 480, style=style)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    changed = np.any(image != empty, axis=-1)
    inside = 0
    for i in range(len(v.objects)):
        box = _amodal(v, i, 1)
        if box is None or box[0] < 0 or box[1] < 0 or box[2] > 640 or box[3] > 480:
            continue
        x0, y0, x1, y1 = np.round(box).astype(int)
        inside += 1
        assert changed[y0:y1, x0:x1].any(), f"object {i} not drawn"
    assert inside >= 1
    assert not changed[~_union_mask(v, 1, (480, 640))].any()   # nothing outside the boxes


def _union_mask(video, k: int, shape) -> np.ndarray:
    mask = np.zeros(shape, dtype=bool)
    for i in range(len(video.objects)):
        box = _amodal(video, i, k)
        if box is None:
            continue
        x0, y0 = np.maximum(np.floor(box[:2]).astype(int) - 1, 0)
        x1, y1 = np.ceil(box[2:]).astype(int) + 2
        mask[y0:y1, x0:x1] = True
    return mask


def test_camera_inside_an_object_does_not_break(video):
    o = video.objects[0]
    T = np.eye(4)
    T[:3, 3] = o.centre_world()
    T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])      # look along +y
    image = render(video, video.camera.K, T, 64, 48)
    assert image.shape == (48, 64, 3)
