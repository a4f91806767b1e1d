"""Scan2CAD ``full_annotations.json`` entries -> :class:`Scene` in the ScanNet scan frame.

Scan2CAD stores a scan pose ``M_scan = T R S`` (the entry's ``trs``) and, per aligned model,
``M_obj = T R S`` in the same annotation frame; the pose in the scan frame is
``inv(M_scan) · M_obj``. Its upper 3x3 ``S_scan^-1 R_scan^T R_obj S_obj`` is a rotation times a
per-axis scale exactly when the scan scale is uniform (Scan2CAD's is ``[1, 1, 1]`` in every entry
we have checked); the decomposition is verified numerically and an entry whose scan scale breaks
it is rejected rather than approximated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core.classes import benchmark_class
from ..core.errors import InputError
from ..core.geometry import matrix_to_quat, normalize_symmetry, project_orthonormal, quat_to_matrix
from ..core.types import ObjectPose, Scene

DECOMPOSE_TOL = 1e-6


def _vec(value: object, n: int, file: str, path: str, positive: bool = False) -> np.ndarray:
    """(n,) finite float64 array from a JSON list, or InputError."""
    what = f"a list of {n} finite {'positive ' if positive else ''}numbers"
    if not isinstance(value, list) or len(value) != n or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise InputError(file, path, what, value)
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        raise InputError(file, path, what, value)
    return arr


def _trs_matrix(trs: object, file: str, path: str) -> np.ndarray:
    """(4, 4) ``T · R · S`` of a Scan2CAD ``trs`` object (rotation wxyz)."""
    if not isinstance(trs, dict):
        raise InputError(file, path, "an object with translation, rotation, scale", trs)
    t = _vec(trs.get("translation"), 3, file, f"{path}.translation")
    q = _vec(trs.get("rotation"), 4, file, f"{path}.rotation")
    s = _vec(trs.get("scale"), 3, file, f"{path}.scale", positive=True)
    if np.linalg.norm(q) < 1e-8:
        raise InputError(file, f"{path}.rotation", "a non-zero quaternion [w, x, y, z]", q.tolist())
    M = np.eye(4)
    M[:3, :3] = quat_to_matrix(q) * s
    M[:3, 3] = t
    return M


def decompose_pose(M: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(4, 4) affine -> t (3,), q (4,), s (3,) and the residual ``max|R^T R - I|``.

    ``s`` are the column norms of the upper 3x3 ``A``, ``R = A / s``; the residual (plus 1 when
    ``det A <= 0``) says how far ``A`` is from an exact rotation times a diagonal.
    """
    A = M[:3, :3]
    s = np.linalg.norm(A, axis=0)
    R = A / s
    resid = float(np.abs(R.T @ R - np.eye(3)).max()) + (np.linalg.det(A) <= 0)
    return M[:3, 3].copy(), matrix_to_quat(project_orthonormal(R)), s, resid


def _object(model: object, inv_scan: np.ndarray, file: str,
            path: str) -> tuple[ObjectPose, float]:
    """One ``aligned_models[i]`` entry -> (ObjectPose in the scan frame, decomposition residual)."""
    if not isinstance(model, dict):
        raise InputError(file, path, "an aligned model object", model)
    catid, cid = model.get("catid_cad"), model.get("id_cad")
    if not isinstance(catid, (str, int)) or isinstance(catid, bool):
        raise InputError(file, f"{path}.catid_cad", "a ShapeNet synset id string", catid)
    if not isinstance(cid, str) or not cid:
        raise InputError(file, f"{path}.id_cad", "a ShapeNet model id string", cid)
    catid = str(catid).zfill(8)
    sym = normalize_symmetry(model.get("sym", "__SYM_NONE"))
    if sym is None:
        raise InputError(file, f"{path}.sym", "one of __SYM_NONE, __SYM_ROTATE_UP_2, "
                         "__SYM_ROTATE_UP_4, __SYM_ROTATE_UP_INF", model.get("sym"))
    t, q, s, resid = decompose_pose(inv_scan @ _trs_matrix(model.get("trs"), file, f"{path}.trs"))
    extra = {}
    for key in ("bbox", "center"):
        if key in model:
            extra[key] = _vec(model[key], 3, file, f"{path}.{key}", key == "bbox").tolist()
    obj = ObjectPose(cls=benchmark_class(catid), t=t, q=q, s=s, symmetry=sym,
                     cad_id=f"{catid}/{cid}", extra=extra)
    return obj, resid


def scan2cad_entry_to_scene(entry: dict, file: str = "<input>", json_path: str = "") -> Scene:
    """One Scan2CAD annotation entry -> Scene of its aligned models in the scan frame.

    Each object has ``x_scan = t + R diag(s) v`` for a CAD vertex ``v``, ``cls`` the benchmark
    class of ``catid_cad``, ``cad_id`` ``"catid/id"``, ``id`` its index and ``extra`` holding
    ``bbox`` (half-extents) and ``center`` when given. ``json_path`` prefixes error paths.
    """
    if not isinstance(entry, dict):
        raise InputError(file, json_path or "$", "a Scan2CAD annotation object", entry)
    p = json_path + "." if json_path else ""
    M_scan = _trs_matrix(entry.get("trs"), file, f"{p}trs")
    models = entry.get("aligned_models")
    if not isinstance(models, list):
        raise InputError(file, f"{p}aligned_models", "a list of aligned models", models)
    inv_scan = np.linalg.inv(M_scan)
    objects = []
    for i, m in enumerate(models):
        obj, resid = _object(m, inv_scan, file, f"{p}aligned_models[{i}]")
        if resid > DECOMPOSE_TOL:
            raise InputError(file, f"{p}trs.scale", "a scan scale that keeps every object pose "
                             "a rotation times per-axis scale (e.g. uniform)",
                             entry["trs"]["scale"])
        obj.id = i
        objects.append(obj)
    scene = entry.get("id_scan")
    return Scene(objects=objects, scene=scene if isinstance(scene, str) else None,
                 kind="vid2cad-scene")


def load_scan2cad_entry(path: str | Path, scene_id: str | None = None) -> Scene:
    """Read a file holding one Scan2CAD entry or a list of them (``full_annotations.json``).

    A list needs ``scene_id`` (matched against ``id_scan``) unless it has exactly one entry.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "$", "a readable UTF-8 JSON file", str(exc)) from None
    except json.JSONDecodeError as exc:
        raise InputError(path, "$", "valid JSON", str(exc)) from None
    if isinstance(data, dict):
        if scene_id is not None and data.get("id_scan") != scene_id:
            raise InputError(path, "id_scan", f"{scene_id!r}", data.get("id_scan"))
        return _with_source(scan2cad_entry_to_scene(data, str(path)), path)
    if not isinstance(data, list):
        raise InputError(path, "$", "a Scan2CAD entry or a list of entries", data)
    if scene_id is None:
        if len(data) != 1:
            raise InputError(path, "$", f"exactly one entry, or scene_id= (got {len(data)})")
        index = 0
    else:
        index = _find_entry(data, scene_id, path)
    return _with_source(scan2cad_entry_to_scene(data[index], str(path), f"[{index}]"), path)


def _find_entry(data: list, scene_id: str, path: Path) -> int:
    """Index of the entry whose ``id_scan`` is ``scene_id``, or InputError."""
    for i, entry in enumerate(data):
        if isinstance(entry, dict) and entry.get("id_scan") == scene_id:
            return i
    raise InputError(path, "$", f"an entry with id_scan {scene_id!r}")


def _with_source(scene: Scene, path: Path) -> Scene:
    scene.source = path
    return scene


__all__ = ["decompose_pose", "load_scan2cad_entry", "scan2cad_entry_to_scene"]
