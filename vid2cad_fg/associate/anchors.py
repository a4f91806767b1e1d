"""The tracker's predictions of all its live tracks in one frame, as arrays.

:func:`~.motion.predict` of one track reprojects a 3D point: the track's triangulated centre,
or a point on its newest centre ray at a single-view depth. That point, and its depth in the
newest camera, change only when the track gets a detection or a new centre: an
:class:`Anchor`, computed once then (:func:`anchors`, for a frame's tracks at once). A frame's
predictions of T tracks are then a few array operations (:func:`predict_anchors`).

Both give exactly the numbers of :func:`~.motion.predict` and
:func:`~.motion.single_view_point` (the tests hold them bit for bit): matrix products are
stacks of the same small products (numpy computes each item of ``(N, 1, 3) @ (3, 3)`` as it
computes a lone ``(1, 3) @ (3, 3)``), and a 3-term dot product is summed in the order of
numpy's 1-D ``dot`` (:func:`dot3`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.rays import single_view_depth
from ..core.types import Camera, Detection, Observation
from . import motion


class Anchor(NamedTuple):
    """What a track's prediction in any new frame starts from.

    Attributes:
        box: (4,) its newest box. centre: (2,) that detection's centre. kind:
        ``triangulated``, ``ray`` or ``2d``. X: (3,) the world point reprojected (None for
        ``2d``). z_last: X's depth in the newest camera, at least ``min_depth``.
    """

    box: np.ndarray
    centre: np.ndarray
    kind: str
    X: np.ndarray | None = None
    z_last: float = 0.0


@dataclass(frozen=True)
class Predictions:
    """T tracks' predictions in one frame (:func:`~.motion.predict` of each).

    Attributes:
        box: (T, 4) pixels and centre: (T, 2) pixels (zeros where not seen). seen: (T,) bool,
        False where the point is nearer than ``min_depth`` to the camera. kinds: T kinds.
    """

    box: np.ndarray
    centre: np.ndarray
    seen: np.ndarray
    kinds: list[str]

    @property
    def triangulated(self) -> np.ndarray:
        """(T,) bool: the prediction is a triangulated centre's."""
        return np.array([k == "triangulated" for k in self.kinds], dtype=bool)

    @classmethod
    def of(cls, preds: list[motion.Prediction | None]) -> Predictions:
        """The arrays of a list of predictions (None: not seen)."""
        return cls(np.array([q.box if q is not None else np.zeros(4) for q in preds]),
                   np.array([q.centre if q is not None else np.zeros(2) for q in preds]),
                   np.array([q is not None for q in preds], dtype=bool),
                   [q.kind if q is not None else "" for q in preds])

    def as_list(self) -> list[motion.Prediction | None]:
        """One :class:`~.motion.Prediction` (or None) per track."""
        return [motion.Prediction(b, c, k) if s else None
                for b, c, s, k in zip(self.box, self.centre, self.seen, self.kinds)]


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(..., 3) . (..., 3)`` (broadcast), summed ``(a0 b0 + a1 b1) + a2 b2``: the rounding
    of numpy's 1-D ``a @ b`` of each pair."""
    return (a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]) + a[..., 2] * b[..., 2]


def _cameras(cams: list[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """K (3, 3) and T_cw (4, 4) of one camera when all of ``cams`` are it, else (N, 3, 3)
    and (N, 4, 4)."""
    if all(c is cams[0] for c in cams):
        return cams[0].K, cams[0].world_to_camera
    return np.array([c.K for c in cams]), np.array([c.world_to_camera for c in cams])


def single_view_points(cams: list[Camera], dets: list[Detection]) -> np.ndarray:
    """(N, 3) :func:`~.motion.single_view_point` of each ``(cams[i], dets[i])``."""
    K, T = _cameras(cams)
    boxes = np.array([d.box for d in dets])
    diff = boxes[:, 2:] - boxes[:, :2]
    d2 = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1])
    depth = np.full(len(dets), motion.DEFAULT_DEPTH)
    use = np.array([d.scale is not None for d in dets]) & (d2 > 1.0)
    if use.any():
        scale = np.array([d.scale for d, u in zip(dets, use) if u])
        size = np.sqrt(dot3(scale, scale))
        f = 0.5 * (K[..., 0, 0] + K[..., 1, 1])
        f = f[use] if f.ndim else f
        depth[use] = single_view_depth(f, size, d2[use], motion.BOX_DIAG_RATIO, np.sqrt(3.0))
    pix = np.concatenate([np.array([d.center for d in dets]), np.ones((len(dets), 1))], axis=1)
    cam = np.linalg.solve(K, pix[..., None])[..., 0]
    v = cam * depth[:, None] - T[..., :3, 3]
    return (np.swapaxes(T[..., :3, :3], -1, -2) @ v[..., None])[..., 0]


def anchors(last: list[Observation], centres: list[np.ndarray | None], use_3d: bool,
            min_depth: float) -> list[Anchor]:
    """The :class:`Anchor` of each track from its newest observation and its centre (None:
    not triangulated), as :func:`~.motion.predict` would start."""
    boxes = [np.asarray(d.box, float) for _, _, d in last]
    mids = [np.asarray(d.center, float) for _, _, d in last]
    if not use_3d:
        return [Anchor(b, c, "2d") for b, c in zip(boxes, mids)]
    X: list[np.ndarray | None] = list(centres)
    kinds = ["triangulated" if c is not None else "ray" for c in centres]
    ray = [i for i, c in enumerate(centres) if c is None] if motion.RAY_PREDICTION else []
    if ray:
        pts = single_view_points([last[i][1] for i in ray], [last[i][2] for i in ray])
        for i, x in zip(ray, pts):
            X[i] = x
    has = [i for i, x in enumerate(X) if x is not None]
    z = np.zeros(len(last))
    if has:
        _, T = _cameras([last[i][1] for i in has])
        z[has] = np.maximum(dot3(T[..., 2, :3], np.array([X[i] for i in has])) + T[..., 2, 3],
                            min_depth)
    return [Anchor(b, c, k if x is not None else "2d", x, zl)
            for b, c, k, x, zl in zip(boxes, mids, kinds, X, z.tolist())]


def predict_anchors(anchors: list[Anchor], camera: Camera, min_depth: float) -> Predictions:
    """:func:`~.motion.predict` in ``camera`` of the tracks of ``anchors`` (T of them)."""
    box = np.array([a.box for a in anchors])
    centre = np.array([a.centre for a in anchors])
    seen = np.ones(len(anchors), dtype=bool)
    kinds = [a.kind for a in anchors]
    has = np.array([a.X is not None for a in anchors], dtype=bool)
    if not has.any():
        return Predictions(box, centre, seen, kinds)
    rows = np.flatnonzero(has)
    X = np.array([anchors[i].X for i in rows])
    T = camera.world_to_camera
    z_new = dot3(T[2, :3], X) + T[2, 3]
    seen[rows] = ~(z_new <= min_depth)
    vis, z_new, X = rows[seen[rows]], z_new[seen[rows]], X[seen[rows]]
    box[~seen], centre[~seen] = 0.0, 0.0
    if len(vis):
        c = project_rows(camera.K, T, X)
        z_last = np.array([anchors[i].z_last for i in vis])
        box[vis] = scale_about_rows(box[vis], centre[vis], z_last / z_new, c)
        centre[vis] = c
    return Predictions(box, centre, seen, kinds)


def project_rows(K: np.ndarray, T_cw: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, 2) :func:`~vid2cad_fg.core.geometry.project_points` of each (3,) row of ``X``
    (N, 3) on its own, as one stack of products."""
    P = (X[:, None, :] @ T_cw[:3, :3].T)[:, 0] + T_cw[:3, 3]
    q = (P[:, None, :] @ K.T)[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3]


def scale_about_rows(box: np.ndarray, anchor: np.ndarray, factor: np.ndarray,
                     target: np.ndarray) -> np.ndarray:
    """(N, 4) :func:`~.boxes.scale_about` of each row: (N, 4) boxes, (N, 2) anchors, (N,)
    factors, (N, 2) targets."""
    return np.tile(target, 2) + (box - np.tile(anchor, 2)) * factor[:, None]
