"""A camera and objects whose projections are known by hand."""

from __future__ import annotations

import numpy as np

from vid2cad_fg.core.types import Camera, ObjectPose

W, H, F = 320, 240, 250.0
HALF = 1.0 / (2.0 * np.sqrt(3.0))   # half side of the canonical box


def camera(w2c: np.ndarray | None = None) -> Camera:
    """A 320x240 camera, f = 250 px, principal point at the centre; at the origin by default."""
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1.0]])
    return Camera(K, W, H, np.eye(4) if w2c is None else w2c)


def box_object(t, s=(1.0, 1.0, 1.0), oid: int = 0, cls: str = "chair") -> ObjectPose:
    """A canonical-box object (no CAD file) at ``t`` with identity rotation."""
    return ObjectPose(cls=cls, t=np.asarray(t, float), q=np.array([1.0, 0, 0, 0]),
                      s=np.asarray(s, float), id=oid)


def footprint(t, s=(1.0, 1.0, 1.0)) -> tuple[float, float, float, float]:
    """Pixel box (x0, y0, x1, y1) of a canonical-box object at ``t`` (identity rotation, in
    front of the camera) seen by :func:`camera`: the box of its 8 projected corners."""
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    corners = np.asarray(t, float) + signs * HALF * np.asarray(s, float)
    u = corners[:, 0] / corners[:, 2] * F + W / 2
    v = corners[:, 1] / corners[:, 2] * F + H / 2
    return u.min(), v.min(), u.max(), v.max()
