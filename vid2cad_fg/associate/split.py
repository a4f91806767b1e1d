"""Split, never drop: a finished track that no static 3D point explains is cut where it stops
being one object, and each part that one static point explains goes on to merging.

The tracker now and then continues the track of one object with the detections of a
neighbour (two sofas side by side, the camera panning from one to the other). Such a track
fails the static-object check (:func:`~.motion.static_error`) as a whole, although each of its
two runs is a well-seen object. :func:`split_track` finds the cut that makes the worse of the
two sides most consistent, and recurses on a side that still fails; a part is never shorter
than :data:`MIN_PART` detections, so short runs (a reflection that drifts with the camera, a
few false positives linked by chance) are still dropped: only detections that fit no part are.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.types import Observation

MIN_PART = 4          # detections: the shortest part a track is split into
MAX_CUTS = 24         # candidate cut positions tried per split (evenly spread), bounding the cost


def split_track(obs: list[Observation], error: Callable[[list[Observation]], float],
                max_error: float) -> list[list[Observation]]:
    """The parts of a track (N observations in frame order) that one static object explains.

    Args:
        obs: the track. error: its static-object error (e.g. :func:`~.motion.static_error`
            with the tracker's thresholds). max_error: the largest error of a kept part.

    Returns:
        Consecutive runs of ``obs``, each with ``error <= max_error`` and at least
        :data:`MIN_PART` detections (or ``[obs]`` when the whole track passes); the
        detections of the runs that fail are left out.
    """
    if error(obs) <= max_error:
        return [obs]
    cut = best_cut(obs, error)
    if cut is None:
        return []
    return split_track(obs[:cut], error, max_error) + split_track(obs[cut:], error, max_error)


def best_cut(obs: list[Observation],
             error: Callable[[list[Observation]], float]) -> int | None:
    """The cut ``k`` (the parts ``obs[:k]`` and ``obs[k:]``, each at least :data:`MIN_PART`
    long) with the smallest larger error of the two parts; None if the track is too short."""
    cuts = cut_positions(len(obs))
    if not cuts:
        return None
    worst = [max(error(obs[:k]), error(obs[k:])) for k in cuts]
    return cuts[int(np.argmin(worst))]


def cut_positions(n: int) -> list[int]:
    """Candidate cuts of a track of ``n`` detections: every admissible one, or
    :data:`MAX_CUTS` of them evenly spread."""
    lo, hi = MIN_PART, n - MIN_PART
    if hi < lo:
        return []
    if hi - lo + 1 <= MAX_CUTS:
        return list(range(lo, hi + 1))
    return sorted({int(k) for k in np.rint(np.linspace(lo, hi, MAX_CUTS))})
