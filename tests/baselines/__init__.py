"""Hand-made noise-free observations of one object for the baseline tests.

A world object ``x = t + R diag(s) v`` (``t`` the CAD origin) seen by cameras 2-4 m away that
look at it; each detection is the exact projection of the CAD vertex set.
"""

from __future__ import annotations

import numpy as np

from vid2cad_fg.cad import canonical_box
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.core.types import Camera, Detection

WIDTH, HEIGHT = 640, 480
K = np.array([[576.0, 0.0, 320.0], [0.0, 576.0, 240.0], [0.0, 0.0, 1.0]])
Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) world -> camera of an OpenCV camera at ``eye`` looking at ``target`` (z up)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R_wc = np.stack([x, np.cross(z, x), z], axis=1)
    T = np.eye(4)
    T[:3, :3] = R_wc.T
    T[:3, 3] = -R_wc.T @ eye
    return T


def cameras(rng: np.random.Generator, target: np.ndarray, n: int) -> list[Camera]:
    """``n`` cameras on an arc 2-4 m from ``target``, at 1.2-1.8 m height, looking at it."""
    angles = rng.uniform(0, 2 * np.pi) + np.linspace(0, np.deg2rad(150), n)
    out = []
    for a in angles:
        r = rng.uniform(2.0, 4.0)
        eye = target + np.array([r * np.cos(a), r * np.sin(a), 0.0])
        eye[2] = rng.uniform(1.2, 1.8)
        look = target + rng.normal(0, 0.05, 3)
        out.append(Camera(K=K.copy(), width=WIDTH, height=HEIGHT,
                          world_to_camera=look_at(eye, look)))
    return out


def truth(rng: np.random.Generator, model=None) -> dict:
    """A random upright object (yaw, per-axis scale 0.9-1.6, on the floor near (1, 0.5))."""
    model = model or canonical_box()
    R = Y_UP_TO_Z_UP @ rot_y(rng.uniform(0, 2 * np.pi))
    s = rng.uniform(0.9, 1.6, 3)
    lowest = (model.vertices @ (R * s).T)[:, 2].min()
    t = np.array([1.0 + rng.uniform(-0.3, 0.3), 0.5 + rng.uniform(-0.3, 0.3), -lowest])
    return {"R": R, "t": t, "s": s, "model": model}


def detection(obj: dict, cam: Camera, score: float = 0.9, track_id=0,
              cls: str = "cabinet") -> Detection:
    """The exact detection of ``obj`` in ``cam``."""
    T = cam.world_to_camera
    model = obj["model"]
    X = obj["t"] + model.vertices @ (obj["R"] * obj["s"]).T
    centre = obj["t"] + obj["R"] @ (obj["s"] * model.box_center)
    uv = _project(cam.K, T, X)
    c = _project(cam.K, T, centre[None])[0]
    return Detection(cls=cls, score=score, box=np.concatenate([uv.min(0), uv.max(0)]),
                     center=c, rotation=T[:3, :3] @ obj["R"], scale=obj["s"].copy(),
                     track_id=track_id)


def observations(obj: dict, cams: list[Camera], **kw) -> list[tuple[int, Camera, Detection]]:
    """(frame index, camera, detection) triples of ``obj`` in every camera."""
    return [(i, cam, detection(obj, cam, **kw)) for i, cam in enumerate(cams)]


def _project(K: np.ndarray, T: np.ndarray, X: np.ndarray) -> np.ndarray:
    P = X @ T[:3, :3].T + T[:3, 3]
    q = P @ K.T
    return q[:, :2] / q[:, 2:3]
