"""Letterbox / stretch resize: exact inverse, pixel placement, normalisation."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tolerances import FLOAT32, NUMERIC
from vid2cad_fg.detect.preprocess import (
    letterbox,
    letterbox_transform,
    normalize,
    prepare,
    resize,
    resize_transform,
)

SIZES = [(480, 640), (968, 1296), (640, 480), (100, 1000), (1000, 37), (64, 96), (33, 17)]
INPUT = [(64, 96), (320, 320), (480, 640)]
TRANSFORMS = [letterbox_transform, resize_transform]


@pytest.mark.parametrize("make", TRANSFORMS)
@pytest.mark.parametrize("src", SIZES)
@pytest.mark.parametrize("dst", INPUT)
def test_round_trip_is_identity(make, src, dst):
    rng = np.random.default_rng(7)
    tf = make(src, dst)
    xs, ys = (np.sort(rng.uniform(-200, 1500, size=(20, 2)), axis=1) for _ in range(2))
    boxes = np.stack([xs[:, 0], ys[:, 0], xs[:, 1], ys[:, 1]], axis=1)
    pts = rng.uniform(-200, 1500, size=(20, 2))
    np.testing.assert_allclose(tf.boxes_to_image(tf.boxes_to_input(boxes)), boxes, atol=FLOAT32)
    np.testing.assert_allclose(tf.points_to_image(tf.points_to_input(pts)), pts, atol=FLOAT32)
    np.testing.assert_allclose(tf.boxes_to_input(tf.boxes_to_image(boxes)), boxes, atol=FLOAT32)


@pytest.mark.parametrize("src", SIZES)
def test_letterbox_maps_image_onto_content(src):
    dst = (320, 416)
    tf = letterbox_transform(src, dst)
    h, w = src
    corners = tf.points_to_input(np.array([[0.0, 0.0], [w, h]]))
    x0, y0, x1, y1 = corners.ravel()
    assert 0 <= x0 and x1 <= dst[1] + 1e-9 and 0 <= y0 and y1 <= dst[0] + 1e-9
    # the image touches both sides along one axis, and is centred along the other
    assert np.isclose(x1 - x0, dst[1]) or np.isclose(y1 - y0, dst[0])
    assert abs(x0 - (dst[1] - x1)) <= 1 and abs(y0 - (dst[0] - y1)) <= 1
    assert abs(tf.sx / tf.sy - 1) < 2 / min(src)   # aspect ratio kept (to rounding)


def test_letterbox_pixels_land_where_the_transform_says():
    img = np.zeros((100, 200, 3), np.uint8)
    img[20:40, 50:90] = 255                      # a white block, pixels [50, 90) x [20, 40)
    out, tf = letterbox(img, (160, 160))
    assert out.shape == (160, 160, 3) and out.dtype == np.uint8
    x0, y0, x1, y1 = tf.boxes_to_input(np.array([50.0, 20, 90, 40]))
    ys, xs = np.nonzero(out[..., 0] > 127)
    assert abs(xs.min() - x0) <= 1 and abs(xs.max() + 1 - x1) <= 1
    assert abs(ys.min() - y0) <= 1 and abs(ys.max() + 1 - y1) <= 1
    assert (out[: int(tf.py)] == 0).all() and (out[int(tf.py) + 80:] == 0).all()


def test_letterbox_pad_value_and_stretch():
    img = np.full((50, 100, 3), 7, np.uint8)
    out, tf = letterbox(img, (100, 100), pad_value=114)
    assert tf.py == 25 and (out[:25] == 114).all() and (out[25:75] == 7).all()
    out, tf = resize(img, (100, 100))
    assert out.shape == (100, 100, 3) and (out == 7).all() and (tf.sx, tf.sy) == (1.0, 2.0)


def test_modal_clip_only_when_asked():
    tf = letterbox_transform((100, 200), (64, 64))
    boxes = tf.boxes_to_input(np.array([[-20.0, -5, 250, 60]]))
    np.testing.assert_allclose(tf.boxes_to_image(boxes), [[-20, -5, 250, 60]], atol=NUMERIC)
    np.testing.assert_allclose(tf.boxes_to_image(boxes, clip=True), [[0, 0, 200, 60]],
                               atol=NUMERIC)


def test_normalize_and_prepare():
    img = np.array([[[255, 0, 51]]], np.uint8)
    x = normalize(img, mean=(0.5, 0.5, 0.5), std=(0.5, 0.25, 1.0))
    assert x.shape == (3, 1, 1) and x.dtype == np.float32
    np.testing.assert_allclose(x.ravel(), [1.0, -2.0, -0.3], atol=FLOAT32)
    chw, _ = prepare(np.zeros((30, 40, 3), np.uint8), (64, 96), "stretch")
    assert chw.shape == (3, 64, 96) and chw.flags.c_contiguous
    with pytest.raises(ValueError, match="letterbox or stretch"):
        prepare(np.zeros((3, 4, 3), np.uint8), (8, 8), "crop")


def test_bad_sizes():
    with pytest.raises(ValueError, match="image size must be positive"):
        letterbox_transform((0, 10), (64, 64))
