"""Parser and validator of ``detections.json`` (docs/formats.md, version 1).

Every rule of docs/formats.md is checked; a bad value raises :class:`InputError` naming the file,
the JSON path (``frames[12].detections[3].box``) and what was expected. Unknown keys are
ignored with one logged warning per key name. Optional keys given as ``null`` count as absent.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..geometry import is_rotation, quat_to_matrix
from .json_io import MISSING, Checker, key_path, read_json
from .types import BOX_KINDS, CadModelRef, Camera, Detection, DetectionSet, Frame

__all__ = ["load_detections", "parse_detections"]

logger = logging.getLogger(__name__)

FORMAT = "vid2cad-detections"
VERSION = 1
POSE_TOL = 1e-4
"""A pose is rigid when its rotation block passes ``is_rotation`` at this tolerance."""
MODAL_SLACK_PX = 1.0
"""A modal box may reach this far (pixels) outside the image before it is an error."""

TOP_KEYS = frozenset({"format", "version", "scene", "boxes", "cad_models", "frames",
                      "solver_config"})
CAD_KEYS = frozenset({"id", "class", "path", "symmetry", "code"})
FRAME_KEYS = frozenset({"index", "time", "image", "width", "height", "K", "camera_to_world",
                        "world_to_camera", "detections"})
DETECTION_KEYS = frozenset({"class", "score", "box", "center", "rotation", "scale",
                            "shape_code", "cad_id", "track_id", "mask"})


def load_detections(path: str | Path) -> DetectionSet:
    """Read and validate the detections.json at ``path``; CAD paths resolve against its folder.

    Raises:
        InputError: unreadable file, not JSON, or any rule of docs/formats.md broken.
    """
    path = Path(path)
    ds = parse_detections(read_json(path), file=str(path), base_dir=path.parent)
    ds.source = path.resolve()
    return ds


def parse_detections(doc: dict, file: str = "<input>",
                     base_dir: Path | None = None) -> DetectionSet:
    """Validate an already-parsed detections document and convert it to a DetectionSet.

    Args:
        doc: the JSON document (a dict).
        file: name used in error messages.
        base_dir: folder that ``cad_models[].path`` is relative to (default: the working dir).

    Raises:
        InputError: any rule of docs/formats.md broken.
    """
    ck = Checker(file, logger)
    doc = ck.obj(doc, "$", "a JSON object (a vid2cad-detections document)")
    _check_header(ck, doc)
    ck.warn_unknown(doc, TOP_KEYS, "")
    boxes = doc.get("boxes")
    if boxes is None:
        boxes = "amodal"
    elif boxes not in BOX_KINDS:
        ck.fail("boxes", "one of 'amodal', 'modal'", boxes)
    scene = doc.get("scene")
    if scene is not None:
        ck.string(scene, "scene", "a string (the scene name)")
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    cads = _cad_models(ck, doc.get("cad_models"), base)
    frames = _frames(ck, doc.get("frames", MISSING), boxes)
    solver_config = doc.get("solver_config", {})
    ck.obj(solver_config, "solver_config", "a JSON object of configuration overrides")
    return DetectionSet(frames=frames, boxes=boxes, scene=scene, cad_models=cads,
                        solver_config=solver_config)


def _check_header(ck: Checker, doc: dict) -> None:
    """``format`` must be vid2cad-detections and ``version`` 1."""
    if doc.get("format", MISSING) != FORMAT:
        ck.fail("format", f"'{FORMAT}'", doc.get("format", MISSING))
    version = doc.get("version", MISSING)
    if isinstance(version, bool) or version != VERSION:
        ck.fail("version", f"version {VERSION}", version)


# --- cad_models ------------------------------------------------------------------------------

def load_cad_models(path: str | Path) -> list[CadModelRef]:
    """Read a cad_models.json (a JSON list of ``cad_models`` entries, paths relative to it).

    Raises:
        InputError: unreadable file, not JSON, a bad entry or a missing mesh file.
    """
    path = Path(path)
    return _cad_models(Checker(str(path), logger), read_json(path), path.parent)


def _cad_models(ck: Checker, value: object, base: Path) -> list[CadModelRef]:
    """``cad_models``: optional list of unique-id model entries."""
    if value is None:
        return []
    items = ck.array(value, "cad_models", "a list of CAD model entries")
    models, seen = [], set()
    for i, item in enumerate(items):
        model = _cad_model(ck, item, key_path("cad_models", i), base)
        if model.id in seen:
            ck.fail(key_path(key_path("cad_models", i), "id"), "a unique CAD model id "
                    "(already used by an earlier entry)", model.id)
        seen.add(model.id)
        models.append(model)
    return models


def _cad_model(ck: Checker, value: object, path: str, base: Path) -> CadModelRef:
    """One ``cad_models[i]`` entry; ``path`` must name an existing file."""
    d = ck.obj(value, path, "a CAD model object")
    ck.warn_unknown(d, CAD_KEYS, path)
    mid = ck.string(d.get("id", MISSING), key_path(path, "id"), "a non-empty string id")
    cls = ck.string(d.get("class", MISSING), key_path(path, "class"), "a non-empty class string")
    file = None
    if d.get("path") is not None:
        file = _existing_file(ck, d["path"], key_path(path, "path"), base)
    symmetry = ck.symmetry(d.get("symmetry"), key_path(path, "symmetry"))
    code = None
    if d.get("code") is not None:
        code = ck.vector(d["code"], key_path(path, "code"))
    return CadModelRef(id=mid, cls=cls, path=file, symmetry=symmetry, code=code)


def _existing_file(ck: Checker, value: object, path: str, base: Path) -> Path:
    """A path string, relative to ``base``, of an existing file; returned absolute."""
    rel = ck.string(value, path, "a path string of an existing file")
    full = (base / rel).resolve()
    if not full.is_file():
        ck.fail(path, f"an existing file (looked for {full})", rel)
    return full


# --- frames ----------------------------------------------------------------------------------

def _frames(ck: Checker, value: object, boxes: str) -> list[Frame]:
    """``frames``: non-empty list, unique integer ``index``, non-decreasing ``time``."""
    items = ck.array(value, "frames", "a non-empty list of frames", min_len=1)
    frames: list[Frame] = []
    seen: set[int] = set()
    last: float | None = None  # latest time seen so far
    for i, item in enumerate(items):
        path = key_path("frames", i)
        frame = _frame(ck, item, path, i, boxes)
        if frame.index in seen:
            ck.fail(key_path(path, "index"), "a unique frame index (already used by an "
                    "earlier frame)", frame.index)
        if frame.time is not None:
            if last is not None and frame.time < last:
                ck.fail(key_path(path, "time"), f"a time >= {last} (frames in temporal "
                        "order)", frame.time)
            last = frame.time
        seen.add(frame.index)
        frames.append(frame)
    return frames


def _frame(ck: Checker, value: object, path: str, position: int, boxes: str) -> Frame:
    """One ``frames[i]``: camera, optional index (default: its position), time, image."""
    d = ck.obj(value, path, "a frame object")
    ck.warn_unknown(d, FRAME_KEYS, path)
    index = position
    if d.get("index") is not None:
        index = ck.integer(d["index"], key_path(path, "index"), what="an integer frame index")
    time = None
    if d.get("time") is not None:
        time = ck.number(d["time"], key_path(path, "time"), what="a finite number (seconds)")
    image = None
    if d.get("image") is not None:
        image = ck.string(d["image"], key_path(path, "image"), "a string (image path)")
    camera = _camera(ck, d, path)
    dets = _detections(ck, d.get("detections"), key_path(path, "detections"), camera, boxes)
    return Frame(index=index, camera=camera, detections=dets, time=time, image=image)


def _camera(ck: Checker, d: dict, path: str) -> Camera:
    """K, width, height and exactly one of camera_to_world / world_to_camera."""
    K = _intrinsics(ck, d.get("K", MISSING), key_path(path, "K"))
    width = ck.integer(d.get("width", MISSING), key_path(path, "width"), minimum=1,
                       what="a positive integer width (pixels)")
    height = ck.integer(d.get("height", MISSING), key_path(path, "height"), minimum=1,
                        what="a positive integer height (pixels)")
    c2w, w2c = d.get("camera_to_world"), d.get("world_to_camera")
    if (c2w is None) == (w2c is None):
        ck.fail(key_path(path, "camera_to_world"), "exactly one of 'camera_to_world' or "
                "'world_to_camera'", "both" if c2w is not None else "neither")
    if c2w is not None:
        w2c = rigid_inverse(_rigid(ck, c2w, key_path(path, "camera_to_world")))
    else:
        w2c = _rigid(ck, w2c, key_path(path, "world_to_camera"))
    return Camera(K=K, width=width, height=height, world_to_camera=w2c)


def _intrinsics(ck: Checker, value: object, path: str) -> np.ndarray:
    """(3, 3) finite K with last row [0, 0, 1] and positive focal lengths."""
    K = ck.matrix(value, path, 3, 3, "a 3x3 intrinsics matrix of finite numbers")
    if not np.array_equal(K[2], [0.0, 0.0, 1.0]):
        ck.fail(path, "a 3x3 intrinsics matrix with last row [0, 0, 1]", value)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        ck.fail(path, "positive focal lengths K[0][0] and K[1][1]", value)
    return K


def _rigid(ck: Checker, value: object, path: str) -> np.ndarray:
    """(4, 4) finite rigid transform: rotation block proper, last row [0, 0, 0, 1]."""
    T = ck.matrix(value, path, 4, 4, "a rigid 4x4 transform of finite numbers")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=1e-9):
        ck.fail(path, "a rigid 4x4 transform with last row [0, 0, 0, 1]", value)
    if not is_rotation(T[:3, :3], POSE_TOL):
        ck.fail(path, f"a rigid 4x4 transform (R R^T = I and det R = +1 within {POSE_TOL:g})",
                value)
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """(4, 4) inverse of a rigid (4, 4) transform, in closed form ``[R^T | -R^T t]``."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


# --- detections ------------------------------------------------------------------------------

def _detections(ck: Checker, value: object, path: str, camera: Camera,
                boxes: str) -> list[Detection]:
    """``frames[i].detections``: optional list (default empty)."""
    if value is None:
        return []
    items = ck.array(value, path, "a list of detections")
    return [_detection(ck, item, key_path(path, j), camera, boxes) for j, item in enumerate(items)]


def _detection(ck: Checker, value: object, path: str, camera: Camera, boxes: str) -> Detection:
    """One detection: class, score, box required; the rest optional."""
    d = ck.obj(value, path, "a detection object")
    ck.warn_unknown(d, DETECTION_KEYS, path)
    cls = ck.string(d.get("class", MISSING), key_path(path, "class"), "a non-empty class string")
    score = ck.number(d.get("score", MISSING), key_path(path, "score"), 0.0, 1.0,
                      "a score: a number in [0, 1]")
    box = _box(ck, d.get("box", MISSING), key_path(path, "box"), camera, boxes)
    center = (box[:2] + box[2:]) / 2.0
    if d.get("center") is not None:
        center = ck.vector(d["center"], key_path(path, "center"), 2)
    det = Detection(cls=cls, score=score, box=box, center=center)
    _detection_optionals(ck, d, path, det)
    return det


def _detection_optionals(ck: Checker, d: dict, path: str, det: Detection) -> None:
    """Fill rotation, scale, shape_code, cad_id, track_id of ``det``; check ``mask``."""
    if d.get("rotation") is not None:
        r = ck.rotation(d["rotation"], key_path(path, "rotation"))
        det.rotation = quat_to_matrix(r) if r.shape == (4,) else r
    if d.get("scale") is not None:
        det.scale = ck.vector(d["scale"], key_path(path, "scale"), 3, positive=True)
    if d.get("shape_code") is not None:
        det.shape_code = ck.vector(d["shape_code"], key_path(path, "shape_code"))
    if d.get("cad_id") is not None:
        det.cad_id = ck.string(d["cad_id"], key_path(path, "cad_id"), "a CAD id string")
    if d.get("track_id") is not None:
        det.track_id = _track_id(ck, d["track_id"], key_path(path, "track_id"))
    if d.get("mask") is not None:
        _rle_mask(ck, d["mask"], key_path(path, "mask"))


def _box(ck: Checker, value: object, path: str, camera: Camera, boxes: str) -> np.ndarray:
    """(4,) ``[x0, y0, x1, y1]`` with x0 < x1, y0 < y1; a modal box lies inside the image."""
    box = ck.vector(value, path, 4, what="a box [x0, y0, x1, y1] of 4 finite numbers")
    if not (box[0] < box[2] and box[1] < box[3]):
        ck.fail(path, "a box [x0, y0, x1, y1] with x0 < x1 and y0 < y1", value)
    s = MODAL_SLACK_PX
    inside = (box[0] >= -s and box[1] >= -s and box[2] <= camera.width + s
              and box[3] <= camera.height + s)
    if boxes == "modal" and not inside:
        ck.fail(path, f"a modal box inside the {camera.width}x{camera.height} image "
                "(boxes is 'modal')", value)
    return box


def _track_id(ck: Checker, value: object, path: str) -> int | str:
    """An integer or a non-empty string."""
    if isinstance(value, str):
        return ck.string(value, path, "a track id: an integer or a non-empty string")
    return ck.integer(value, path, what="a track id: an integer or a non-empty string")


def _rle_mask(ck: Checker, value: object, path: str) -> None:
    """A COCO RLE: ``{"size": [h, w], "counts": str | list[int]}`` (checked, then unused)."""
    expected = 'a COCO RLE mask {"size": [h, w], "counts": ...}'
    d = ck.obj(value, path, expected)
    size = ck.array(d.get("size", MISSING), key_path(path, "size"), expected, min_len=2)
    if len(size) != 2:
        ck.fail(key_path(path, "size"), expected, size)
    for k, v in enumerate(size):
        ck.integer(v, key_path(key_path(path, "size"), k), minimum=0, what=expected)
    counts = d.get("counts", MISSING)
    if not isinstance(counts, str):
        for k, v in enumerate(ck.array(counts, key_path(path, "counts"), expected)):
            ck.integer(v, key_path(key_path(path, "counts"), k), minimum=0, what=expected)
