"""Where a track's object should appear in a new frame: the tracker's motion model.

A tracked object is static in the world; only the camera moves. So the prediction for a new
frame is the reprojection of the track's 3D centre with that frame's camera:

* ``triangulated``: once the track's centre rays (:func:`centre_rays`) have enough baseline and
  parallax (the solver's own degeneracy test, :func:`geometry_status`), their robust
  intersection (:func:`triangulate`) -- the running 3D centre of the track;
* ``ray``: before that, a point on the newest detection's centre ray at a single-view depth
  (object size over box size when the detection predicts a scale, else
  :data:`DEFAULT_DEPTH`). Under a pure camera rotation this is exact at any depth;
* ``2d``: the newest box as it is (no 3D, or a ``ray`` point behind the new camera).

The box is the newest box moved to the predicted centre and scaled by the depth ratio
``z_last / z_new`` about it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import project_points
from ..graph.factors.centre import centre_rays
from ..graph.init import geometry_status, triangulate
from ..io.types import Camera, Detection
from .boxes import scale_about

Observation = tuple[int, Camera, Detection]

MAX_RAYS = 64             # a track's centre is triangulated from at most this many rays
RAY_PREDICTION = True     # before triangulation, predict along the newest ray (else 2D)
DEFAULT_DEPTH = 2.0       # metres: single-view depth of a detection without a scale
BOX_DIAG_RATIO = 0.9      # projected box diagonal / (f * 3D diagonal / depth) of a box


@dataclass(frozen=True)
class Prediction:
    """A track's expected detection in a new frame.

    Attributes:
        box: (4,) pixels. centre: (2,) pixels. kind: ``triangulated``, ``ray`` or ``2d``.
    """

    box: np.ndarray
    centre: np.ndarray
    kind: str


def track_centre(obs: list[Observation], min_baseline: float, min_parallax_deg: float,
                 min_depth: float) -> np.ndarray | None:
    """(3,) robust intersection of the centre rays of a track, or None.

    None when the rays are degenerate (one frame, static camera, collinear views) or the point
    is not at least ``min_depth`` in front of every camera that saw it. At most
    :data:`MAX_RAYS` rays, evenly spaced over the track, are used.
    """
    idx = np.unique(np.linspace(0, len(obs) - 1, min(len(obs), MAX_RAYS)).round().astype(int))
    cams = [obs[i][1] for i in idx]
    T_cw = np.stack([c.world_to_camera for c in cams])
    K = np.stack([c.K for c in cams])
    origins, dirs = centre_rays(K, T_cw, np.stack([obs[i][2].center for i in idx]))
    if geometry_status(origins, dirs, min_baseline, min_parallax_deg) is not None:
        return None
    X = triangulate(origins, dirs)
    depth = T_cw[:, 2, :3] @ X + T_cw[:, 2, 3]
    return X if bool(np.all(depth > min_depth)) else None


def single_view_point(camera: Camera, det: Detection) -> np.ndarray:
    """(3,) a world point on the centre ray of ``det`` at its single-view depth.

    The depth (along the optical axis) is ``BOX_DIAG_RATIO * f * d3 / d2`` with ``d3`` the
    object's 3D diagonal for a unit-diagonal CAD, ``|s| / sqrt(3)``, and ``d2`` the box
    diagonal; :data:`DEFAULT_DEPTH` without a predicted scale.
    """
    depth = DEFAULT_DEPTH
    d2 = float(np.linalg.norm(det.box[2:] - det.box[:2]))
    if det.scale is not None and d2 > 1.0:
        f = 0.5 * (camera.K[0, 0] + camera.K[1, 1])
        depth = BOX_DIAG_RATIO * f * float(np.linalg.norm(det.scale)) / np.sqrt(3.0) / d2
    cam = np.linalg.solve(camera.K, np.array([det.center[0], det.center[1], 1.0]))
    R, t = camera.world_to_camera[:3, :3], camera.world_to_camera[:3, 3]
    return R.T @ (cam * depth - t)          # cam has z = 1, so cam * depth is at that depth


def camera_depth(camera: Camera, X: np.ndarray) -> float:
    """Depth (camera z) of the world point ``X`` (3,) in ``camera``."""
    T = camera.world_to_camera
    return float(T[2, :3] @ X + T[2, 3])


def predict(last: Observation, centre: np.ndarray | None, camera: Camera, use_3d: bool,
            min_depth: float) -> Prediction | None:
    """The expected detection of a track in ``camera``, or None if it cannot be seen there.

    Parameters
    ----------
    last : the track's newest observation ``(frame index, camera, detection)``.
    centre : (3,) its triangulated world centre, or None.
    camera : the new frame's camera.
    use_3d : reproject 3D points (else always the newest box).
    min_depth : metres; a triangulated centre nearer than this to the new camera (or behind
        it) is not visible, so the track cannot be matched (None).
    """
    _, last_cam, det = last
    flat = Prediction(np.asarray(det.box, float), np.asarray(det.center, float), "2d")
    if not use_3d:
        return flat
    kind, X = ("triangulated", centre) if centre is not None else ("ray", None)
    if X is None and RAY_PREDICTION:
        X = single_view_point(last_cam, det)
    if X is None:
        return flat
    z_new, z_last = camera_depth(camera, X), camera_depth(last_cam, X)
    if z_new <= min_depth or z_last <= min_depth:
        return None if kind == "triangulated" else flat
    c = project_points(camera.K, camera.world_to_camera, X[None])[0]
    return Prediction(scale_about(det.box, det.center, z_last / z_new, c), c, kind)
