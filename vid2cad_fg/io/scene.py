"""Reader and writer of ``scene.json`` (ground truth) and ``alignments.json`` (prediction).

Both formats share one object schema (docs/formats.md): a prediction file is a valid ground-truth
file, ``score`` is optional in either. Object keys other than the standard ones are kept in
:attr:`ObjectPose.extra` and written back verbatim.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..core.geometry import matrix_to_quat
from ..core.types import ObjectPose, Scene
from .json_io import MISSING, Checker, key_path, read_json, to_jsonable_tree, write_json_atomic

__all__ = ["SCENE_KINDS", "load_scene", "parse_scene", "scene_to_json", "write_scene"]

logger = logging.getLogger(__name__)

SCENE_KINDS = ("vid2cad-scene", "vid2cad-alignments")
VERSION = 1
TOP_KEYS = frozenset({"format", "version", "scene", "objects",
                      "config", "solver", "dropped",    # what solve adds
                      "cameras"})                       # ... with cameras.refine
OBJECT_KEYS = ("id", "class", "cad_id", "symmetry", "score", "t", "q", "s")


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene.json or alignments.json.

    Raises:
        InputError: unreadable file, not JSON, or any rule of docs/formats.md broken.
    """
    path = Path(path)
    scene = parse_scene(read_json(path), file=str(path))
    scene.source = path.resolve()
    return scene


def parse_scene(doc: dict, file: str = "<input>") -> Scene:
    """Validate an already-parsed scene / alignments document and convert it to a Scene.

    Raises:
        InputError: any rule of docs/formats.md broken.
    """
    ck = Checker(file, logger)
    doc = ck.obj(doc, "$", "a JSON object (a vid2cad-scene or vid2cad-alignments document)")
    kind = doc.get("format", MISSING)
    if kind not in SCENE_KINDS:
        ck.fail("format", "'vid2cad-scene' or 'vid2cad-alignments'", kind)
    version = doc.get("version", MISSING)
    if isinstance(version, bool) or version != VERSION:
        ck.fail("version", f"version {VERSION}", version)
    ck.warn_unknown(doc, TOP_KEYS, "")
    name = doc.get("scene")
    if name is not None:
        ck.string(name, "scene", "a string (the scene name)")
    items = ck.array(doc.get("objects", MISSING), "objects", "a list of objects")
    objects = [_object(ck, item, key_path("objects", i)) for i, item in enumerate(items)]
    return Scene(objects=objects, scene=name, kind=kind)


def _object(ck: Checker, value: object, path: str) -> ObjectPose:
    """One ``objects[i]``: class, t, q, s required; symmetry, cad_id, id, score optional."""
    d = ck.obj(value, path, "an object pose")
    cls = ck.string(d.get("class", MISSING), key_path(path, "class"), "a non-empty class string")
    t = ck.vector(d.get("t", MISSING), key_path(path, "t"), 3)
    r = ck.rotation(d.get("q", MISSING), key_path(path, "q"))
    q = matrix_to_quat(r) if r.shape == (3, 3) else r
    s = ck.vector(d.get("s", MISSING), key_path(path, "s"), 3, positive=True)
    pose = ObjectPose(cls=cls, t=t, q=q, s=s)
    pose.symmetry = ck.symmetry(d.get("symmetry"), key_path(path, "symmetry"))
    if d.get("cad_id") is not None:
        pose.cad_id = ck.string(d["cad_id"], key_path(path, "cad_id"), "a CAD id string")
    if d.get("id") is not None:
        pose.id = _object_id(ck, d["id"], key_path(path, "id"))
    if d.get("score") is not None:
        pose.score = ck.number(d["score"], key_path(path, "score"), 0.0, 1.0,
                               "a score: a number in [0, 1]")
    pose.extra = {k: v for k, v in d.items() if k not in OBJECT_KEYS}
    return pose


def _object_id(ck: Checker, value: object, path: str) -> int | str:
    """An integer or a non-empty string."""
    if isinstance(value, str):
        return ck.string(value, path, "an object id: an integer or a non-empty string")
    return ck.integer(value, path, what="an object id: an integer or a non-empty string")


def scene_to_json(scene: Scene, kind: str = "vid2cad-alignments",
                  extra_top: dict | None = None) -> dict:
    """The JSON document (plain dicts / lists / floats) of ``scene`` as format ``kind``.

    ``extra_top`` adds top-level keys (it may not override format, version or objects).
    Each object's ``extra`` keys follow the standard ones verbatim (standard keys win).

    Raises:
        ValueError: unknown ``kind`` or a reserved key in ``extra_top``.
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"kind must be one of {SCENE_KINDS}, got {kind!r}")
    reserved = {"format", "version", "objects"} & set(extra_top or {})
    if reserved:
        raise ValueError(f"extra_top may not set {sorted(reserved)}")
    doc: dict = {"format": kind, "version": VERSION}
    if scene.scene is not None:
        doc["scene"] = scene.scene
    doc.update(to_jsonable_tree(extra_top or {}))
    doc["objects"] = [_object_to_json(obj) for obj in scene.objects]
    return doc


def _object_to_json(obj: ObjectPose) -> dict:
    """One object as a JSON dict: id, class, cad_id, symmetry, score, t, q, s, then extra."""
    out: dict = {}
    if obj.id is not None:
        out["id"] = to_jsonable_tree(obj.id)
    out["class"] = obj.cls
    if obj.cad_id is not None:
        out["cad_id"] = obj.cad_id
    out["symmetry"] = obj.symmetry
    if obj.score is not None:
        out["score"] = float(obj.score)
    q = np.asarray(obj.q, dtype=float)
    out["t"] = np.asarray(obj.t, dtype=float).tolist()
    out["q"] = (q / np.linalg.norm(q)).tolist()
    out["s"] = np.asarray(obj.s, dtype=float).tolist()
    for k, v in obj.extra.items():
        if k not in out:
            out[k] = to_jsonable_tree(v)
    return out


def write_scene(path: str | Path, scene: Scene, kind: str = "vid2cad-alignments",
                extra_top: dict | None = None) -> Path:
    """Write ``scene`` as a ``kind`` document to ``path`` atomically; returns the path."""
    return write_json_atomic(path, scene_to_json(scene, kind, extra_top))
