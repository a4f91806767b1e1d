"""Synthetic ScanNet-like videos with exact ground truth and realistic detection errors.

A room (procedural, or a real Scan2CAD layout) is filmed by a handheld camera; a coarse
z-buffer says how much of each object every frame sees; a detector model (a noise profile)
turns what is visible into per-frame detections. Noise-free amodal boxes are the projection
of each object's CAD vertex set (:func:`vid2cad_fg.cad.load_cad` of the referenced file) and
centres the projection of its box centre, so clean detections are exactly consistent with the
ground truth. Deterministic per seed; the room, the camera and the detector draw from
separate streams, so one seed gives the same room and video under every profile.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...core.errors import Vid2CadError
from ...core.geometry import matrix_to_quat, project_points
from ...core.types import BOX_KINDS
from . import noise as N
from .cads import CODE_DIM, MODELS, class_prototype, class_size, shape_code
from .camera import Intrinsics, handheld_trajectory, sample_frames
from .camera import intrinsics as get_intrinsics
from .layout import layout_objects
from .models import ModelLibrary, index_library, procedural_library
from .noise import PROFILES, NoiseProfile, get_profile
from .room import VARIANTS, Room, RoomVariant, SynthObject, place_objects, upright
from .visibility import Visibility, frame_visibility

__all__ = ["MODELS", "PROFILES", "NoiseProfile", "SynthObject", "SynthVideo", "generate",
           "scene_json", "synth_video"]

STREAMS = {"layout": 0, "camera": 1, "detector": 2, "false_positives": 3}
MIN_DEPTH = 0.3          # metres: objects reaching nearer to the camera plane are not detected
GHOST_SHARE = 0.3        # share of false positives placed near a visible object


@dataclass
class SynthVideo:
    """Everything about one synthetic video.

    Attributes:
        detections, scene: the detections.json and scene.json documents.
        room, objects: the ground-truth layout.
        poses: (T, 4, 4) camera-to-world of the frames; frame_indices: (T,) their indices
            in the dense 30 fps trajectory.
        visibility: per frame, the z-buffer statistics of every object.
    """

    detections: dict
    scene: dict
    room: Room
    objects: list[SynthObject]
    poses: np.ndarray
    frame_indices: np.ndarray
    visibility: list[Visibility] = field(repr=False)
    camera: Intrinsics
    profile: NoiseProfile


def synth_video(out_dir: Path | None = None, seed: int = 0, n_objects: int = 5,
                n_frames: int = 40, profile: str | NoiseProfile = "clean",
                width: int | None = None, height: int | None = None,
                box_kind: str = "amodal", cad_ids: list[str] | None = None,
                cad_index: Path | None = None, intrinsics: str | Intrinsics = "scannet",
                layout: Path | None = None, variant: str = "standard") -> tuple[dict, dict]:
    """A synthetic video: (detections.json document, scene.json document).

    See :func:`generate` for the arguments; nothing but the CAD files is written.
    """
    video = generate(out_dir, seed, n_objects, n_frames, profile, width, height, box_kind,
                     cad_ids, cad_index, intrinsics, layout, variant)
    return video.detections, video.scene


def generate(out_dir: Path | None = None, seed: int = 0, n_objects: int = 5,
             n_frames: int = 40, profile: str | NoiseProfile = "clean",
             width: int | None = None, height: int | None = None, box_kind: str = "amodal",
             cad_ids: list[str] | None = None, cad_index: Path | None = None,
             intrinsics: str | Intrinsics = "scannet", layout: Path | None = None,
             variant: str = "standard") -> SynthVideo:
    """Generate one synthetic video.

    Args:
        out_dir: where the procedural CAD models go (``out_dir/cads/*.obj``, referenced by
            paths relative to ``out_dir``); None: no files, every object is the canonical box.
        seed: the seed of every random draw (``np.random.default_rng``).
        n_objects, n_frames: objects in a procedural room; frames of the video.
        profile: a :data:`PROFILES` name or a :class:`NoiseProfile`.
        width, height: resize the intrinsics preset (same field of view).
        box_kind: ``amodal`` (projection of the whole CAD) or ``modal`` (the visible part).
        cad_ids: use these models in turn (procedural ids, or ids of ``cad_index``).
        cad_index: a vid2cad-cad-index JSON; its models are used by absolute path.
        intrinsics: ``scannet`` (1296 x 968), ``vga`` (640 x 480) or an :class:`Intrinsics`.
        layout: a Scan2CAD annotation entry: its objects and poses replace the procedural room.
        variant: a :data:`~.room.VARIANTS` name: how a procedural room breaks the scene
            priors' assumptions (``standard``: it does not; unused with ``layout``).
    """
    _check(seed, n_objects, n_frames, box_kind)
    p = get_profile(profile)
    room_variant = _variant(variant)
    cam = get_intrinsics(intrinsics, width, height)
    library, procedural = _libraries(out_dir, cad_index, cad_ids, layout is not None)
    rng = {k: np.random.default_rng([seed, v]) for k, v in STREAMS.items()}
    if layout is not None:
        scene_name, room, objects = layout_objects(rng["layout"], layout, library, procedural)
        library = library.merged(procedural)
    else:
        room, objects = place_objects(rng["layout"], library, n_objects, cad_ids,
                                      room_variant)
        scene_name = f"synth_{seed:04d}"
    traj = handheld_trajectory(rng["camera"], room, objects, n_frames)
    indices = sample_frames(len(traj.poses), n_frames)
    det = _Detector(p, cam, box_kind, library, objects, rng["detector"], rng["false_positives"])
    frames, vis = [], []
    for k in indices:
        frame, v = det.frame(int(k), k * traj.dt, traj.poses[k])
        frames.append(frame)
        vis.append(v)
    det_doc = {"format": "vid2cad-detections", "version": 1, "scene": scene_name,
               "boxes": box_kind, "cad_models": library.entries, "frames": frames}
    scene = scene_json(scene_name, objects, det.stats())
    return SynthVideo(det_doc, scene, room, objects, traj.poses[indices], indices, vis, cam, p)


def _variant(name: str) -> RoomVariant:
    if name not in VARIANTS:
        raise Vid2CadError(f"unknown room variant {name!r}; choose from {', '.join(VARIANTS)}")
    return VARIANTS[name]


def _check(seed: int, n_objects: int, n_frames: int, box_kind: str) -> None:
    if not (isinstance(seed, (int, np.integer)) and seed >= 0):
        raise Vid2CadError(f"seed must be a non-negative integer, got {seed!r}")
    if not (isinstance(n_objects, (int, np.integer)) and 0 <= n_objects <= 200):
        raise Vid2CadError(f"n_objects must be an integer in 0-200, got {n_objects!r}")
    if not (isinstance(n_frames, (int, np.integer)) and 1 <= n_frames <= 20000):
        raise Vid2CadError(f"n_frames must be an integer in 1-20000, got {n_frames!r}")
    if box_kind not in BOX_KINDS:
        raise Vid2CadError(f"box_kind must be one of {', '.join(BOX_KINDS)}, got {box_kind!r}")


def _libraries(out_dir, cad_index, cad_ids, with_layout) -> tuple[ModelLibrary, ModelLibrary]:
    """(the library objects are drawn from, the procedural library). The procedural models
    are written only when they may be used (no CAD index, or a layout needing stand-ins)."""
    folder = Path(out_dir) if out_dir is not None else None
    if cad_index is not None:
        index = index_library(Path(cad_index), None if with_layout else cad_ids)
        return index, (procedural_library(folder) if with_layout else index)
    procedural = procedural_library(folder)
    if with_layout:
        return ModelLibrary([], {}), procedural
    unknown = [k for k in cad_ids or [] if k not in MODELS]
    if unknown:
        raise Vid2CadError(f"unknown cad id {unknown[0]!r}; the procedural models are "
                           f"{', '.join(MODELS)}")
    return procedural, procedural


class _Detector:
    """Turns what each frame sees into detections under a noise profile."""

    def __init__(self, p: NoiseProfile, cam: Intrinsics, box_kind: str, library: ModelLibrary,
                 objects: list[SynthObject], rng: np.random.Generator,
                 rng_fp: np.random.Generator):
        self.p, self.cam, self.box_kind, self.library = p, cam, box_kind, library
        self.objects, self.rng, self.rng_fp = objects, rng, rng_fp
        self.classes = library.classes
        self.ids = library.ids
        self.codes = np.array([shape_code(k, library.cls_of(k)) for k in self.ids]) \
            if self.ids else np.zeros((0, CODE_DIM))
        self.id_class = np.array([library.cls_of(k) for k in self.ids])
        self.states = [N.init_object_noise(rng, p, o.cls, self.classes) for o in objects]
        self.world = [o.world_vertices() for o in objects]
        self.meshes = [(o.t + o.model.mesh_vertices @ (o.R * o.s).T, o.model.mesh_faces,
                        o.model.closed) for o in objects]
        self.detected = np.zeros(len(objects), int)
        self.visible = np.zeros(len(objects), int)

    def frame(self, index: int, time: float, T_wc: np.ndarray) -> tuple[dict, Visibility]:
        """One frame's JSON and its visibility."""
        T_cw = np.linalg.inv(T_wc)
        c = self.cam
        geo = [self._geometry(i, T_cw) for i in range(len(self.objects))]
        boxes = np.array([g[0] if g is not None else np.full(4, np.nan) for g in geo])
        vis = frame_visibility(self.meshes, c.K, T_cw, c.width, c.height, boxes.reshape(-1, 4))
        dets = []
        for i in range(len(self.objects)):
            N.step_flip(self.rng, self.p, self.states[i])
            d = self._true(i, geo[i], T_cw, vis)
            if d is not None:
                dets.append(d)
                self.detected[i] += 1
        dets += self._false_positives(T_cw, vis)
        dets.sort(key=lambda d: -d["score"])
        frame = {"index": index, "time": round(float(time), 6), "width": c.width,
                 "height": c.height, "K": c.K.tolist(), "camera_to_world": T_wc.tolist(),
                 "detections": dets}
        return frame, vis

    def _geometry(self, i: int, T_cw: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(amodal box (4,), centre (2,)) of object ``i``, or None when too near / behind."""
        X = self.world[i]
        if (X @ T_cw[2, :3] + T_cw[2, 3]).min() < MIN_DEPTH:
            return None
        uv = project_points(self.cam.K, T_cw, X)
        centre = project_points(self.cam.K, T_cw, self.objects[i].centre_world()[None])[0]
        return np.concatenate([uv.min(0), uv.max(0)]), centre

    def _detectable(self, i: int, geo, vis: Visibility) -> tuple | None:
        """(amodal box, centre, modal box, smallest modal side) of an object that can be
        detected in this frame (in front, visible enough, big enough), else None."""
        p, c = self.p, self.cam
        if geo is None or vis.visible[i] < p.min_visible:
            return None
        amodal, centre = geo
        modal = _intersect(vis.modal[i], np.clip(amodal, 0, [c.width, c.height] * 2))
        side = min(modal[2] - modal[0], modal[3] - modal[1])
        if not side >= p.min_box * c.width:
            return None
        return amodal, centre, modal, side

    def _true(self, i: int, geo, T_cw: np.ndarray, vis: Visibility) -> dict | None:
        found = self._detectable(i, geo, vis)
        if found is None:
            return None
        self.visible[i] += 1
        amodal, centre, modal, side = found
        occ, trunc = float(vis.occlusion[i]), float(vis.truncation[i])
        keep = N.detect_probability(self.p, occ, trunc, side, self.cam.width, self.states[i])
        if self.rng.random() >= keep:
            return None
        return self._predict(i, T_cw, amodal, modal, centre, occ, trunc, side)

    def _predict(self, i, T_cw, amodal, modal, centre, occ, trunc, side) -> dict:
        p, c, rng, obj, state = self.p, self.cam, self.rng, self.objects[i], self.states[i]
        gain = 1.0 + p.difficulty_gain * (occ + trunc)
        box = N.jitter_box(rng, p, amodal if self.box_kind == "amodal" else modal, gain,
                           c.width, state)
        if self.box_kind == "modal":
            box = _clip_box(box, modal, c.width, c.height)
        ctr = N.jitter_centre(rng, p, centre, amodal, gain, state)
        confused = bool(rng.random() < p.confusion_rate * (1 + occ))
        cls = state.confuser if confused else obj.cls
        R = N.predict_rotation(rng, p, T_cw[:3, :3] @ obj.R, gain, state)
        s = N.predict_scale(rng, p, obj.s, state)
        code = obj.model.code + p.code_sigma * rng.standard_normal(len(obj.model.code))
        score = N.true_score(rng, p, occ, trunc, side, c.width, confused)
        return _det_json(cls, score, box, ctr, R, s, code, self._retrieve(code, cls), i)

    def _retrieve(self, code: np.ndarray, cls: str) -> str | None:
        """The library model nearest to ``code`` among those of class ``cls``."""
        if not self.ids:
            return None
        mask = self.id_class == cls
        pool = np.flatnonzero(mask) if mask.any() else np.arange(len(self.ids))
        d = np.linalg.norm(self.codes[pool] - code, axis=1)
        return self.ids[int(pool[np.argmin(d)])]

    def _false_positives(self, T_cw: np.ndarray, vis: Visibility) -> list[dict]:
        rng = self.rng_fp
        out = []
        for _ in range(rng.poisson(self.p.fp_rate) if self.p.fp_rate > 0 else 0):
            box = self._fp_box(rng, vis)
            cls = self.classes[int(rng.integers(len(self.classes)))]
            size = box[2:] - box[:2]
            ctr = (box[:2] + box[2:]) / 2 + rng.normal(0, 0.05, 2) * size
            R = T_cw[:3, :3] @ upright(rng.uniform(-np.pi, np.pi)) @ \
                N.small_rotation(rng, 10.0)
            mean, rel = class_size(cls)
            s = np.linalg.norm(mean) * np.exp(rng.normal(0, rel, 3))
            code = class_prototype(cls) + rng.normal(0, 0.15, CODE_DIM)
            out.append(_det_json(cls, N.false_score(rng), box, ctr, R, s, code,
                                 self._retrieve(code, cls), None))
        return out

    def _fp_box(self, rng: np.random.Generator, vis: Visibility) -> np.ndarray:
        """A false box: near a visible object (a ghost), or anywhere."""
        c = self.cam
        seen = np.flatnonzero(vis.visible > 0.1) if len(vis.visible) else []
        if len(seen) and rng.random() < GHOST_SHARE:
            b = vis.modal[int(seen[int(rng.integers(len(seen)))])]
            size = (b[2:] - b[:2]) * np.exp(rng.normal(0, 0.3, 2))
            mid = (b[:2] + b[2:]) / 2 + rng.normal(0, 0.3, 2) * (b[2:] - b[:2])
        else:
            size = c.width * np.exp(rng.uniform(np.log(0.05), np.log(0.5))) * \
                np.array([1.0, np.exp(rng.normal(0, 0.4))])
            mid = rng.uniform([0, 0], [c.width, c.height])
        size = np.clip(size, 8.0, [0.9 * c.width, 0.9 * c.height])
        lo = np.clip(mid - size / 2, 0, [c.width, c.height] - size)
        return np.concatenate([lo, lo + size])

    def stats(self) -> list[dict]:
        """Per object: frames where it could be detected, frames where it was."""
        return [{"n_visible": int(a), "n_detected": int(b)}
                for a, b in zip(self.visible, self.detected)]


def _intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(4,) intersection of two boxes (may be empty: x1 < x0)."""
    return np.array([max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])])


def _clip_box(box: np.ndarray, fallback: np.ndarray, width: int, height: int) -> np.ndarray:
    out = np.clip(box, 0, [width, height, width, height])
    if out[2] - out[0] < 2 or out[3] - out[1] < 2:
        return fallback.copy()
    return out


def _det_json(cls: str, score: float, box, centre, R, s, code, cad_id: str | None,
              track: int | None) -> dict:
    d = {"class": cls, "score": round(float(score), 4), "box": [float(v) for v in box],
         "center": [float(v) for v in centre], "rotation": matrix_to_quat(R).tolist(),
         "scale": [float(v) for v in s], "shape_code": np.round(code, 4).tolist()}
    if cad_id is not None:
        d["cad_id"] = cad_id
    if track is not None:
        d["track_id"] = track
    return d


def scene_json(scene: str, objects: list[SynthObject], stats: list[dict] | None = None) -> dict:
    """scene.json document of the ground truth (``t`` is the CAD origin).

    Besides the standard keys, each object has ``id`` (its ``track_id``), ``support``,
    ``wall`` and, with ``stats``, ``n_visible`` / ``n_detected`` frames.
    """
    out = []
    for i, o in enumerate(objects):
        obj = {"id": i, "class": o.cls, "cad_id": o.cad_id, "symmetry": o.symmetry,
               "t": o.t.tolist(), "q": matrix_to_quat(o.R).tolist(), "s": o.s.tolist(),
               "support": o.support, "wall": o.wall}
        if stats:
            obj.update(stats[i])
        out.append(obj)
    return {"format": "vid2cad-scene", "version": 1, "scene": scene, "objects": out}
