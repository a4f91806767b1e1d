"""CAD meshes reduced to what the solver needs: a box and a few hull vertices.

A model is kept in its canonical frame (the file's frame, docs/formats.md). Its *box* is the
axis-aligned bounding box of all vertices; the vertex set used for box reprojection is a
deterministic farthest-point subset of the convex hull that always contains the six
axis-extreme vertices, so the subset's box equals the mesh's box.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import CadError

if TYPE_CHECKING:
    from ..io.types import CadModelRef

SUPPORTED_TYPES = ("obj", "ply", "off", "glb", "gltf", "stl")


@dataclass(frozen=True)
class CadModel:
    """A CAD model in its canonical frame.

    Attributes:
        vertices: (V, 3) float64 vertices used for box reprojection (read-only).
        box_center: (3,) centre of the axis-aligned bounding box of all mesh vertices.
        box_min, box_max: (3,) corners of that box.
        source: the file it came from, or None.
    """

    vertices: np.ndarray
    box_center: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    source: Path | None = None

    @property
    def half_extent(self) -> np.ndarray:
        """(3,) half side lengths of the box (Scan2CAD's ``bbox``)."""
        return (self.box_max - self.box_min) / 2.0


_CACHE: dict[tuple[str, int], CadModel] = {}


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _model(points: np.ndarray, vertices: np.ndarray, source: Path | None) -> CadModel:
    """CadModel from (N, 3) all points and (V, 3) chosen vertices."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return CadModel(_frozen(vertices), _frozen((lo + hi) / 2.0), _frozen(lo), _frozen(hi), source)


def _read_points(data: bytes, file_type: str, path: Path) -> np.ndarray:
    """(N, 3) finite vertices of a mesh file's bytes (scenes concatenated), or CadError."""
    import trimesh

    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh",
                            process=False, skip_materials=True)
        points = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    except Exception as exc:  # noqa: BLE001 -- trimesh's loaders raise anything on bad bytes
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise CadError(f"{path}: cannot read CAD model: {msg}") from None
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        raise CadError(f"{path}: CAD model has no vertices")
    return points


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """(H, 3) convex hull vertices of (N, 3) points (in input order); all points when qhull
    fails (flat, collinear or too few points)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        index = np.sort(ConvexHull(points).vertices)
    except (QhullError, ValueError):
        return points
    return points[index]


def farthest_point_subset(points: np.ndarray, count: int) -> np.ndarray:
    """(min(count, N), 3) subset of (N, 3) points: the 6 axis extremes, then farthest-first.

    Deterministic (ties go to the lowest index). ``count`` below the number of distinct
    extremes still returns all extremes, so the subset's box is the points' box.
    """
    extremes = [int(i) for k in range(3)
                for i in (np.argmin(points[:, k]), np.argmax(points[:, k]))]
    chosen = list(dict.fromkeys(extremes))
    dist = np.min(np.linalg.norm(points[:, None, :] - points[chosen][None], axis=2), axis=1)
    while len(chosen) < min(count, len(points)):
        i = int(np.argmax(dist))
        if dist[i] <= 0:
            break
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]


def load_cad(path: str | Path, vertex_count: int = 64) -> CadModel:
    """Load a mesh (obj, ply, off, glb, ...) into a :class:`CadModel`.

    The box is that of all vertices; ``vertices`` holds at most ``vertex_count`` (>= 6) hull
    vertices. Results are cached by file content and ``vertex_count``. Unreadable or empty
    files raise :class:`CadError`.
    """
    if vertex_count < 6:
        raise ValueError(f"vertex_count must be >= 6, got {vertex_count}")
    path = Path(path)
    file_type = path.suffix.lower().lstrip(".")
    if file_type not in SUPPORTED_TYPES:
        raise CadError(f"{path}: unsupported CAD file type {path.suffix or '(none)'!r}; "
                       f"expected one of {', '.join(SUPPORTED_TYPES)}")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CadError(f"{path}: cannot read CAD model: {exc.strerror or exc}") from None
    key = (hashlib.sha256(data).hexdigest(), vertex_count)
    cached = _CACHE.get(key)
    if cached is None:
        points = _read_points(data, file_type, path)
        subset = farthest_point_subset(hull_vertices(points), vertex_count)
        cached = _CACHE[key] = _model(points, subset, path)
    return cached if cached.source == path else replace(cached, source=path)


def canonical_box() -> CadModel:
    """The unit-diagonal cube centred at the origin: 8 corners at ``+-1 / (2 sqrt 3)``."""
    h = 1.0 / (2.0 * np.sqrt(3.0))
    corners = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    return _model(corners, corners, None)


def clear_cache() -> None:
    """Forget every cached model."""
    _CACHE.clear()


def model_for(ref: CadModelRef | None, vertex_count: int = 64) -> tuple[CadModel, str]:
    """Geometry and symmetry label of a ``cad_models`` entry: its mesh when it has a path,
    else the canonical unit-diagonal box; ``(canonical box, "none")`` without an entry."""
    if ref is None:
        return canonical_box(), "none"
    model = load_cad(ref.path, vertex_count) if ref.path is not None else canonical_box()
    return model, ref.symmetry
