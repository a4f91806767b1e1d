"""Per-image camera-frame CAD predictions (ROCA, SPARC, ...) -> detections.json.

Single-image CAD networks predict, per image, a class, a score, a box and a camera-frame pose
``x_cam = t + R diag(s) v`` of a retrieved CAD. This module reads such predictions (the layout
of docs/own_network.md, JSON or CSV), attaches each image's camera, and writes what
``vid2cad-fg solve`` reads: ``rotation`` = ``R`` (CAD -> camera, docs/formats.md), ``scale`` = ``s``,
``center`` = the projection of the object's box centre ``t + R diag(s) c`` (``c`` the CAD's
box centre, ``cad_center``, default the CAD origin), ``box``, ``class``, ``score``, ``cad_id``.
The camera-frame depth is not kept: the multi-view solve finds it.
"""

from __future__ import annotations

import csv
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import quat_to_matrix
from .json_io import MISSING, Checker, key_path, read_json
from .poses import (
    check_rigid,
    parse_intrinsics,
    pose_source_kind,
    read_colmap,
    read_matrix,
    read_tum,
)

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FORMAT = "vid2cad-camera-frame"
CSV_REQUIRED = ("frame", "class", "score", "x0", "y0", "x1", "y1", "tx", "ty", "tz", "qw", "qx",
                "qy", "qz", "sx", "sy", "sz")
CSV_OPTIONAL = ("cad_id", "time", "track_id", "cx", "cy", "cz")
TUM_TOLERANCE = 0.02     # seconds between a frame's time and its TUM pose


@dataclass
class Prediction:
    """One camera-frame prediction; ``where`` is its location in the input for messages."""

    cls: str
    score: float
    box: np.ndarray
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    where: str
    cad_id: str | None = None
    cad_center: np.ndarray | None = None
    track_id: int | str | None = None


@dataclass
class ImagePredictions:
    """One image: its key (image name or index), camera if given, and predictions."""

    index: int
    where: str
    image: str | None = None
    time: float | None = None
    width: int | None = None
    height: int | None = None
    K: np.ndarray | None = None
    camera_to_world: np.ndarray | None = None
    predictions: list[Prediction] = field(default_factory=list)


@dataclass
class CameraFrameFile:
    """A whole predictions file."""

    file: Path
    frames: list[ImagePredictions]
    scene: str | None = None
    boxes: str = "modal"


def load_camera_frame(path: str | Path) -> CameraFrameFile:
    """Read a camera-frame predictions file: ``.csv`` by suffix, else JSON.

    Raises:
        InputError: any broken rule of docs/own_network.md, naming file, path and expectation.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return _read_csv(path)
    return _read_json(path)


# --- JSON ------------------------------------------------------------------------------------

def _read_json(path: Path) -> CameraFrameFile:
    ck = Checker(path, logger)
    doc = ck.obj(read_json(path), "$", f"a {FORMAT} JSON object")
    if doc.get("format", MISSING) != FORMAT:
        ck.fail("format", f"'{FORMAT}'", doc.get("format", MISSING))
    version = doc.get("version", MISSING)
    if isinstance(version, bool) or version != 1:
        ck.fail("version", "version 1", version)
    boxes = doc.get("boxes", "modal")
    if boxes not in ("modal", "amodal"):
        ck.fail("boxes", "'modal' or 'amodal'", boxes)
    top = _camera_keys(ck, doc, "")
    items = ck.array(doc.get("frames", MISSING), "frames", "a list of frames", min_len=1)
    frames = [_json_frame(ck, f, key_path("frames", i), i, top) for i, f in enumerate(items)]
    scene = doc.get("scene")
    return CameraFrameFile(path, frames, scene if isinstance(scene, str) else None, boxes)


def _camera_keys(ck: Checker, d: dict, path: str) -> dict:
    """``width``, ``height``, ``K``, ``camera_to_world`` where present."""
    out = {}
    for key in ("width", "height"):
        if d.get(key) is not None:
            out[key] = ck.integer(d[key], key_path(path, key), minimum=1)
    if d.get("K") is not None:
        out["K"] = ck.matrix(d["K"], key_path(path, "K"), 3, 3)
    if d.get("camera_to_world") is not None:
        out["camera_to_world"] = ck.matrix(d["camera_to_world"], key_path(path, "camera_to_world"),
                                           4, 4)
    return out


def _json_frame(ck: Checker, value: object, path: str, pos: int, top: dict) -> ImagePredictions:
    d = ck.obj(value, path, "a frame object")
    index = ck.integer(d["index"], key_path(path, "index")) if d.get("index") is not None else pos
    frame = ImagePredictions(index, path, **{**top, **_camera_keys(ck, d, path)})
    if d.get("image") is not None:
        frame.image = ck.string(d["image"], key_path(path, "image"), "an image name")
    if d.get("time") is not None:
        frame.time = ck.number(d["time"], key_path(path, "time"))
    preds = ck.array(d.get("predictions", MISSING), key_path(path, "predictions"),
                     "a list of predictions")
    frame.predictions = [_json_prediction(ck, p, key_path(key_path(path, "predictions"), j))
                         for j, p in enumerate(preds)]
    return frame


def _json_prediction(ck: Checker, value: object, path: str) -> Prediction:
    d = ck.obj(value, path, "a prediction object")
    get = {k: d.get(k, MISSING) for k in ("class", "score", "box", "t", "q", "s")}
    p = Prediction(
        cls=ck.string(get["class"], key_path(path, "class"), "a non-empty class string"),
        score=ck.number(get["score"], key_path(path, "score"), 0.0, 1.0, "a number in [0, 1]"),
        box=ck.vector(get["box"], key_path(path, "box"), 4),
        t=ck.vector(get["t"], key_path(path, "t"), 3), q=ck.vector(get["q"], key_path(path, "q"), 4),
        s=ck.vector(get["s"], key_path(path, "s"), 3, positive=True), where=path)
    if d.get("cad_id") is not None:
        p.cad_id = ck.string(d["cad_id"], key_path(path, "cad_id"), "a CAD id string")
    if d.get("cad_center") is not None:
        p.cad_center = ck.vector(d["cad_center"], key_path(path, "cad_center"), 3)
    if d.get("track_id") is not None:
        p.track_id = d["track_id"]
    _check_prediction(p, ck.file)
    return p


def _check_prediction(p: Prediction, file: str) -> None:
    """Box order and a non-zero quaternion (the Checker has the rest)."""
    x0, y0, x1, y1 = p.box
    if not (x0 < x1 and y0 < y1):
        raise InputError(file, f"{p.where}.box", "a box [x0, y0, x1, y1] with x0 < x1 and "
                         "y0 < y1", p.box.tolist())
    if np.linalg.norm(p.q) < 1e-8:
        raise InputError(file, f"{p.where}.q", "a non-zero quaternion [w, x, y, z]",
                         p.q.tolist())


# --- CSV -------------------------------------------------------------------------------------

def _read_csv(path: Path) -> CameraFrameFile:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "$", "a readable UTF-8 CSV file", str(exc)) from None
    reader = csv.DictReader(io.StringIO(text))
    missing = [c for c in CSV_REQUIRED if c not in (reader.fieldnames or [])]
    if missing:
        raise InputError(path, "line 1", f"a header with the columns {', '.join(CSV_REQUIRED)}",
                         f"missing {', '.join(missing)}")
    frames: dict[str, ImagePredictions] = {}
    for n, row in enumerate(reader, 2):
        key = (row["frame"] or "").strip()
        if not key:
            raise InputError(path, f"line {n}.frame", "an image name or frame index", row["frame"])
        frame = frames.setdefault(key, _csv_frame(key, len(frames), n, row, path))
        frame.predictions.append(_csv_prediction(row, n, path))
    if not frames:
        raise InputError(path, "$", "at least one prediction row")
    return CameraFrameFile(path, list(frames.values()))


def _csv_frame(key: str, pos: int, n: int, row: dict, path: Path) -> ImagePredictions:
    frame = ImagePredictions(int(key) if key.isdigit() else pos, f"line {n}")
    if not key.isdigit():
        frame.image = key
    if row.get("time"):
        frame.time = _csv_numbers(row, ("time",), n, path)[0]
    return frame


def _csv_numbers(row: dict, cols: tuple[str, ...], n: int, path: Path) -> np.ndarray:
    out = []
    for c in cols:
        try:
            v = float(row[c])
        except (TypeError, ValueError):
            raise InputError(path, f"line {n}.{c}", "a finite number", row.get(c)) from None
        if not np.isfinite(v):
            raise InputError(path, f"line {n}.{c}", "a finite number", row[c])
        out.append(v)
    return np.array(out)


def _csv_prediction(row: dict, n: int, path: Path) -> Prediction:
    def num(cols: tuple[str, ...]) -> np.ndarray:
        return _csv_numbers(row, cols, n, path)

    score, s = num(("score",))[0], num(("sx", "sy", "sz"))
    if not 0.0 <= score <= 1.0:
        raise InputError(path, f"line {n}.score", "a number in [0, 1]", row["score"])
    if np.any(s <= 0):
        raise InputError(path, f"line {n}.sx", "positive scales sx, sy, sz", s.tolist())
    if not (row["class"] or "").strip():
        raise InputError(path, f"line {n}.class", "a non-empty class string", row["class"])
    p = Prediction(row["class"].strip(), float(score), num(("x0", "y0", "x1", "y1")),
                   num(("tx", "ty", "tz")), num(("qw", "qx", "qy", "qz")), s, f"line {n}",
                   cad_id=(row.get("cad_id") or "").strip() or None,
                   track_id=(row.get("track_id") or "").strip() or None)
    if all(row.get(c) for c in ("cx", "cy", "cz")):
        p.cad_center = num(("cx", "cy", "cz"))
    _check_prediction(p, str(path))
    return p


# --- cameras ---------------------------------------------------------------------------------

def attach_cameras(preds: CameraFrameFile, poses: str | Path | None = None,
                   intrinsics: str | Path | None = None,
                   size: tuple[int, int] | None = None) -> None:
    """Fill each frame's ``camera_to_world``, ``K``, ``width``, ``height`` where missing.

    ``poses``: a folder of ``<image stem or index>.txt`` 4x4 camera-to-world matrices
    (ScanNet ``pose/``), a TUM trajectory (by frame ``time``) or a COLMAP text model (by
    image name; it also gives K and size). ``intrinsics``: ``fx,fy,cx,cy`` or a matrix file.

    Raises:
        InputError: a frame left without pose, K or size, or a bad pose source.
    """
    lookup = _pose_lookup(Path(poses)) if poses is not None else None
    K = parse_intrinsics(intrinsics) if intrinsics is not None else None
    for frame in preds.frames:
        if lookup is not None and frame.camera_to_world is None:
            lookup(frame, preds.file)
        if frame.K is None:
            frame.K = K
        if frame.width is None and size is not None:
            frame.width, frame.height = size
        _require_camera(frame, preds.file)


def _require_camera(frame: ImagePredictions, file: Path) -> None:
    for key, flag in (("camera_to_world", "--poses"), ("K", "--intrinsics"),
                      ("width", "--size")):
        if getattr(frame, key) is None:
            raise InputError(file, frame.where, f"a frame {key} (in the file, or give {flag})")


def _pose_lookup(path: Path):
    """A function filling one frame's camera from ``path`` (see :func:`attach_cameras`)."""
    if path.is_dir() and not (path / "images.txt").is_file():
        return lambda frame, file: _pose_from_folder(path, frame)
    kind, where = pose_source_kind(path)
    if kind == "colmap":
        model = read_colmap(where)
        return lambda frame, file: _pose_from_colmap(model, frame, file)
    traj = read_tum(where)
    return lambda frame, file: _pose_from_tum(traj, frame, file)


def _frame_key(frame: ImagePredictions) -> str:
    return Path(frame.image).stem if frame.image else str(frame.index)


def _pose_from_folder(folder: Path, frame: ImagePredictions) -> None:
    file = folder / f"{_frame_key(frame)}.txt"
    if not file.is_file():
        raise InputError(file, "$", f"a 4x4 camera-to-world pose for {frame.where}",
                         "no such file")
    frame.camera_to_world = check_rigid(read_matrix(file, ((4, 4),)), file)


def _pose_from_colmap(model, frame: ImagePredictions, file: Path) -> None:
    im = model.find(frame.image or "")
    if im is None:
        raise InputError(model.images_file, "$", f"an image named {frame.image!r} "
                         f"({file}: {frame.where})")
    frame.camera_to_world = im.camera_to_world
    frame.K = frame.K if frame.K is not None else im.K
    if frame.width is None:
        frame.width, frame.height = im.width, im.height


def _pose_from_tum(traj, frame: ImagePredictions, file: Path) -> None:
    if frame.time is None:
        raise InputError(file, frame.where, "a frame time (to find its pose in the TUM "
                         "trajectory)")
    frame.camera_to_world = traj.camera_to_world[traj.nearest(frame.time, TUM_TOLERANCE,
                                                              frame.where)]


# --- detections.json -------------------------------------------------------------------------

def detection_of(p: Prediction, K: np.ndarray, file: Path) -> dict:
    """One detections.json detection of a camera-frame prediction (see the module doc)."""
    R = quat_to_matrix(p.q)
    c = np.zeros(3) if p.cad_center is None else p.cad_center
    X = p.t + R @ (p.s * c)
    if X[2] <= 1e-9:
        raise InputError(file, f"{p.where}.t", "an object in front of the camera (z > 0 in "
                         "the OpenCV camera frame)", p.t.tolist())
    uv = (K @ X)[:2] / (K @ X)[2]
    det = {"class": p.cls, "score": p.score, "box": p.box.tolist(), "center": uv.tolist(),
           "rotation": (p.q / np.linalg.norm(p.q)).tolist(), "scale": p.s.tolist()}
    if p.cad_id is not None:
        det["cad_id"] = p.cad_id
    if p.track_id is not None:
        det["track_id"] = p.track_id
    return det


def to_detections(preds: CameraFrameFile, scene: str | None = None) -> dict:
    """The detections.json document (frames need cameras: :func:`attach_cameras`)."""
    frames = []
    for f in preds.frames:
        out = {"index": f.index, "width": f.width, "height": f.height,
               "K": np.asarray(f.K, float).tolist(),
               "camera_to_world": np.asarray(f.camera_to_world, float).tolist(),
               "detections": [detection_of(p, f.K, preds.file) for p in f.predictions]}
        if f.image is not None:
            out["image"] = f.image
        if f.time is not None:
            out["time"] = f.time
        frames.append(out)
    doc = {"format": "vid2cad-detections", "version": 1, "boxes": preds.boxes, "frames": frames}
    if scene or preds.scene:
        doc["scene"] = scene or preds.scene
    return doc


__all__ = ["CSV_OPTIONAL", "CSV_REQUIRED", "FORMAT", "CameraFrameFile", "ImagePredictions",
           "Prediction", "attach_cameras", "detection_of", "load_camera_frame", "to_detections"]
