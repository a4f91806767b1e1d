"""2D box helpers of the tracker: boxes are ``[x0, y0, x1, y1]`` pixels."""

from __future__ import annotations

import numpy as np


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection over union of every pair of boxes.

    Parameters
    ----------
    a : (T, 4) boxes.
    b : (D, 4) boxes.

    Returns
    -------
    (T, D) IoU in [0, 1]; 0 where both boxes are empty.
    """
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=2)
    union = area(a)[:, None] + area(b)[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def row_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) IoU of matching rows of two (N, 4) box arrays (0 where both are empty)."""
    inter = np.prod(np.clip(np.minimum(a[:, 2:], b[:, 2:]) - np.maximum(a[:, :2], b[:, :2]),
                            0.0, None), axis=1)
    union = area(a) + area(b) - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def area(boxes: np.ndarray) -> np.ndarray:
    """(N,) areas of (N, 4) boxes (0 for inverted ones)."""
    return np.prod(np.clip(boxes[:, 2:] - boxes[:, :2], 0.0, None), axis=1)


def scale_about(box: np.ndarray, anchor: np.ndarray, factor: float,
                target: np.ndarray) -> np.ndarray:
    """(4,) ``box`` scaled by ``factor`` about the point ``anchor`` (2,), moved to ``target`` (2,).

    A box whose object is seen at depth ``z`` with its centre at ``anchor`` looks like this
    from depth ``z / factor`` with its centre at ``target`` (weak perspective).
    """
    offset = (np.asarray(box, float) - np.tile(anchor, 2)) * factor
    return np.tile(target, 2) + offset
