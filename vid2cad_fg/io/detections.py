"""Parser and validator of ``detections.json`` (docs/formats.md, version 1).

Every rule of docs/formats.md is checked; a bad value raises :class:`InputError` naming the file,
the JSON path (``frames[12].detections[3].box``) and what was expected. Unknown keys are
ignored with one logged warning per key name. Optional keys given as ``null`` count as absent.
"""

from __future__ import annotations

import logging
import os
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import is_rotation, quat_to_matrix, rigid_inverse
from ..core.types import BOX_KINDS, CadModelRef, Camera, Detection, DetectionSet, Frame
from .json_io import MISSING, Checker, key_path, read_json
from .plain_detections import plain_detections

__all__ = ["load_detections", "parse_detections", "parse_frame", "parse_header"]

logger = logging.getLogger(__name__)

FORMAT = "vid2cad-detections"
VERSION = 1
POSE_TOL = 1e-4
"""A pose is rigid when its rotation block passes ``is_rotation`` at this tolerance."""
MODAL_SLACK_PX = 1.0
"""A modal box may reach this far (pixels) outside the image before it is an error."""

# Physical ranges, checked here so that nothing absurd reaches the solver (issue 20: a
# principal point at -1e6 px put objects 1.4 km away, 1 px images or a 1e-9 px box made
# "converged" nonsense, 1e308 widths and focal lengths of 1e-308 broke the initialisation).
IMAGE_PX = (16, 65536)
"""Smallest and largest image width / height (pixels)."""
FOCAL_RANGE = (0.05, 100.0)
"""Focal lengths, in multiples of the larger image side (fields of view ~169 to ~0.6 deg)."""
PRINCIPAL_REACH = 0.5
"""The principal point lies within this fraction of the image side outside the image."""
BOX_REACH = 10.0
"""Box corners and centres lie within this many image sides outside the image (amodal boxes
of near objects reach outside it, not kilometres)."""
MIN_BOX_PX = 1.0
"""Smallest box width and height (pixels)."""
SCALE_RANGE = (1e-3, 1e3)
"""Predicted scales (the CAD's scale factors)."""
MAX_COORD_M = 1e5
"""Largest camera position coordinate (metres)."""
MAX_TIME_S = 1e10
"""Largest magnitude of a frame time (seconds)."""
MAX_CAD_BYTES = 256 << 20
"""Largest CAD file (bytes) a detections.json may name."""

TOP_KEYS = frozenset({"format", "version", "scene", "boxes", "cad_models", "frames",
                      "solver_config"})
CAD_KEYS = frozenset({"id", "class", "path", "symmetry", "code"})
FRAME_KEYS = frozenset({"index", "time", "image", "width", "height", "K", "camera_to_world",
                        "world_to_camera", "detections"})
DETECTION_KEYS = frozenset({"class", "score", "box", "center", "rotation", "scale",
                            "shape_code", "cad_id", "track_id", "mask"})
PLAIN_LIMITS = {"BOX_REACH": BOX_REACH, "MIN_BOX_PX": MIN_BOX_PX,
                "MODAL_SLACK_PX": MODAL_SLACK_PX, "SCALE_RANGE": SCALE_RANGE}
"""The rules :func:`.plain_detections.plain_detections` checks a frame's detections by."""


def load_detections(path: str | Path, cad_roots: Sequence[str | Path] = ()) -> DetectionSet:
    """Read and validate the detections.json at ``path``; CAD paths resolve against its folder
    and must stay under it or under one of ``cad_roots`` (folders the user names).

    Raises:
        InputError: unreadable file, not JSON, or any rule of docs/formats.md broken.
    """
    return detections_at(read_json(path), path, cad_roots)


def detections_at(doc: dict, path: str | Path,
                  cad_roots: Sequence[str | Path] = ()) -> DetectionSet:
    """The DetectionSet of a detections.json document that is (or is about to be) the file at
    ``path``: exactly what :func:`load_detections` reads from it, without reading it (``doc``
    in plain JSON types; CAD paths resolve against the file's folder).

    Raises:
        InputError: any rule of docs/formats.md broken.
    """
    path = Path(path)
    ds = parse_detections(doc, file=str(path), base_dir=path.parent, cad_roots=cad_roots)
    ds.source = path.resolve()
    return ds


def parse_detections(doc: dict, file: str = "<input>", base_dir: Path | None = None,
                     cad_roots: Sequence[str | Path] = ()) -> DetectionSet:
    """Validate an already-parsed detections document and convert it to a DetectionSet.

    Args:
        doc: the JSON document (a dict).
        file: name used in error messages.
        base_dir: folder that ``cad_models[].path`` is relative to (default: the working dir).
        cad_roots: further folders CAD files may lie under (besides ``base_dir``).

    Raises:
        InputError: any rule of docs/formats.md broken.
    """
    with np.errstate(over="ignore", invalid="ignore"):   # huge values fail the checks below
        return _parse(Checker(file, logger), doc, base_dir, cad_roots)


def parse_header(doc: dict, file: str = "<input>", base_dir: Path | None = None,
                 cad_roots: Sequence[str | Path] = ()) -> DetectionSet:
    """Validate a detections document without ``frames`` (format, version, scene, boxes,
    cad_models, solver_config) by the rules of the file; a DetectionSet with no frames.

    Raises:
        InputError: a rule broken, or a ``frames`` key present (frames come one at a time).
    """
    ck = Checker(file, logger)
    with np.errstate(over="ignore", invalid="ignore"):
        doc = ck.obj(doc, "$", "a JSON object (a vid2cad-detections header)")
        if "frames" in doc:
            ck.fail("frames", "a header without 'frames' (they come one at a time)", "frames")
        return _parse(ck, doc, base_dir, cad_roots, with_frames=False)


def parse_frame(value: object, position: int, boxes: str = "amodal",
                file: str = "<input>") -> Frame:
    """Validate one element of ``frames`` as the file parser does, at JSON path
    ``frames[position]`` (its ``index`` defaults to ``position``); ``boxes`` is the header's.

    Raises:
        InputError: a rule of docs/formats.md broken, naming ``frames[position]...``.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _frame(Checker(file, logger), value, key_path("frames", position), position,
                      boxes)


def _parse(ck: Checker, doc: dict, base_dir: Path | None,
           cad_roots: Sequence[str | Path], with_frames: bool = True) -> DetectionSet:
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
    roots = CadRoots(base, tuple(Path(r).resolve() for r in (base, *cad_roots)))
    cads = _cad_models(ck, doc.get("cad_models"), roots)
    frames = _frames(ck, doc.get("frames", MISSING), boxes) if with_frames else []
    solver_config = _solver_config(ck, doc.get("solver_config"))
    return DetectionSet(frames=frames, boxes=boxes, scene=scene, cad_models=cads,
                        solver_config=solver_config)


def _solver_config(ck: Checker, value: object) -> dict:
    """``solver_config``: optional (null = absent) recommended configuration overrides, which
    may only touch the keys of :data:`vid2cad_fg.core.config_schema.RECOMMENDABLE`, in range."""
    from ..core.config import check_recommendation
    from ..core.errors import ConfigError

    if value is None:
        return {}
    ck.obj(value, "solver_config", "a JSON object of configuration overrides")
    try:
        check_recommendation(value)
    except ConfigError as exc:
        ck.fail("solver_config", f"configuration overrides a detector may recommend: {exc}")
    return value


def _check_header(ck: Checker, doc: dict) -> None:
    """``format`` must be vid2cad-detections and ``version`` 1."""
    if doc.get("format", MISSING) != FORMAT:
        ck.fail("format", f"'{FORMAT}'", doc.get("format", MISSING))
    version = doc.get("version", MISSING)
    if isinstance(version, bool) or version != VERSION:
        ck.fail("version", f"version {VERSION}", version)


# --- cad_models ------------------------------------------------------------------------------

def load_cad_models(path: str | Path, cad_roots: Sequence[str | Path] = ()) -> list[CadModelRef]:
    """Read a cad_models.json (a JSON list of ``cad_models`` entries, paths relative to it and
    confined to its folder or one of ``cad_roots``).

    Raises:
        InputError: unreadable file, not JSON, a bad entry or a missing mesh file.
    """
    path = Path(path)
    roots = CadRoots(path.parent, tuple(Path(r).resolve() for r in (path.parent, *cad_roots)))
    return _cad_models(Checker(str(path), logger), read_json(path), roots)


def relocated_cad_list(path: str | Path, out_dir: str | Path) -> list[dict]:
    """The entries of the cad_models.json at ``path`` with each ``path`` rewritten relative to
    ``out_dir``, so that a detections.json written there names the same files. The entries are
    otherwise as read: they are validated when the detections are parsed.

    Raises:
        InputError: unreadable file, not JSON, not a list, or an entry that is not an object.
    """
    path, out_dir = Path(path), Path(out_dir)
    entries = read_json(path)
    if not isinstance(entries, list):
        raise InputError(path, "$", "a list of cad_models entries")
    out = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise InputError(path, f"[{i}]", "a cad_models entry object", entry)
        entry = dict(entry)
        if isinstance(entry.get("path"), str):
            entry["path"] = os.path.relpath(path.parent.resolve() / entry["path"],
                                            out_dir.resolve())
        out.append(entry)
    return out


@dataclass(frozen=True)
class CadRoots:
    """Where CAD paths start (``base``) and the resolved folders they must stay under."""

    base: Path
    allowed: tuple[Path, ...]


def _cad_models(ck: Checker, value: object, base: CadRoots) -> list[CadModelRef]:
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


def _cad_model(ck: Checker, value: object, path: str, base: CadRoots) -> CadModelRef:
    """One ``cad_models[i]`` entry; ``path`` must name an existing file."""
    d = ck.obj(value, path, "a CAD model object")
    ck.warn_unknown(d, CAD_KEYS, path)
    mid = ck.string(d.get("id", MISSING), key_path(path, "id"), "a non-empty string id")
    cls = ck.string(d.get("class", MISSING), key_path(path, "class"), "a non-empty class string")
    file = None
    if d.get("path") is not None:
        file = _cad_file(ck, d["path"], key_path(path, "path"), base)
    symmetry = ck.symmetry(d.get("symmetry"), key_path(path, "symmetry"))
    code = None
    if d.get("code") is not None:
        code = ck.vector(d["code"], key_path(path, "code"))
    return CadModelRef(id=mid, cls=cls, path=file, symmetry=symmetry, code=code)


def _cad_file(ck: Checker, value: object, path: str, roots: CadRoots) -> Path:
    """A path string, relative to the input's folder, of a regular file of at most
    :data:`MAX_CAD_BYTES` under an allowed folder; returned resolved.

    A path that leaves the allowed folders gets one error whether or not it exists, and no
    message names the resolved location (a detections.json must not probe the machine).
    """
    rel = ck.string(value, path, "a path string of an existing file")
    if "\x00" in rel:
        ck.fail(path, "a path string of an existing file (no NUL character)", rel)
    full = (roots.base / rel).resolve()
    if not any(full.is_relative_to(root) for root in roots.allowed):
        ck.fail(path, "a CAD file under the input file's folder or a --cad-root folder", rel)
    try:
        st = full.stat()
    except OSError:
        st = None
    if st is None or not stat.S_ISREG(st.st_mode):
        ck.fail(path, "an existing file (a regular file, relative to the input file's folder)",
                rel)
    if st.st_size > MAX_CAD_BYTES:
        ck.fail(path, f"a CAD file of at most {MAX_CAD_BYTES >> 20} MiB", rel)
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
        time = ck.number(d["time"], key_path(path, "time"), -MAX_TIME_S, MAX_TIME_S,
                         what=f"a number of seconds within +-{MAX_TIME_S:g}")
    image = None
    if d.get("image") is not None:
        image = ck.string(d["image"], key_path(path, "image"), "a string (image path)")
    camera = _camera(ck, d, path)
    dets = _detections(ck, d.get("detections"), key_path(path, "detections"), camera, boxes)
    return Frame(index=index, camera=camera, detections=dets, time=time, image=image)


def _camera(ck: Checker, d: dict, path: str) -> Camera:
    """K, width, height and exactly one of camera_to_world / world_to_camera."""
    K = _intrinsics(ck, d.get("K", MISSING), key_path(path, "K"))
    lo, hi = IMAGE_PX
    width = ck.integer(d.get("width", MISSING), key_path(path, "width"), lo,
                       f"a positive integer width of {lo}-{hi} pixels", hi)
    height = ck.integer(d.get("height", MISSING), key_path(path, "height"), lo,
                        f"a positive integer height of {lo}-{hi} pixels", hi)
    _check_intrinsics_range(ck, K, key_path(path, "K"), width, height)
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
    if K[2].tolist() != [0.0, 0.0, 1.0]:                  # np.array_equal, for 3 floats
        ck.fail(path, "a 3x3 intrinsics matrix with last row [0, 0, 1]", value)
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        ck.fail(path, "positive focal lengths K[0][0] and K[1][1]", value)
    return K


def _check_intrinsics_range(ck: Checker, K: np.ndarray, path: str, width: int,
                            height: int) -> None:
    """Focal lengths within :data:`FOCAL_RANGE` of the larger image side, skew below the
    focal length, principal point within :data:`PRINCIPAL_REACH` of the image."""
    side = max(width, height)
    lo, hi = FOCAL_RANGE[0] * side, FOCAL_RANGE[1] * side
    for r in (0, 1):
        if not lo <= K[r, r] <= hi:
            ck.fail(f"{path}[{r}][{r}]", f"a focal length of {lo:g}-{hi:g} px ("
                    f"{FOCAL_RANGE[0]:g}-{FOCAL_RANGE[1]:g} x the {side} px image side)",
                    float(K[r, r]))
    if abs(K[0, 1]) > K[0, 0] or abs(K[1, 0]) > K[1, 1]:
        ck.fail(path, "a skew smaller than the focal length", K.tolist())
    for r, size in ((0, width), (1, height)):
        reach = PRINCIPAL_REACH * size
        if not -reach <= K[r, 2] <= size + reach:
            ck.fail(f"{path}[{r}][2]", f"a principal point within {reach:g} px of the "
                    f"{width}x{height} image", float(K[r, 2]))


def _rigid(ck: Checker, value: object, path: str) -> np.ndarray:
    """(4, 4) finite rigid transform: rotation block proper, last row [0, 0, 0, 1]."""
    T = ck.matrix(value, path, 4, 4, "a rigid 4x4 transform of finite numbers")
    if not np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() <= 1e-9:      # allclose, atol only
        ck.fail(path, "a rigid 4x4 transform with last row [0, 0, 0, 1]", value)
    if not _is_rotation(T[:3, :3], POSE_TOL):
        ck.fail(path, f"a rigid 4x4 transform (R R^T = I and det R = +1 within {POSE_TOL:g})",
                value)
    T[3] = (0.0, 0.0, 0.0, 1.0)
    if np.abs(T[:3, 3]).max() > MAX_COORD_M:
        ck.fail(path, f"a translation within +-{MAX_COORD_M:g} m", T[:3, 3].tolist())
    return T


def _is_rotation(R: np.ndarray, tol: float) -> bool:
    """:func:`~vid2cad_fg.core.geometry.is_rotation` of a finite (3, 3) ``R``, its
    determinant by cofactors in plain floats where that is further than 1e-9 from the
    tolerance's edge (LAPACK's and this one differ by rounding, ~1e-16), else LAPACK's."""
    if not np.abs(R @ R.T - np.eye(3)).max() < tol:
        return False
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    off = abs(a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g) - 1)
    if abs(off - tol) > 1e-9:
        return off < tol
    return is_rotation(R, tol)


# --- detections ------------------------------------------------------------------------------

def _detections(ck: Checker, value: object, path: str, camera: Camera,
                boxes: str) -> list[Detection]:
    """``frames[i].detections``: optional list (default empty)."""
    if value is None:
        return []
    items = ck.array(value, path, "a list of detections")
    plain = plain_detections(items, camera, boxes, DETECTION_KEYS, PLAIN_LIMITS)
    if plain is not None:                  # the usual frame, checked at once (same result)
        return plain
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
        if not _near_image(center, camera):
            ck.fail(key_path(path, "center"), f"a centre within {BOX_REACH:g} image sides "
                    "of the image", d["center"])
    det = Detection(cls=cls, score=score, box=box, center=center)
    _detection_optionals(ck, d, path, det)
    return det


def _detection_optionals(ck: Checker, d: dict, path: str, det: Detection) -> None:
    """Fill rotation, scale, shape_code, cad_id, track_id of ``det``; check ``mask``."""
    if d.get("rotation") is not None:
        r = ck.rotation(d["rotation"], key_path(path, "rotation"))
        det.rotation = quat_to_matrix(r) if r.shape == (4,) else r
    if d.get("scale") is not None:
        lo, hi = SCALE_RANGE
        det.scale = ck.vector(d["scale"], key_path(path, "scale"), 3, positive=True,
                              what=f"a list of 3 positive finite scales in [{lo:g}, {hi:g}]")
        if not np.all((det.scale >= lo) & (det.scale <= hi)):
            ck.fail(key_path(path, "scale"), f"a list of 3 positive scales in [{lo:g}, {hi:g}]",
                    d["scale"])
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
    if box[2] - box[0] < MIN_BOX_PX or box[3] - box[1] < MIN_BOX_PX:
        ck.fail(path, f"a box at least {MIN_BOX_PX:g} px wide and high", value)
    if not (_near_image(box[:2], camera) and _near_image(box[2:], camera)):
        ck.fail(path, f"a box within {BOX_REACH:g} image sides of the image", value)
    s = MODAL_SLACK_PX
    inside = (box[0] >= -s and box[1] >= -s and box[2] <= camera.width + s
              and box[3] <= camera.height + s)
    if boxes == "modal" and not inside:
        ck.fail(path, f"a modal box inside the {camera.width}x{camera.height} image "
                "(boxes is 'modal')", value)
    return box


def _near_image(point: np.ndarray, camera: Camera) -> bool:
    """Whether the (2,) pixel point lies within :data:`BOX_REACH` image sides of the image."""
    size = np.array([camera.width, camera.height], dtype=float)
    return bool(np.all((point >= -BOX_REACH * size) & (point <= (1 + BOX_REACH) * size)))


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
