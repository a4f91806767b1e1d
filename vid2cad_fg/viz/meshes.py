"""CAD meshes of solved objects, placed in the world (shared by ``overlay`` and ``export``).

An object's mesh is the file of its ``cad_id`` in a CAD library (``cad_models`` entries), in
the CAD's canonical frame; an object whose CAD has no file is drawn as the canonical box the
solver used for it (a unit-diagonal cube centred at the origin, docs/formats.md).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import CadError
from ..core.geometry import quat_to_matrix
from ..core.types import CadModelRef, ObjectPose

log = logging.getLogger(__name__)

PALETTE = np.array([  # RGB, one per object id (tab10, then tab10 darkened)
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
], dtype=np.uint8)
FEATURE_ANGLE = 10.0   # degrees: wireframes draw the edges where faces meet at more than this


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh.

    Attributes:
        vertices: (V, 3) float64.
        faces: (F, 3) int vertex indices.
        edges: (E, 2) int vertex indices of the unique edges (for wireframes).
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray


def colour(i: int) -> tuple[int, int, int]:
    """RGB colour of object number ``i`` (cycles through :data:`PALETTE`)."""
    c = PALETTE[i % len(PALETTE)]
    if (i // len(PALETTE)) % 2:
        c = (c * 0.6).astype(np.uint8)
    return int(c[0]), int(c[1]), int(c[2])


def canonical_box_mesh() -> Mesh:
    """The unit-diagonal cube centred at the origin (12 triangles, 12 edges)."""
    import trimesh

    box = trimesh.creation.box(extents=np.full(3, 1.0 / np.sqrt(3.0)))
    return _mesh(box)


def _mesh(tm) -> Mesh:
    """A :class:`Mesh` of a ``trimesh.Trimesh`` with its feature edges (:func:`feature_edges`)."""
    return Mesh(np.asarray(tm.vertices, dtype=float), np.asarray(tm.faces, dtype=np.int64),
                feature_edges(tm))


def feature_edges(tm, angle_deg: float = FEATURE_ANGLE) -> np.ndarray:
    """(E, 2) vertex indices of the edges worth drawing: those of one face only (borders) and
    those whose faces meet at more than ``angle_deg`` (normals compared up to sign, so the
    two sides of a double-sided ShapeNet panel count as one face and a box shows 12 edges)."""
    es, ef = np.asarray(tm.edges_sorted), np.asarray(tm.edges_face)
    if not len(es):
        return np.zeros((0, 2), dtype=np.int64)
    order = np.lexsort((es[:, 1], es[:, 0]))
    es, ef = es[order], ef[order]
    new = np.r_[True, np.any(es[1:] != es[:-1], axis=1)]
    starts = np.flatnonzero(new)
    normals = np.asarray(tm.face_normals)[ef]
    first = normals[starts][np.cumsum(new) - 1]
    agree = np.minimum.reduceat(np.abs(np.sum(normals * first, axis=1)), starts)
    single = np.diff(np.r_[starts, len(es)]) == 1
    keep = single | (agree < np.cos(np.radians(angle_deg)))
    return es[starts][keep].astype(np.int64)


def load_mesh(path: Path) -> Mesh:
    """The triangle mesh of a CAD file (scenes concatenated), in its canonical frame.

    Raises:
        CadError: the file cannot be read or has no faces.
    """
    import trimesh

    try:
        tm = trimesh.load(str(path), force="mesh", process=True, skip_materials=True)
    except Exception as exc:  # noqa: BLE001 -- trimesh's loaders raise anything on bad bytes
        raise CadError(f"{path}: cannot read CAD model: {exc}") from None
    if len(getattr(tm, "faces", [])) == 0:
        raise CadError(f"{path}: CAD model has no faces")
    return _mesh(tm)


class MeshLibrary:
    """The meshes of a CAD library by id; ids without a file give the canonical box."""

    def __init__(self, models: list[CadModelRef] | None = None):
        self._paths = {m.id: m.path for m in models or []}
        self._cache: dict[str, Mesh] = {}

    def has_file(self, cad_id: str | None) -> bool:
        """Whether ``cad_id`` has a mesh file (else it is drawn as the canonical box)."""
        return self._paths.get(cad_id) is not None

    def mesh(self, cad_id: str | None) -> Mesh:
        """The mesh of ``cad_id`` in its canonical frame."""
        key = cad_id if self.has_file(cad_id) else ""
        if key not in self._cache:
            self._cache[key] = load_mesh(self._paths[key]) if key else canonical_box_mesh()
        return self._cache[key]


def object_transform(obj: ObjectPose) -> np.ndarray:
    """(4, 4) CAD-to-world transform ``[R diag(s) | t]`` of an object (docs/formats.md)."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(obj.q) * np.asarray(obj.s, dtype=float)[None, :]
    T[:3, 3] = obj.t
    return T


def placed_vertices(obj: ObjectPose, mesh: Mesh) -> np.ndarray:
    """(V, 3) world vertices of ``mesh`` placed by the object's pose."""
    T = object_transform(obj)
    return mesh.vertices @ T[:3, :3].T + T[:3, 3]


def resolve_library(cads: Path | None, detections_models: list[CadModelRef] | None,
                    video: Path | None) -> tuple[MeshLibrary, str]:
    """The CAD library to draw with, and a one-line description of where it came from.

    In order: ``cads`` (a cad_models.json), the ``cad_models`` of the detections the objects
    were solved from, ``video/cad_models.json``; else none (every object is its canonical box).
    """
    from ..io.detections import load_cad_models

    if cads is not None:
        return MeshLibrary(load_cad_models(cads)), f"CAD library {cads}"
    if detections_models and any(m.path is not None for m in detections_models):
        return MeshLibrary(detections_models), "CAD library of the detections' cad_models"
    if video is not None and (Path(video) / "cad_models.json").is_file():
        path = Path(video) / "cad_models.json"
        return MeshLibrary(load_cad_models(path)), f"CAD library {path}"
    return MeshLibrary(), "no CAD meshes: objects drawn as their canonical boxes"
