"""Synthetic posed videos with exact ground truth and controllable detection noise.

The world is z-up (as ScanNet's). Objects stand on the floor of a room; a handheld-like camera
circles the room at eye height, looking at the objects. Detections are made by projecting
each object's CAD vertex set, so noise-free detections are exactly consistent with the truth.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cad.mesh import canonical_box, load_cad
from ..geometry import matrix_to_quat, normalize_symmetry, project_points, rot_y
from .cads import MODELS, write_cad_library

Y_UP_TO_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])   # CAD +y -> world +z


@dataclass(frozen=True)
class NoiseProfile:
    """Per-frame prediction noise (standard deviations) and outlier rates.

    Attributes:
        box_px, centre_px: Gaussian jitter of box sides and centres, pixels.
        rot_deg: rotation noise (axis-angle std), degrees.
        scale_rel: multiplicative scale noise (std of the log).
        flip_rate: fraction of frames whose rotation is flipped 180 degrees about up.
        box_outlier_rate: fraction of frames whose box is displaced by 40-80 px.
        scale_outlier_rate: fraction of frames whose scale is off by a factor 1.5-2.
    """

    box_px: float = 0.0
    centre_px: float = 0.0
    rot_deg: float = 0.0
    scale_rel: float = 0.0
    flip_rate: float = 0.0
    box_outlier_rate: float = 0.0
    scale_outlier_rate: float = 0.0


PROFILES = {
    "clean": NoiseProfile(),
    "noisy": NoiseProfile(box_px=4.0, centre_px=3.0, rot_deg=5.0, scale_rel=0.05),
    "outliers": NoiseProfile(box_px=1.0, centre_px=1.0, rot_deg=1.0, scale_rel=0.01,
                             flip_rate=0.2 / 3, box_outlier_rate=0.2 / 3,
                             scale_outlier_rate=0.2 / 3),
}


@dataclass
class SynthObject:
    """Ground truth of one object: ``x = t + R diag(s) v``."""

    cad_id: str
    cls: str
    symmetry: str
    R: np.ndarray
    t: np.ndarray
    s: np.ndarray
    verts: np.ndarray          # (M, 3) canonical vertex set
    box_centre: np.ndarray     # (3,)


def make_cameras(rng: np.random.Generator, n_frames: int, target: np.ndarray,
                 radius: float = 3.2) -> list[np.ndarray]:
    """(4, 4) camera-to-world poses on an arc around ``target`` at eye height."""
    start = rng.uniform(0, 2 * np.pi)
    angles = start + np.linspace(0, np.deg2rad(200), n_frames)
    poses = []
    for a in angles:
        eye = target + np.array([radius * np.cos(a), radius * np.sin(a), 0.0])
        eye[2] = 1.5 + 0.1 * rng.standard_normal()
        look = target + rng.normal(0, 0.15, 3) * np.array([1, 1, 0.3])
        poses.append(look_at(eye, look))
    return poses


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) OpenCV camera-to-world pose at ``eye`` looking at ``target`` (+y down)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def make_objects(rng: np.random.Generator, n_objects: int, models: dict,
                 cad_ids: list[str] | None = None) -> list[SynthObject]:
    """Objects on a jittered floor grid (no overlaps), random yaw, realistic sizes.

    ``models`` maps cad id -> (class, symmetry, verts (M, 3), box centre (3,)).
    """
    ids = cad_ids or sorted(models)
    side = int(np.ceil(np.sqrt(n_objects)))
    cells = rng.permutation(side * side)[:n_objects]
    spacing = 1.6
    objects = []
    for i, cell in enumerate(cells):
        cad_id = ids[i % len(ids)]
        cls, symmetry, verts, centre = models[cad_id]
        s = rng.uniform(0.9, 1.6, 3) * np.array([1.0, 1.0, 1.0])
        R = Y_UP_TO_Z_UP @ rot_y(rng.uniform(0, 2 * np.pi))
        grid = (np.array([cell % side, cell // side]) - (side - 1) / 2) * spacing
        xy = grid + rng.uniform(-0.2, 0.2, 2)
        lowest = (verts @ (R * s).T)[:, 2].min()
        t = np.array([xy[0], xy[1], -lowest])
        objects.append(SynthObject(cad_id, cls, symmetry, R, t, s, verts, centre))
    return objects


def detect(obj: SynthObject, K: np.ndarray, T_cw: np.ndarray, width: int, height: int,
           box_kind: str = "amodal") -> dict | None:
    """Noise-free detection of one object in one frame, or None when not in view."""
    X = obj.t + obj.verts @ (obj.R * obj.s).T
    depth = X @ T_cw[2, :3] + T_cw[2, 3]
    centre_w = obj.t + obj.R @ (obj.s * obj.box_centre)
    c = project_points(K, T_cw, centre_w[None])[0]
    if depth.min() < 0.3 or not (0 <= c[0] < width and 0 <= c[1] < height):
        return None
    uv = project_points(K, T_cw, X)
    box = np.concatenate([uv.min(0), uv.max(0)])
    if box_kind == "modal":
        box = np.clip(box, 0, [width, height, width, height])
    return {"class": obj.cls, "score": 0.9, "box": box, "center": c,
            "rotation": T_cw[:3, :3] @ obj.R, "scale": obj.s.copy(), "cad_id": obj.cad_id}


def perturb(det: dict, obj: SynthObject, noise: NoiseProfile, rng: np.random.Generator) -> dict:
    """Apply a noise profile to one noise-free detection (returns a new dict)."""
    out = dict(det)
    out["box"] = det["box"] + rng.normal(0, noise.box_px, 4)
    out["center"] = det["center"] + rng.normal(0, noise.centre_px, 2)
    R = det["rotation"] @ _small_rotation(rng, noise.rot_deg)
    if rng.random() < noise.flip_rate:
        R = R @ rot_y(np.pi)
    out["rotation"] = R
    out["scale"] = det["scale"] * np.exp(rng.normal(0, noise.scale_rel, 3))
    if rng.random() < noise.box_outlier_rate:
        out["box"] = out["box"] + rng.choice([-1, 1], 2).repeat(2) * rng.uniform(40, 80)
    if rng.random() < noise.scale_outlier_rate:
        out["scale"] = out["scale"] * rng.uniform(1.5, 2.0)
    w, h = out["box"][2] - out["box"][0], out["box"][3] - out["box"][1]
    if w < 2 or h < 2:
        out["box"] = det["box"]
    out["score"] = float(np.clip(0.9 - abs(rng.normal(0, 0.05)), 0.05, 1.0))
    return out


def _small_rotation(rng: np.random.Generator, deg: float) -> np.ndarray:
    w = np.deg2rad(deg) * rng.standard_normal(3)
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


def synth_video(out_dir: Path | None = None, seed: int = 0, n_objects: int = 5,
                n_frames: int = 40, profile: str | NoiseProfile = "clean", width: int = 640,
                height: int = 480, box_kind: str = "amodal",
                cad_ids: list[str] | None = None,
                cad_index: Path | None = None) -> tuple[dict, dict]:
    """A synthetic video: (detections.json document, scene.json document).

    With ``out_dir`` the CAD models are written to ``out_dir/cads`` and referenced from the
    documents (paths relative to ``out_dir``); without it every object uses the canonical box.
    ``cad_index`` (a vid2cad-cad-index JSON such as ../shared/data/cads/cads.json) uses those
    models instead, referenced by absolute path and never copied. Deterministic per ``seed``.
    """
    rng = np.random.default_rng(seed)
    noise = PROFILES[profile] if isinstance(profile, str) else profile
    if cad_index is not None:
        cad_models, models = _indexed_models(Path(cad_index), cad_ids)
    else:
        cad_models, models = _models(out_dir, cad_ids)
    objects = make_objects(rng, n_objects, models, cad_ids)
    K = np.array([[0.9 * width, 0, width / 2], [0, 0.9 * width, height / 2], [0, 0, 1.0]])
    frames = []
    for fi, T_wc in enumerate(make_cameras(rng, n_frames, np.zeros(3))):
        T_cw = np.linalg.inv(T_wc)
        dets = []
        for oi, obj in enumerate(objects):
            det = detect(obj, K, T_cw, width, height, box_kind)
            if det is not None:
                det = perturb(det, obj, noise, rng)
                dets.append(_det_json(det, oi))
        frames.append({"index": fi, "time": fi / 30.0, "width": width, "height": height,
                       "K": K.tolist(), "camera_to_world": T_wc.tolist(), "detections": dets})
    scene = f"synth_{seed:04d}"
    det_doc = {"format": "vid2cad-detections", "version": 1, "scene": scene, "boxes": box_kind,
               "cad_models": cad_models, "frames": frames}
    return det_doc, scene_json(scene, objects)


def _models(out_dir: Path | None, cad_ids: list[str] | None):
    """cad_models entries and {cad_id: (class, symmetry, verts (M, 3), box centre (3,))}."""
    if out_dir is None:
        box = canonical_box()
        return [], {cad_id: (*MODELS[cad_id], box.vertices, box.box_center)
                    for cad_id in (cad_ids or MODELS)}
    entries = write_cad_library(Path(out_dir) / "cads")
    models = {}
    for e in entries:
        m = load_cad(Path(out_dir) / e["path"])
        models[e["id"]] = (e["class"], e["symmetry"], m.vertices, m.box_center)
    return entries, models


def _indexed_models(index: Path, cad_ids: list[str] | None):
    """Like :func:`_models` for the models of a CAD index file (absolute paths)."""
    doc = json.loads(index.read_text())
    entries, models = [], {}
    for e in doc["models"]:
        if cad_ids and e["id"] not in cad_ids:
            continue
        path = (index.parent / e["path"]).resolve()
        symmetry = normalize_symmetry(e.get("symmetry")) or "none"
        m = load_cad(path)
        models[e["id"]] = (e["class"], symmetry, m.vertices, m.box_center)
        entries.append({"id": e["id"], "class": e["class"], "symmetry": symmetry,
                        "path": str(path)})
    return entries, models


def _det_json(det: dict, track: int) -> dict:
    return {"class": det["class"], "score": round(det["score"], 4),
            "box": [float(v) for v in det["box"]], "center": [float(v) for v in det["center"]],
            "rotation": matrix_to_quat(det["rotation"]).tolist(),
            "scale": [float(v) for v in det["scale"]], "cad_id": det["cad_id"],
            "track_id": track}


def scene_json(scene: str, objects: list[SynthObject]) -> dict:
    """scene.json document of the ground truth (``t`` is the CAD origin)."""
    return {"format": "vid2cad-scene", "version": 1, "scene": scene, "objects": [
        {"class": o.cls, "cad_id": o.cad_id, "symmetry": o.symmetry, "t": o.t.tolist(),
         "q": matrix_to_quat(o.R).tolist(), "s": o.s.tolist()} for o in objects]}
