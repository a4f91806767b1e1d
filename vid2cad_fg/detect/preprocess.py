"""Image -> model input: letterbox or stretch resize, normalisation, and the exact inverse.

Pixel coordinates follow docs/formats.md: origin at the top-left *corner* of the top-left pixel,
+x right, +y down. In these continuous coordinates ``cv2.resize`` from ``w`` to ``w'`` pixels
is exactly ``x' = x * w' / w`` (its sampling grid is pixel centres, ``(x + 0.5) w / w' - 0.5``),
so a resize + pad is the affine map ``x_in = sx * x + px``, ``y_in = sy * y + py`` and its
inverse is exact up to floating point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Transform", "letterbox", "letterbox_transform", "normalize", "prepare", "resize",
           "resize_transform"]


@dataclass(frozen=True)
class Transform:
    """Original image pixels -> model input pixels: ``x_in = sx x + px``, ``y_in = sy y + py``.

    Attributes:
        sx, sy: per-axis scale (resized size / original size).
        px, py: left and top padding in input pixels (0 for a stretch resize).
        src_hw: (h, w) of the original image.
        dst_hw: (H, W) of the model input.
    """

    sx: float
    sy: float
    px: float
    py: float
    src_hw: tuple[int, int]
    dst_hw: tuple[int, int]

    def points_to_input(self, pts: np.ndarray) -> np.ndarray:
        """(..., 2) image pixels -> (..., 2) input pixels."""
        pts = np.asarray(pts, dtype=float)
        return pts * (self.sx, self.sy) + (self.px, self.py)

    def points_to_image(self, pts: np.ndarray) -> np.ndarray:
        """(..., 2) input pixels -> (..., 2) original image pixels (exact inverse)."""
        pts = np.asarray(pts, dtype=float)
        return (pts - (self.px, self.py)) / (self.sx, self.sy)

    def boxes_to_input(self, boxes: np.ndarray) -> np.ndarray:
        """(..., 4) xyxy image pixels -> (..., 4) xyxy input pixels."""
        boxes = np.asarray(boxes, dtype=float)
        return self.points_to_input(boxes.reshape(*boxes.shape[:-1], 2, 2)).reshape(boxes.shape)

    def boxes_to_image(self, boxes: np.ndarray, clip: bool = False) -> np.ndarray:
        """(..., 4) xyxy input pixels -> (..., 4) xyxy original image pixels.

        ``clip=True`` (modal boxes) clips to the image ``[0, w] x [0, h]``; amodal boxes are
        left as they are and may reach outside the image.
        """
        boxes = np.asarray(boxes, dtype=float)
        out = self.points_to_image(boxes.reshape(*boxes.shape[:-1], 2, 2)).reshape(boxes.shape)
        if clip:
            h, w = self.src_hw
            out = np.clip(out, 0.0, np.array([w, h, w, h], dtype=float))
        return out


def letterbox_transform(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> Transform:
    """Keep the aspect ratio, fit inside ``dst_hw``, centre (padding floored to whole pixels).

    The resized size is ``round(w s), round(h s)`` with ``s = min(H / h, W / w)``; the
    per-axis scales are the exact ratios of the rounded sizes.
    """
    (h, w), (H, W) = _hw(src_hw), _hw(dst_hw)
    s = min(H / h, W / w)
    nw, nh = min(W, max(1, round(w * s))), min(H, max(1, round(h * s)))
    return Transform(sx=nw / w, sy=nh / h, px=float((W - nw) // 2), py=float((H - nh) // 2),
                     src_hw=(h, w), dst_hw=(H, W))


def resize_transform(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> Transform:
    """Stretch to ``dst_hw`` exactly (aspect ratio not kept, no padding)."""
    (h, w), (H, W) = _hw(src_hw), _hw(dst_hw)
    return Transform(sx=W / w, sy=H / h, px=0.0, py=0.0, src_hw=(h, w), dst_hw=(H, W))


def letterbox(image: np.ndarray, dst_hw: tuple[int, int],
              pad_value: float = 0.0) -> tuple[np.ndarray, Transform]:
    """Letterbox an (h, w, 3) image into (H, W, 3) of the same dtype; see letterbox_transform."""
    tf = letterbox_transform(image.shape[:2], dst_hw)
    nh, nw = round(tf.sy * tf.src_hw[0]), round(tf.sx * tf.src_hw[1])
    out = np.full((*tf.dst_hw, image.shape[2]), pad_value, dtype=image.dtype)
    x0, y0 = int(tf.px), int(tf.py)
    out[y0:y0 + nh, x0:x0 + nw] = _cv2_resize(image, nh, nw)
    return out, tf


def resize(image: np.ndarray, dst_hw: tuple[int, int]) -> tuple[np.ndarray, Transform]:
    """Stretch an (h, w, 3) image to (H, W, 3); see resize_transform."""
    tf = resize_transform(image.shape[:2], dst_hw)
    return _cv2_resize(image, *tf.dst_hw), tf


def normalize(image: np.ndarray, mean: tuple[float, float, float] = (0.0, 0.0, 0.0),
              std: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (3, H, W) float32 ``(rgb / 255 - mean) / std``."""
    x = image.astype(np.float32) / np.float32(255.0)
    x = (x - np.asarray(mean, dtype=np.float32)) / np.asarray(std, dtype=np.float32)
    return np.ascontiguousarray(x.transpose(2, 0, 1))


def prepare(image: np.ndarray, input_hw: tuple[int, int], mode: str = "letterbox",
            mean: tuple[float, float, float] = (0.0, 0.0, 0.0),
            std: tuple[float, float, float] = (1.0, 1.0, 1.0),
            pad_value: float = 0.0) -> tuple[np.ndarray, Transform]:
    """(h, w, 3) uint8 RGB -> ((3, H, W) float32 model input, Transform).

    ``mode`` is ``letterbox`` (padding with the raw value ``pad_value``, then normalised like
    the image) or ``stretch``.
    """
    if mode == "letterbox":
        resized, tf = letterbox(image, input_hw, pad_value)
    elif mode == "stretch":
        resized, tf = resize(image, input_hw)
    else:
        raise ValueError(f"resize mode must be letterbox or stretch, got {mode!r}")
    return normalize(resized, mean, std), tf


def _hw(hw: tuple[int, ...]) -> tuple[int, int]:
    h, w = int(hw[0]), int(hw[1])
    if h < 1 or w < 1:
        raise ValueError(f"image size must be positive, got {h}x{w}")
    return h, w


def _cv2_resize(image: np.ndarray, h: int, w: int) -> np.ndarray:
    import cv2

    if image.shape[:2] == (h, w):
        return image.copy()
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_LINEAR)
