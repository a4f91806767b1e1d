"""A tiny licence-clean procedural CAD set (ShapeNet canonical frame: +y up, diagonal 1).

Each model's box centre is deliberately off the origin, so tests exercise the difference
between the CAD origin ``t`` of FORMATS.md and the box centre the solver estimates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

# id -> (class, symmetry, builder name); builders below.
MODELS = {
    "synth/cabinet": ("cabinet", "none"),
    "synth/trashbin": ("trashbin", "inf"),
    "synth/table": ("table", "rot4"),
    "synth/sofa": ("sofa", "rot2"),
    "synth/chair": ("chair", "none"),
}


def _cabinet() -> trimesh.Trimesh:
    body = trimesh.creation.box(extents=[0.6, 1.0, 0.45])
    handle = trimesh.creation.box(extents=[0.05, 0.3, 0.04])
    handle.apply_translation([0.2, 0.1, 0.245])
    return trimesh.util.concatenate([body, handle])


def _trashbin() -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=0.3, height=0.8, sections=32, transform=_ry_up())


def _table() -> trimesh.Trimesh:
    top = trimesh.creation.box(extents=[1.0, 0.06, 1.0])
    top.apply_translation([0, 0.37, 0])
    legs = [trimesh.creation.box(extents=[0.06, 0.7, 0.06]) for _ in range(4)]
    for leg, (x, z) in zip(legs, [(-0.44, -0.44), (0.44, -0.44), (-0.44, 0.44), (0.44, 0.44)]):
        leg.apply_translation([x, 0.0, z])
    return trimesh.util.concatenate([top, *legs])


def _sofa() -> trimesh.Trimesh:
    seat = trimesh.creation.box(extents=[2.0, 0.45, 0.9])
    back = trimesh.creation.box(extents=[2.0, 0.45, 0.2])
    back.apply_translation([0, 0.45, -0.35])
    front = trimesh.creation.box(extents=[2.0, 0.45, 0.2])
    front.apply_translation([0, 0.45, 0.35])  # a symmetric two-sided bench-sofa: rot2
    return trimesh.util.concatenate([seat, back, front])


def _chair() -> trimesh.Trimesh:
    seat = trimesh.creation.box(extents=[0.5, 0.08, 0.5])
    back = trimesh.creation.box(extents=[0.5, 0.5, 0.06])
    back.apply_translation([0, 0.29, -0.22])
    legs = [trimesh.creation.box(extents=[0.05, 0.45, 0.05]) for _ in range(4)]
    for leg, (x, z) in zip(legs, [(-0.2, -0.2), (0.2, -0.2), (-0.2, 0.2), (0.2, 0.2)]):
        leg.apply_translation([x, -0.26, z])
    return trimesh.util.concatenate([seat, back, *legs])


def _ry_up() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]    # trimesh cylinders run along z
    return T


BUILDERS = {"synth/cabinet": _cabinet, "synth/trashbin": _trashbin, "synth/table": _table,
            "synth/sofa": _sofa, "synth/chair": _chair}


def build_mesh(cad_id: str, offset: np.ndarray | None = None) -> trimesh.Trimesh:
    """The model ``cad_id`` scaled to box diagonal 1, its box centre moved to ``offset`` (3,)."""
    mesh = BUILDERS[cad_id]()
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2)
    mesh.apply_scale(1.0 / np.linalg.norm(hi - lo))
    if offset is None:   # off-origin box centre; only along +y for symmetric models
        offset = [0.03, 0.1, -0.02] if MODELS[cad_id][1] == "none" else [0.0, 0.1, 0.0]
    mesh.apply_translation(np.asarray(offset, dtype=float))
    return mesh


def write_cad_library(out_dir: Path) -> list[dict]:
    """Write every model as ``out_dir/<name>.obj``; returns ``cad_models`` entries.

    Paths in the entries are relative to ``out_dir.parent`` (where detections.json goes).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    for cad_id, (cls, symmetry) in MODELS.items():
        path = out_dir / f"{cad_id.split('/')[1]}.obj"
        build_mesh(cad_id).export(path)
        entries.append({"id": cad_id, "class": cls, "symmetry": symmetry,
                        "path": f"{out_dir.name}/{path.name}"})
    return entries
