"""Association, before the solve: which detections of a video belong to one object
(tracking by detection, :mod:`.tracker`, or the detections' own ``track_id``,
:mod:`.grouping`)."""

from .grouping import associate, group_by_track

__all__ = ["associate", "group_by_track"]
