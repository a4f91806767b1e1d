"""Incremental association for the online mapper: the tracker's per-frame step (``auto``)
or the detections' own ``track_id`` (``given``), behind one small interface.

Both hand out integer track keys (0, 1, ... in order of first detection) and keep every
track's observations ``(frame index, Camera, Detection)`` in frame order.
"""

from __future__ import annotations

from collections import defaultdict

from ..associate.tracker import Observation, Tracker, TrackParams, keep
from ..core.errors import InputError
from ..core.types import Camera, Detection

Touched = list[tuple[int, Observation]]
"""The (track key, new observation) pairs of one frame."""


class AutoAssociation:
    """Tracking-by-detection, one frame at a time (:class:`~vid2cad_fg.associate.tracker.Tracker`,
    the batch tracker's own step)."""

    def __init__(self, params: TrackParams):
        self.params = params
        self.tracker = Tracker(params)
        self._key: dict[int, int] = {}         # id(Track) -> key
        self._tracks: list = []

    def step(self, index: int, camera: Camera, detections: list[Detection]) -> Touched:
        """Link one frame's detections; the tracks extended or started, with their new
        observation."""
        out = []
        for track in self.tracker.step(index, camera, detections):
            key = self._key.get(id(track))
            if key is None:
                key = self._key[id(track)] = len(self._tracks)
                self._tracks.append(track)
            out.append((key, track.obs[-1]))
        return out

    def live(self) -> set[int]:
        """Keys of the tracks the next frame may still continue (``track.max_gap``)."""
        return {self._key[id(t)] for t in self.tracker.live()}

    def observations(self, key: int) -> list[Observation]:
        """The track's observations so far, in frame order (the tracker's own list)."""
        return self._tracks[key].obs

    def kept(self, key: int) -> bool:
        """Whether the track passes the tracker's final length and score filters so far."""
        return keep(self._tracks[key].obs, self.params)

    def finished(self, dropped: list[dict] | None = None) -> list[list[Observation]]:
        """The tracks as the batch tracker returns them at the end of the video."""
        return self.tracker.finished(dropped)


class GivenAssociation:
    """Association by the detections' ``track_id`` (detections without one are skipped, as
    the batch solve's ``given`` association does); a track id unseen for more than
    ``max_gap`` frames is not live."""

    def __init__(self, max_gap: int, source: str):
        self.max_gap = int(max_gap)
        self.source = source
        self.frames = 0
        self.skipped = 0
        self._key: dict[object, int] = {}
        self._ids: list[object] = []
        self._obs: dict[int, list[Observation]] = defaultdict(list)
        self._last: dict[int, int] = {}

    def step(self, index: int, camera: Camera, detections: list[Detection]) -> Touched:
        """Append each detection to its ``track_id``'s track."""
        out = []
        for det in detections:
            if det.track_id is None:
                self.skipped += 1
                continue
            key = self._key.get(det.track_id)
            if key is None:
                key = self._key[det.track_id] = len(self._ids)
                self._ids.append(det.track_id)
            obs = (index, camera, det)
            self._obs[key].append(obs)
            self._last[key] = self.frames
            out.append((key, obs))
        self.frames += 1
        return out

    def live(self) -> set[int]:
        """Keys seen within the last ``max_gap`` + 1 frames."""
        return {k for k, last in self._last.items() if self.frames - last - 1 <= self.max_gap}

    def observations(self, key: int) -> list[Observation]:
        """The track's observations so far, in frame order."""
        return self._obs[key]

    def kept(self, key: int) -> bool:
        """Every given track is kept."""
        return True

    def finished(self, dropped: list[dict] | None = None) -> list[list[Observation]]:
        """The tracks sorted by track id (as text), like the batch solve's grouping.

        Raises:
            InputError: no detection had a track id.
        """
        if not self._ids and self.skipped:
            raise InputError(self.source, "frames[*].detections[*].track_id",
                             "track_ids on the detections with association given")
        order = sorted(range(len(self._ids)), key=lambda k: str(self._ids[k]))
        return [list(self._obs[k]) for k in order]
