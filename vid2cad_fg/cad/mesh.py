"""CAD meshes reduced to what the solver needs: a box and a few hull vertices.

A model is kept in its canonical frame (the file's frame, docs/formats.md). Its *box* is the
axis-aligned bounding box of all vertices; the vertex set used for box reprojection is a
deterministic farthest-point subset of the convex hull that always contains the six
axis-extreme vertices, so the subset's box equals the mesh's box.

Only vertices are read: OBJ files by a plain ``v`` line reader (any byte encoding: comments
and material names in latin-1 are fine), other formats through trimesh. The box and the hull
subset are cached in memory and on disk (:func:`cache_dir`), keyed by the file's content.
"""

from __future__ import annotations

import hashlib
import io
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.config import defaults
from ..core.errors import CadError

if TYPE_CHECKING:
    from ..core.types import CadModelRef

SUPPORTED_TYPES = ("obj", "ply", "off", "glb", "gltf", "stl")
MAX_COORD = 1e6
"""Largest vertex coordinate (CAD units) accepted; beyond it qhull and the box term overflow."""
CACHE_ENV = "VID2CAD_FG_CACHE"
"""Environment variable naming the on-disk cache folder (``off``: no disk cache)."""
CACHE_VERSION = 1
"""Bumped whenever the hull subset changes, so old cache entries are not reused."""
VERTEX_COUNT = defaults("cad")["vertex_count"]
"""Hull vertices kept by default: configs/default.yaml's ``cad.vertex_count``."""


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


def _cad_error(path: Path, reason: str) -> CadError:
    """CadError ``"<path>: <reason>"`` that also carries ``reason`` alone (for messages that
    name the JSON path instead of the file)."""
    exc = CadError(f"{path}: {reason}")
    exc.reason = reason
    return exc


def _read_points(data: bytes, file_type: str, path: Path) -> np.ndarray:
    """(N, 3) finite vertices of a mesh file's bytes (scenes concatenated), or CadError."""
    try:
        points = _obj_vertices(data) if file_type == "obj" else _trimesh_vertices(data, file_type)
    except Exception as exc:  # noqa: BLE001 -- trimesh's loaders raise anything on bad bytes
        msg = " ".join(str(exc).split()) or type(exc).__name__
        raise _cad_error(path, f"cannot read CAD model: {msg[:200]}") from None
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) == 0:
        raise _cad_error(path, "CAD model has no vertices")
    if np.abs(points).max() > MAX_COORD:
        raise _cad_error(path, f"CAD model has coordinates beyond +-{MAX_COORD:g}")
    return points


def _obj_vertices(data: bytes) -> np.ndarray:
    """(N, 3) the ``v x y z [w | r g b]`` lines of an OBJ file, in file order."""
    rows = [line[2:] for line in data.split(b"\n") if line[:2] in (b"v ", b"v\t")]
    if not rows:
        return np.empty((0, 3))
    values = np.array(b" ".join(rows).decode("latin-1").split(), dtype=np.float64)
    if values.size == 3 * len(rows):
        return values.reshape(-1, 3)
    return np.array([row.split()[:3] for row in rows], dtype=np.float64).reshape(-1, 3)


def _trimesh_vertices(data: bytes, file_type: str) -> np.ndarray:
    """(N, 3) vertices of a non-OBJ mesh file through trimesh."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type=file_type, force="mesh", process=False,
                        skip_materials=True)
    return np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)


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


def load_cad(path: str | Path, vertex_count: int = VERTEX_COUNT) -> CadModel:
    """Load a mesh (obj, ply, off, glb, ...) into a :class:`CadModel`.

    The box is that of all vertices; ``vertices`` holds at most ``vertex_count`` (>= 6) hull
    vertices. Results are cached by file content and ``vertex_count``, in memory and in
    :func:`cache_dir` when there is one. Unreadable or empty files, and coordinates beyond
    :data:`MAX_COORD`, raise :class:`CadError`.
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
        raise _cad_error(path, f"cannot read CAD model: {exc.strerror or exc}") from None
    key = (hashlib.sha256(data).hexdigest(), vertex_count)
    cached = _CACHE.get(key)
    if cached is None:
        cached = _CACHE[key] = _disk_cached(key, path) or _computed(key, data, file_type, path)
    return cached if cached.source == path else replace(cached, source=path)


def _computed(key: tuple[str, int], data: bytes, file_type: str, path: Path) -> CadModel:
    """The model of a file's bytes, computed (and stored in the disk cache)."""
    points = _read_points(data, file_type, path)
    model = _model(points, farthest_point_subset(hull_vertices(points), key[1]), path)
    folder = cache_dir()
    if folder is not None:
        _store(folder / _cache_name(key), model)
    return model


def cache_dir() -> Path | None:
    """The on-disk CAD cache folder: ``$VID2CAD_FG_CACHE`` (``off``: none), else
    ``$XDG_CACHE_HOME/vid2cad-fg/cad`` or ``~/.cache/vid2cad-fg/cad``."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "off", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "vid2cad-fg" / "cad"


def _cache_name(key: tuple[str, int]) -> str:
    return f"{key[0]}-{key[1]}-v{CACHE_VERSION}.npz"


def _disk_cached(key: tuple[str, int], path: Path) -> CadModel | None:
    """The cached model of ``key`` from the disk cache, or None (absent, unreadable, bad)."""
    folder = cache_dir()
    if folder is None:
        return None
    try:
        with np.load(folder / _cache_name(key), allow_pickle=False) as z:
            verts, lo, hi = z["vertices"], z["box_min"], z["box_max"]
    except (OSError, ValueError, KeyError, EOFError):
        return None
    ok = verts.ndim == 2 and verts.shape[1] == 3 and lo.shape == hi.shape == (3,)
    if not ok or not all(np.all(np.isfinite(a)) for a in (verts, lo, hi)):
        return None
    return CadModel(_frozen(verts), _frozen((lo + hi) / 2.0), _frozen(lo), _frozen(hi), path)


def _store(file: Path, model: CadModel) -> None:
    """Write ``model`` to ``file`` atomically; a cache that cannot be written is skipped."""
    tmp = file.with_name(f".{file.name}.{os.getpid()}.tmp")
    try:
        file.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            np.savez(fh, vertices=model.vertices, box_min=model.box_min, box_max=model.box_max)
        os.replace(tmp, file)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass


def canonical_box() -> CadModel:
    """The unit-diagonal cube centred at the origin: 8 corners at ``+-1 / (2 sqrt 3)``."""
    h = 1.0 / (2.0 * np.sqrt(3.0))
    corners = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    return _model(corners, corners, None)


def clear_cache() -> None:
    """Forget every cached model."""
    _CACHE.clear()


def model_for(ref: CadModelRef | None,
              vertex_count: int = VERTEX_COUNT) -> tuple[CadModel, str]:
    """Geometry and symmetry label of a ``cad_models`` entry: its mesh when it has a path,
    else the canonical unit-diagonal box; ``(canonical box, "none")`` without an entry."""
    if ref is None:
        return canonical_box(), "none"
    model = load_cad(ref.path, vertex_count) if ref.path is not None else canonical_box()
    return model, ref.symmetry
