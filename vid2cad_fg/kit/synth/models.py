"""The CAD models a synthetic video may use: the procedural library and / or a CAD index.

A :class:`SynthModel` holds two views of one model: the vertex set and box that the solver
uses (from :func:`vid2cad_fg.cad.load_cad` on the very file the detections reference, so the
synthetic boxes are exactly what the solver models), and a render mesh for the z-buffer
(the mesh itself, vertex-clustered when it has many triangles).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...cad.mesh import CadModel, canonical_box, load_cad
from ...core.errors import Vid2CadError
from ...core.geometry import normalize_symmetry
from . import cads

MAX_RENDER_FACES = 3000
"""Real meshes with more triangles are vertex-clustered before rendering."""
CLUSTER_CELL = 1.0 / 48
"""Cell of the vertex clustering, in units of the model's box diagonal."""


@dataclass(frozen=True)
class SynthModel:
    """One CAD model in its canonical frame.

    Attributes:
        id, cls, symmetry: as in ``cad_models``.
        code: (D,) shape code.
        cad: the solver's view (vertex set (V, 3), box centre / min / max (3,)).
        mesh_vertices: (Vr, 3) render mesh vertices; mesh_faces: (Fr, 3) its triangles.
        closed: whether the render mesh is closed and outward-facing (back faces culled).
        nominal: (3,) metric extents at the model's nominal size, or None (real models).
    """

    id: str
    cls: str
    symmetry: str
    code: np.ndarray
    cad: CadModel
    mesh_vertices: np.ndarray
    mesh_faces: np.ndarray
    closed: bool
    nominal: np.ndarray | None = None

    @property
    def extent(self) -> np.ndarray:
        """(3,) box side lengths in the canonical frame."""
        return self.cad.box_max - self.cad.box_min


class ModelLibrary:
    """The models of one video, loaded on first use.

    Attributes:
        entries: the ``cad_models`` entries of detections.json (JSON-ready dicts).
    """

    def __init__(self, entries: list[dict], loaders: dict):
        self.entries = entries
        self._loaders = loaders
        self._models: dict[str, SynthModel] = {}

    @property
    def ids(self) -> list[str]:
        """Every model id, in library order."""
        return list(self._loaders)

    def get(self, cad_id: str) -> SynthModel:
        """The model ``cad_id`` (loaded and cached on first use)."""
        if cad_id not in self._models:
            self._models[cad_id] = self._loaders[cad_id]()
        return self._models[cad_id]

    def cls_of(self, cad_id: str) -> str:
        """Class of a model without loading it."""
        return self._loaders[cad_id].cls

    def by_class(self, cls: str) -> list[str]:
        """Ids of the models of one class."""
        return [k for k in self._loaders if self.cls_of(k) == cls]

    @property
    def classes(self) -> list[str]:
        """Distinct classes, in library order."""
        return list(dict.fromkeys(self.cls_of(k) for k in self._loaders))

    def merged(self, other: ModelLibrary) -> ModelLibrary:
        """A library with the models of both (``self`` wins on equal ids)."""
        loaders = {**other._loaders, **self._loaders}
        ids = {e["id"] for e in self.entries}
        entries = self.entries + [e for e in other.entries if e["id"] not in ids]
        out = ModelLibrary(entries, loaders)
        out._models = {**other._models, **self._models}
        return out


class _Loader:
    """A deferred model load that knows its class."""

    def __init__(self, cls: str, fn):
        self.cls = cls
        self.fn = fn

    def __call__(self) -> SynthModel:
        return self.fn()


def procedural_library(out_dir: Path | None) -> ModelLibrary:
    """The procedural library, every model written to ``out_dir/cads`` (so that retrieval can
    go wrong); without ``out_dir`` every model is the canonical box and nothing is written."""
    ids = list(cads.MODELS)
    if out_dir is None:
        loaders = {k: _Loader(cads.MODELS[k][0], functools.partial(_box_model, k)) for k in ids}
        return ModelLibrary([], loaders)
    entries = cads.write_cad_library(Path(out_dir) / "cads")
    paths = {e["id"]: Path(out_dir) / e["path"] for e in entries}
    loaders = {k: _Loader(cads.MODELS[k][0], functools.partial(_procedural_model, k, paths[k]))
               for k in ids}
    return ModelLibrary(entries, loaders)


def _procedural_model(cad_id: str, path: Path) -> SynthModel:
    cls, symmetry = cads.MODELS[cad_id]
    mesh = cads.build_mesh(cad_id)
    return SynthModel(cad_id, cls, symmetry, cads.shape_code(cad_id, cls), load_cad(path),
                      np.asarray(mesh.vertices), np.asarray(mesh.faces), True,
                      cads.nominal_extents(cad_id))


def _box_model(cad_id: str) -> SynthModel:
    cls, symmetry = cads.MODELS[cad_id]
    box = canonical_box()
    v, f = _cube_mesh(box.box_min, box.box_max)
    return SynthModel(cad_id, cls, symmetry, cads.shape_code(cad_id, cls), box, v, f, True,
                      cads.nominal_extents(cad_id))


def _cube_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.creation.box(extents=hi - lo)
    return np.asarray(mesh.vertices) + (lo + hi) / 2, np.asarray(mesh.faces)


def index_library(index: Path, cad_ids: list[str] | None = None) -> ModelLibrary:
    """The models of a vid2cad-cad-index JSON, referenced by absolute path (never copied)."""
    index = Path(index)
    try:
        doc = json.loads(index.read_text(encoding="utf-8"))
        models = doc["models"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise Vid2CadError(f"{index}: not a readable CAD index ({exc})") from None
    entries, loaders = [], {}
    for e in models:
        if cad_ids and e["id"] not in cad_ids:
            continue
        path = (index.parent / e["path"]).resolve()
        symmetry = normalize_symmetry(e.get("symmetry")) or "none"
        code = cads.shape_code(e["id"], e["class"])
        entries.append({"id": e["id"], "class": e["class"], "symmetry": symmetry,
                        "path": str(path), "code": code.tolist()})
        loaders[e["id"]] = _Loader(e["class"], functools.partial(
            _real_model, e["id"], e["class"], symmetry, code, path))
    if not entries:
        raise Vid2CadError(f"{index}: no usable models in the CAD index")
    return ModelLibrary(entries, loaders)


def _real_model(cad_id: str, cls: str, symmetry: str, code: np.ndarray,
                path: Path) -> SynthModel:
    cad = load_cad(path)
    verts, faces = render_mesh(str(path))
    return SynthModel(cad_id, cls, symmetry, code, cad, verts, faces, False)


@functools.lru_cache(maxsize=64)
def render_mesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) vertices and (F, 3) triangles of a mesh file for rendering (decimated)."""
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    verts = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) > MAX_RENDER_FACES:
        verts, faces = cluster_vertices(verts, faces, CLUSTER_CELL)
    return verts, faces


def cluster_vertices(verts: np.ndarray, faces: np.ndarray,
                     cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: merge the (V, 3) vertices of each grid cell of side
    ``cell`` x box diagonal, drop collapsed and duplicate triangles of (F, 3)."""
    diag = np.linalg.norm(verts.max(0) - verts.min(0)) or 1.0
    keys = np.floor(verts / (cell * diag)).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n = inverse.max() + 1
    sums = np.zeros((n, 3))
    np.add.at(sums, inverse, verts)
    merged = sums / np.bincount(inverse, minlength=n)[:, None]
    f = inverse[faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    f = np.unique(np.sort(f[keep], axis=1), axis=0)
    return merged, f
