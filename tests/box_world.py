"""A pinhole camera moving past static 3D boxes: the scene builders of the association, merge
and scene-prior tests.

World frame = the camera frame at yaw 0 (x right, y down, z forward). An object is the
unit-diagonal canonical cube ``v`` placed by ``x = t + R diag(s) v``; its detection in a frame is
the bounding box of its 8 projected corners and the projection of ``t`` (the box centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vid2cad_fg.cad.mesh import canonical_box
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.core.types import Camera, Detection, DetectionSet, Frame

F, W, H = 500.0, 640, 480
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
CORNERS = canonical_box().vertices


@dataclass
class Obj:
    """A static object of the test scene (world pose ``x = t + R diag(s) v``)."""

    cls: str
    t: np.ndarray
    s: np.ndarray = field(default_factory=lambda: np.full(3, 0.6))
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    score: float = 0.9


def camera_at(position, yaw: float = 0.0) -> Camera:
    """Camera at world ``position`` (3,), turned by ``yaw`` radians about the world y axis."""
    R_wc = rot_y(yaw)
    T = np.eye(4)
    T[:3, :3] = R_wc.T
    T[:3, 3] = -R_wc.T @ np.asarray(position, float)
    return Camera(K=K.copy(), width=W, height=H, world_to_camera=T)


def project(camera: Camera, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) pixels and (N,) depths of (N, 3) world points."""
    P = X @ camera.world_to_camera[:3, :3].T + camera.world_to_camera[:3, 3]
    q = P @ camera.K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, 2:3], P[:, 2]


def observe(camera: Camera, obj: Obj) -> Detection | None:
    """The noise-free detection of ``obj`` (None unless its centre is in the image)."""
    pts, depth = project(camera, obj.t + (obj.R @ (obj.s * CORNERS).T).T)
    (c,), _ = project(camera, obj.t[None])
    if depth.min() < 0.1 or not (0 <= c[0] < camera.width and 0 <= c[1] < camera.height):
        return None
    box = np.concatenate([pts.min(0), pts.max(0)])
    return Detection(cls=obj.cls, score=obj.score, box=box, center=c,
                     rotation=camera.world_to_camera[:3, :3] @ obj.R, scale=obj.s.copy())


def make_video(objects: list[Obj], cameras: list[Camera], drop=(), extra=None,
               noise: float = 0.0, seed: int = 0):
    """A DetectionSet of ``objects`` seen by ``cameras`` and the truth of each detection.

    Parameters
    ----------
    drop : (frame, object) pairs left undetected.
    extra : {frame: [Detection]} false positives appended to a frame.
    noise : pixels, std of Gaussian noise on box sides and centres.

    Returns
    -------
    (DetectionSet, {id(detection): object index or -1 for an extra})
    """
    frames, truth = [], {}
    rng = np.random.default_rng(seed)
    for i, cam in enumerate(cameras):
        dets = []
        for j, obj in enumerate(objects):
            det = None if (i, j) in drop else observe(cam, obj)
            if det is not None:
                det.box = det.box + rng.normal(0.0, noise, 4)
                det.center = det.center + rng.normal(0.0, noise, 2)
                dets.append(det)
                truth[id(det)] = j
        for det in (extra or {}).get(i, []):
            dets.append(det)
            truth[id(det)] = -1
        frames.append(Frame(index=i, camera=cam, detections=dets))
    return DetectionSet(frames=frames), truth


def sideways(n: int, step: float, yaw_step: float = 0.0, x0: float = 0.0) -> list[Camera]:
    """``n`` cameras moving along +x by ``step`` metres, turning by ``yaw_step`` per frame."""
    return [camera_at([x0 + i * step, 0.0, 0.0], i * yaw_step) for i in range(n)]


def config(**track) -> dict:
    """The default configuration with ``track`` keys overridden."""
    return merge(default_config(), {"track": track})


def labels(tracks, truth) -> list[list[int]]:
    """Truth object index of each detection of each track."""
    return [[truth[id(d)] for _, _, d in t] for t in tracks]


def errors(tracks, truth) -> tuple[int, int, int]:
    """(fragments, switches, missed) of tracks against the truth.

    ``fragments``: over objects, the tracks holding it beyond the first. ``switches``: over
    tracks, the consecutive detections of different objects (false positives included).
    ``missed``: true detections in no track.
    """
    per = labels(tracks, truth)
    held: dict[int, int] = {}
    for lab in per:
        for j in set(lab) - {-1}:
            held[j] = held.get(j, 0) + 1
    switches = sum(int(np.count_nonzero(np.diff(lab))) for lab in per)
    found = sum(j >= 0 for lab in per for j in lab)
    missed = sum(j >= 0 for j in truth.values()) - found
    return sum(n - 1 for n in held.values()), switches, missed
