"""Rooms from real Scan2CAD annotations: the objects where the annotators aligned them.

Each aligned model keeps its annotated pose (in the ScanNet scan frame, +z up). It uses its
own CAD when a CAD index has it; otherwise a procedural model of the same class (of the same
symmetry when the library has one) stretched to the annotated metric box, so the box and its
centre stay where the annotation put them. The room is the objects' floor bounding box plus a
margin, its floor at the lowest object bottom.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...core.geometry import quat_to_matrix
from ...core.types import ObjectPose
from ...io.scan2cad import load_scan2cad_entry
from .cads import variants_of
from .models import ModelLibrary, SynthModel
from .room import Room, SynthObject

OTHER_SYNSETS = {"02818832": "bed", "03636649": "lamp", "03991062": "plant"}
"""Synsets of Scan2CAD's ``other`` that the procedural library models."""
OTHER_FALLBACK = ("nightstand", "lamp", "plant")


def layout_objects(rng: np.random.Generator, path: str | Path, library: ModelLibrary,
                   procedural: ModelLibrary) -> tuple[str, Room, list[SynthObject]]:
    """Scene name, room and objects of a Scan2CAD annotation entry (a file read with
    :func:`vid2cad_fg.io.scan2cad.load_scan2cad_entry`).

    ``library`` holds the real models (a CAD index; may be empty), ``procedural`` the
    stand-ins for the others.
    """
    scene = load_scan2cad_entry(path)
    objects = []
    for pose in scene.objects:
        if pose.cad_id in library.ids:
            objects.append(_real(pose, library.get(pose.cad_id)))
        else:
            objects.append(_standin(rng, pose, procedural))
    return scene.scene or "scan2cad", _room_around(rng, objects), objects


def _real(pose: ObjectPose, model: SynthModel) -> SynthObject:
    R = quat_to_matrix(pose.q)
    return SynthObject(model.id, model.cls, model.symmetry, R, np.asarray(pose.t, float),
                       np.asarray(pose.s, float), model.cad.vertices, model.cad.box_center,
                       model)


def _standin_class(pose: ObjectPose, procedural: ModelLibrary) -> str:
    if pose.cls in procedural.classes:
        return pose.cls
    synset = (pose.cad_id or "").split("/", 1)[0]
    return OTHER_SYNSETS.get(synset, OTHER_FALLBACK[sum(map(ord, synset)) % 3])


def _standin(rng: np.random.Generator, pose: ObjectPose, procedural: ModelLibrary) -> SynthObject:
    """A procedural model of the pose's class fitted to its annotated metric box."""
    ids = variants_of(_standin_class(pose, procedural), pose.symmetry)
    model = procedural.get(ids[int(rng.integers(len(ids)))])
    R, s_ann = quat_to_matrix(pose.q), np.asarray(pose.s, float)
    half = np.asarray(pose.extra.get("bbox", [0.5, 0.5, 0.5]), float)
    centre = np.asarray(pose.extra.get("center", [0.0, 0.0, 0.0]), float)
    box_world = np.asarray(pose.t, float) + R @ (s_ann * centre)
    # the annotated box exactly: Scan2CAD's rot4 boxes need not be square either
    s = 2 * half * s_ann / model.extent
    t = box_world - R @ (s * model.cad.box_center)
    return SynthObject(model.id, model.cls, model.symmetry, R, t, s, model.cad.vertices,
                       model.cad.box_center, model)


def _room_around(rng: np.random.Generator, objects: list[SynthObject]) -> Room:
    if not objects:
        return Room(np.zeros(3), np.array([4.0, 4.0, 2.7]), "scan2cad")
    corners = np.vstack([o.footprint().corners() for o in objects])
    floor = min(o.world_vertices()[:, 2].min() for o in objects)
    lo = corners.min(0) - rng.uniform(0.6, 1.0, 2)
    hi = corners.max(0) + rng.uniform(0.6, 1.0, 2)
    origin = np.array([lo[0], lo[1], floor])
    return Room(origin, np.array([hi[0] - lo[0], hi[1] - lo[1], 2.7]), "scan2cad")
