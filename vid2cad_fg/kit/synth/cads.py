"""The licence-clean procedural CAD library: models, symmetry labels, size priors, shape codes.

Every model is stored in the ShapeNet canonical frame: +y up, bounding-box diagonal 1, front
towards -z (as the real ShapeNetCore v2 ``model_normalized`` files, whose chair, sofa and bed
backs sit at +z; :data:`FRONT`), and the origin at the surface centroid, so the box centre is
off the origin as in ShapeNet (only along y for symmetric models, which keeps their symmetry
about the CAD's +y axis exact).
"""

from __future__ import annotations

import functools
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import trimesh

from ...core.classes import CLASS_SIZES, CODE_DIM  # re-exported: vocabulary
from . import shapes as S

FRONT = np.array([0.0, 0.0, -1.0])
"""(3,) direction the front of every model faces, CAD frame (backs go against walls)."""

# cad id -> (class, symmetry, builder in metres)
VARIANTS: dict[str, tuple[str, str, Callable[[], trimesh.Trimesh]]] = {
    "synth/bathtub_alcove": ("bathtub", "none", S.bathtub_alcove),
    "synth/bathtub_oval": ("bathtub", "rot2", S.bathtub_oval),
    "synth/bathtub_corner": ("bathtub", "none", S.bathtub_corner),
    "synth/bookshelf_tall": ("bookshelf", "none", S.bookshelf_tall),
    "synth/bookshelf_wide": ("bookshelf", "none", S.bookshelf_wide),
    "synth/bookshelf_narrow": ("bookshelf", "none", S.bookshelf_narrow),
    "synth/bookshelf_ladder": ("bookshelf", "none", S.bookshelf_ladder),
    "synth/cabinet_doors": ("cabinet", "none", S.cabinet_doors),
    "synth/cabinet_drawers": ("cabinet", "none", S.cabinet_drawers),
    "synth/cabinet_wardrobe": ("cabinet", "none", S.cabinet_wardrobe),
    "synth/cabinet_sideboard": ("cabinet", "none", S.cabinet_sideboard),
    "synth/chair_plain": ("chair", "none", S.chair_plain),
    "synth/chair_arms": ("chair", "none", S.chair_arms),
    "synth/chair_office": ("chair", "none", S.chair_office),
    "synth/chair_stool": ("chair", "inf", S.chair_stool),
    "synth/display_monitor": ("display", "none", S.display_monitor),
    "synth/display_tv": ("display", "none", S.display_tv),
    "synth/display_allinone": ("display", "none", S.display_allinone),
    "synth/display_crt": ("display", "none", S.display_crt),
    "synth/sofa_straight": ("sofa", "none", S.sofa_straight),
    "synth/sofa_loveseat": ("sofa", "none", S.sofa_loveseat),
    "synth/sofa_l": ("sofa", "none", S.sofa_l),
    "synth/table_round": ("table", "inf", S.table_round),
    "synth/table_square": ("table", "rot4", S.table_square),
    "synth/table_rect": ("table", "rot2", S.table_rect),
    "synth/table_coffee": ("table", "rot2", S.table_coffee),
    "synth/table_desk": ("table", "none", S.table_desk),
    "synth/trashbin_round": ("trashbin", "inf", S.trashbin_round),
    "synth/trashbin_square": ("trashbin", "rot4", S.trashbin_square),
    "synth/trashbin_rect": ("trashbin", "rot2", S.trashbin_rect),
    "synth/trashbin_pedal": ("trashbin", "none", S.trashbin_pedal),
    "synth/bed_single": ("bed", "none", S.bed_single),
    "synth/bed_double": ("bed", "none", S.bed_double),
    "synth/bed_platform": ("bed", "none", S.bed_platform),
    "synth/lamp_floor": ("lamp", "inf", S.lamp_floor),
    "synth/lamp_square": ("lamp", "rot4", S.lamp_square),
    "synth/lamp_arc": ("lamp", "none", S.lamp_arc),
    "synth/plant_pot": ("plant", "inf", S.plant_pot),
    "synth/plant_tall": ("plant", "inf", S.plant_tall),
    "synth/plant_square": ("plant", "rot4", S.plant_square),
    "synth/nightstand_drawers": ("nightstand", "none", S.nightstand_drawers),
    "synth/nightstand_open": ("nightstand", "none", S.nightstand_open),
    "synth/nightstand_legs": ("nightstand", "none", S.nightstand_legs),
}

MODELS: dict[str, tuple[str, str]] = {k: (c, s) for k, (c, s, _) in VARIANTS.items()}
"""cad id -> (class, symmetry) of every procedural model."""
CLASSES: tuple[str, ...] = tuple(dict.fromkeys(c for c, _ in MODELS.values()))
"""Every class of the library (the 8 Scan2CAD benchmark classes, bed and three "other")."""

SIZE_JITTER: dict[str, float] = {c: 0.10 for c in CLASS_SIZES} | {
    "cabinet": 0.15, "display": 0.2, "table": 0.12, "plant": 0.2, "bookshelf": 0.12}
"""class -> std of the log of a per-object common size factor (plus 4 % per axis)."""
DEFAULT_SIZE = ((0.6, 0.6, 0.6), 0.3)
"""Size prior of a class outside :data:`CLASS_SIZES` (e.g. ``bag`` from a CAD index)."""


def class_size(cls: str) -> tuple[np.ndarray, float]:
    """((3,) mean metric extents, relative std) of a class; :data:`DEFAULT_SIZE` if unknown."""
    mean, rel = CLASS_SIZES.get(cls, DEFAULT_SIZE)
    return np.asarray(mean, dtype=float), float(rel)


def _hash_rng(text: str) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(text.encode("utf-8")))


def class_prototype(cls: str, dim: int = CODE_DIM) -> np.ndarray:
    """(dim,) unit vector shared by the codes of one class (a fixed function of the name)."""
    v = _hash_rng(f"class:{cls}").standard_normal(dim)
    return v / np.linalg.norm(v)


def shape_code(cad_id: str, cls: str, dim: int = CODE_DIM) -> np.ndarray:
    """(dim,) shape code of a model: its class prototype plus a model-specific offset.

    Codes of one class lie about 0.5 apart, codes of different classes about 1.4 apart.
    Deterministic (a fixed function of the id and class), for real models too.
    """
    offset = _hash_rng(f"model:{cad_id}").standard_normal(dim) * (0.35 / np.sqrt(dim))
    return np.round(class_prototype(cls, dim) + offset, 6)


@functools.cache
def _normalized(cad_id: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(V, 3) vertices, (F, 3) faces in the canonical frame and (3,) nominal extents (m)."""
    mesh = VARIANTS[cad_id][2]()
    lo, hi = mesh.bounds
    verts = (mesh.vertices - (lo + hi) / 2) / np.linalg.norm(hi - lo)
    tris = verts[mesh.faces]
    area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    centroid = (tris.mean(axis=1) * area[:, None]).sum(0) / area.sum()
    if MODELS[cad_id][1] != "none":
        centroid[[0, 2]] = 0.0          # stay on the symmetry axis
    verts = np.round(verts - centroid, 6)   # as written to the OBJ file
    verts.setflags(write=False)
    faces = np.asarray(mesh.faces)
    faces.setflags(write=False)
    return verts, faces, hi - lo


def nominal_extents(cad_id: str) -> np.ndarray:
    """(3,) metric extents (x, y, z) of a procedural model at its nominal size, metres."""
    return _normalized(cad_id)[2].copy()


def build_mesh(cad_id: str) -> trimesh.Trimesh:
    """The model ``cad_id`` in the canonical frame (diagonal 1, origin at the centroid)."""
    verts, faces, _ = _normalized(cad_id)
    return trimesh.Trimesh(verts.copy(), faces.copy(), process=False)


@functools.cache
def obj_text(cad_id: str) -> str:
    """Wavefront OBJ text of a model (vertices at 1e-6, triangles only)."""
    verts, faces, _ = _normalized(cad_id)
    lines = [f"# {cad_id} ({MODELS[cad_id][0]}, {MODELS[cad_id][1]}), vid2cad-fg synth"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def file_name(cad_id: str) -> str:
    """File name of a model inside the ``cads`` folder."""
    return cad_id.split("/", 1)[1] + ".obj"


def write_cad_library(out_dir: Path, cad_ids: list[str] | None = None) -> list[dict]:
    """Write models as ``out_dir/<name>.obj`` (all by default); returns ``cad_models`` entries.

    Paths in the entries are relative to ``out_dir.parent`` (where detections.json goes).
    A file that already holds the same text is left alone.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    for cad_id in cad_ids or list(MODELS):
        cls, symmetry = MODELS[cad_id]
        path = out_dir / file_name(cad_id)
        text = obj_text(cad_id)
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
        entries.append({"id": cad_id, "class": cls, "symmetry": symmetry,
                        "path": f"{out_dir.name}/{path.name}",
                        "code": shape_code(cad_id, cls).tolist()})
    return entries


def variants_of(cls: str, symmetry: str | None = None) -> list[str]:
    """Procedural cad ids of a class (of one symmetry when given and available)."""
    ids = [k for k, (c, _) in MODELS.items() if c == cls]
    same = [k for k in ids if MODELS[k][1] == symmetry]
    return same or ids
