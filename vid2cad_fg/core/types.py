"""In-memory form of the interchange files of docs/formats.md.

Everything here is already validated: arrays are finite float64 of the documented shapes,
rotations are proper 3x3 matrices, poses are rigid. Parsers live in ``detections.py`` and
``scene.py``; the solver and the evaluator only ever see these types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .geometry import rigid_inverse

SYMMETRIES = ("none", "rot2", "rot4", "inf")
BOX_KINDS = ("amodal", "modal")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in the OpenCV convention.

    Attributes:
        K: (3, 3) intrinsics.
        width, height: image size in pixels.
        world_to_camera: (4, 4) rigid transform ``[E_R | e_t]``.
    """

    K: np.ndarray
    width: int
    height: int
    world_to_camera: np.ndarray

    @property
    def camera_to_world(self) -> np.ndarray:
        """(4, 4) inverse of ``world_to_camera``."""
        return rigid_inverse(self.world_to_camera)

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in the world."""
        return self.camera_to_world[:3, 3]


@dataclass
class Detection:
    """One per-frame prediction of one object.

    Attributes:
        cls: class name.
        score: detection score in [0, 1].
        box: (4,) ``[x0, y0, x1, y1]`` pixels.
        center: (2,) projection of the 3D box centre, pixels (default: box centre).
        rotation: (3, 3) CAD -> camera rotation, or None.
        scale: (3,) predicted CAD -> world scale, or None.
        shape_code: (D,) retrieval embedding, or None.
        cad_id: retrieved CAD model id, or None.
        track_id: upstream association, or None.
    """

    cls: str
    score: float
    box: np.ndarray
    center: np.ndarray
    rotation: np.ndarray | None = None
    scale: np.ndarray | None = None
    shape_code: np.ndarray | None = None
    cad_id: str | None = None
    track_id: int | str | None = None


@dataclass
class Frame:
    """One video frame: its camera and its detections."""

    index: int
    camera: Camera
    detections: list[Detection] = field(default_factory=list)
    time: float | None = None
    image: str | None = None


Observation = tuple[int, Camera, Detection]
"""One detection of an object as association hands it on: ``(frame index, the frame's camera,
the detection)``. An object's observations are a list of these in frame order; the tracker,
the splitter, the problem builder and the merge steps all pass them in this one form."""


@dataclass
class CadModelRef:
    """An entry of ``cad_models``.

    Attributes:
        path: absolute path of the mesh file (resolved against the JSON file), or None.
        symmetry: one of :data:`SYMMETRIES` (Scan2CAD spellings already normalised).
        code: (D,) shape code, or None.
    """

    id: str
    cls: str
    path: Path | None = None
    symmetry: str = "none"
    code: np.ndarray | None = None


@dataclass
class DetectionSet:
    """A whole detections.json.

    ``solver_config``: the optional configuration overrides its detector recommends
    (applied by ``vid2cad-fg solve`` over the defaults, under ``--config`` and ``--set``).
    """

    frames: list[Frame]
    boxes: str = "amodal"
    scene: str | None = None
    cad_models: list[CadModelRef] = field(default_factory=list)
    source: Path | None = None
    solver_config: dict = field(default_factory=dict)

    def cad_by_id(self) -> dict[str, CadModelRef]:
        """Map of CAD id -> model entry."""
        return {m.id: m for m in self.cad_models}


@dataclass
class ObjectPose:
    """One object of scene.json / alignments.json: ``x = t + R diag(s) v``.

    Attributes:
        t: (3,) world position of the CAD origin.
        q: (4,) unit quaternion ``[w, x, y, z]``.
        s: (3,) positive per-axis scale.
        extra: every other key of the object (kept verbatim on output).
    """

    cls: str
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    symmetry: str = "none"
    cad_id: str | None = None
    score: float | None = None
    id: int | str | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class Scene:
    """A scene.json (ground truth) or alignments.json (prediction)."""

    objects: list[ObjectPose]
    scene: str | None = None
    kind: str = "vid2cad-scene"
    source: Path | None = None
