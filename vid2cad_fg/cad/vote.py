"""CAD selection by score-weighted vote (paper Sec. 3.2, "Selecting a CAD model")."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from ..core.types import CadModelRef, Detection


def vote_cad(detections: list[Detection], cad_models: list[CadModelRef], cls: str,
             use_shape_code: bool = True) -> str | None:
    """Id of the CAD with the largest summed detection score, or None without any vote.

    Each detection votes with weight = its score: through the nearest ``cad_models[].code``
    to its ``shape_code`` (among models of class ``cls`` when there are any), else through its
    ``cad_id``.
    """
    votes: dict[str, float] = defaultdict(float)
    coded = [m for m in cad_models if m.code is not None]
    same = [m for m in coded if m.cls == cls] or coded
    for det in detections:
        choice = _nearest_code(det, same) if use_shape_code else None
        choice = choice or det.cad_id
        if choice is not None:
            votes[choice] += det.score
    if not votes:
        return None
    return max(sorted(votes), key=lambda k: votes[k])


def vote_class(detections: list[Detection]) -> str:
    """The class with the largest summed detection score (ties: alphabetical)."""
    votes: dict[str, float] = defaultdict(float)
    for det in detections:
        votes[det.cls] += det.score
    return max(sorted(votes), key=lambda k: votes[k])


def _nearest_code(det: Detection, models: list[CadModelRef]) -> str | None:
    if det.shape_code is None:
        return None
    fits = [m for m in models if len(m.code) == len(det.shape_code)]
    if not fits:
        return None
    dist = [float(np.linalg.norm(m.code - det.shape_code)) for m in fits]
    return fits[int(np.argmin(dist))].id
