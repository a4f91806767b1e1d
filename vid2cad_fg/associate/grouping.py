"""Which detections are one object: by their ``track_id`` (given association) or by the tracker
(automatic association, :mod:`.tracker`)."""

from __future__ import annotations

import logging
from collections import defaultdict

from ..core.errors import ConfigError, InputError
from ..core.types import DetectionSet, Observation

log = logging.getLogger(__name__)


def associate(detections: DetectionSet, cfg: dict,
              dropped: list[dict] | None = None) -> list[list[Observation]]:
    """Observation lists of the objects: by ``track_id`` (given) or by the tracker (auto,
    which records the tracks it drops in ``dropped``)."""
    mode = cfg["association"]["mode"]
    if mode == "given":
        return list(group_by_track(detections).values())
    if mode == "auto":
        from .tracker import track_detections

        return track_detections(detections, cfg, dropped)
    raise ConfigError(f"unknown association.mode '{mode}' (auto or given)")


def group_by_track(detections: DetectionSet) -> dict[object, list[Observation]]:
    """Observations of each ``track_id``, in frame order, sorted by track id.

    Detections without a track id (an upstream association that left them out, like the
    paper's ground-truth association drops unmatched boxes) are skipped with a warning; a
    video where none has one is an error.
    """
    groups: dict[object, list[Observation]] = defaultdict(list)
    skipped = 0
    for frame in detections.frames:
        for det in frame.detections:
            if det.track_id is None:
                skipped += 1
                continue
            groups[det.track_id].append((frame.index, frame.camera, det))
    if not groups and skipped:
        raise InputError(detections.source, "frames[*].detections[*].track_id",
                         "track_ids on the detections with --association given")
    if skipped:
        log.warning("given association: %d detections without track_id skipped", skipped)
    return dict(sorted(groups.items(), key=lambda kv: str(kv[0])))
