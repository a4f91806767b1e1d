"""One object's optimisation problem as plain arrays (picklable, solver-independent)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.types import Observation


@dataclass
class ObjectProblem:
    """Everything the factor graph of one object needs.

    Attributes:
        frames: (N,) frame ``index`` values of the detections.
        K: (N, 3, 3) intrinsics. T_cw: (N, 4, 4) world -> camera.
        size: (N, 2) image width, height in pixels.
        boxes: (N, 4) detected boxes, pixels. centres: (N, 2) predicted centres, pixels.
        scores: (N,) detection scores.
        rotations: (N, 3, 3) CAD -> camera predictions (identity where absent).
        has_rotation: (N,) bool. scales: (N, 3) predictions (NaN where absent).
        verts: (M, 3) CAD vertex set relative to the CAD box centre.
        box_centre: (3,) the CAD's box centre in its canonical frame.
        box_kind: ``amodal`` or ``modal``.
        floor: ``((3,) unit world up, floor height along it)`` when the object is taken to
            stand on the floor (the support prior of :mod:`.factors.floor`), else None.
        layout: ``((3,) unit world direction, (3,) unit world up)`` when the object's CAD x
            axis is held parallel to a wall direction (the layout prior of
            :mod:`.factors.manhattan`), else None.
        priors_solved: False when the object already satisfied its ``floor`` / ``layout``
            (within ``floor.min_offset`` / ``manhattan.min_offset_deg``) and the scene-prior
            pass kept its unconstrained solution instead of solving it under them; the camera
            refinement's scene graph then leaves those priors out too (graph/scene.py).
    """

    cls: str
    symmetry: str
    frames: np.ndarray
    K: np.ndarray
    T_cw: np.ndarray
    size: np.ndarray
    boxes: np.ndarray
    centres: np.ndarray
    scores: np.ndarray
    rotations: np.ndarray
    has_rotation: np.ndarray
    scales: np.ndarray
    verts: np.ndarray
    box_centre: np.ndarray
    box_kind: str = "amodal"
    cad_id: str | None = None
    track_ids: list = field(default_factory=list)
    observations: list[Observation] = field(default_factory=list, repr=False)
    floor: tuple[np.ndarray, float] | None = None
    layout: tuple[np.ndarray, np.ndarray] | None = None
    priors_solved: bool = True

    @property
    def n(self) -> int:
        """Number of detections (frames) of the object."""
        return len(self.frames)

    @property
    def has_scale(self) -> np.ndarray:
        """(N,) bool: frames with a predicted scale."""
        return np.all(np.isfinite(self.scales), axis=1)


def build_problem(observations: list[Observation], cls: str, symmetry: str,
                  verts: np.ndarray, box_centre: np.ndarray, box_kind: str,
                  cad_id: str | None = None, track_ids: list | None = None) -> ObjectProblem:
    """Stack ``(frame index, camera, detection)`` triples of one object into arrays.

    ``verts`` (M, 3) are CAD vertices in the canonical frame; they are re-centred on
    ``box_centre`` (3,) here.
    """
    dets = [d for _, _, d in observations]
    cams = [c for _, c, _ in observations]
    return ObjectProblem(
        cls=cls, symmetry=symmetry, box_kind=box_kind, cad_id=cad_id,
        track_ids=list(track_ids or []),
        frames=np.array([f for f, _, _ in observations], dtype=int),
        K=np.stack([c.K for c in cams]),
        T_cw=np.stack([c.world_to_camera for c in cams]),
        size=np.array([[c.width, c.height] for c in cams], dtype=float),
        boxes=np.stack([d.box for d in dets]),
        centres=np.stack([d.center for d in dets]),
        scores=np.array([d.score for d in dets], dtype=float),
        rotations=np.stack([d.rotation if d.rotation is not None else np.eye(3) for d in dets]),
        has_rotation=np.array([d.rotation is not None for d in dets]),
        scales=np.stack([d.scale if d.scale is not None else np.full(3, np.nan) for d in dets]),
        verts=np.asarray(verts, dtype=float) - np.asarray(box_centre, dtype=float),
        box_centre=np.asarray(box_centre, dtype=float),
        observations=list(observations),
    )
