"""Tracking-by-detection: link the per-frame detections of one physical object (paper Sec. 3.4,
after Marin et al. IJCV 2014 Sec. 4.2).

Frame by frame, every live track predicts where its object appears in the new frame
(:mod:`.motion`: the reprojected running 3D centre, or the newest box), and detections are
assigned to tracks one-to-one by :func:`scipy.optimize.linear_sum_assignment`.

Gate (a link is allowed only if both hold):
  * same class: the detection's class is the track's score-weighted majority class;
  * overlap or proximity: IoU(predicted box, box) >= ``min_iou`` OR the centre distance,
    over the image diagonal, <= ``max_centre_dist``. Either is evidence on its own: IoU
    survives large shifts of near (big) objects, the distance survives the small shifts that
    already empty the overlap of far (small) objects.
Cost of an allowed link: ``(1 - IoU) + d / max_centre_dist`` -- both terms are about 1 at the
edge of the gate, so neither dominates.

Unmatched detections start tracks; a track unmatched for more than ``max_gap`` consecutive
frames (positions in the frame list, not differences of ``index``) ends. Tracks shorter than
``min_length`` or with a mean score below ``min_mean_score`` are dropped at the end. Input
``track_id`` values are never read; the result depends only on the input order.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..io.types import Camera, Detection, DetectionSet
from .boxes import iou_matrix
from .motion import Prediction, predict, track_centre

Observation = tuple[int, Camera, Detection]

GATED = 1e6               # cost of a forbidden link inside the assignment problem


@dataclass(frozen=True)
class TrackParams:
    """The ``track`` config section plus the degeneracy thresholds the 3D prediction uses."""

    score_threshold: float = 0.2
    min_iou: float = 0.2
    max_centre_dist: float = 0.2
    max_gap: int = 5
    min_length: int = 3
    min_mean_score: float = 0.3
    use_3d: bool = True
    min_baseline: float = 0.02
    min_parallax_deg: float = 2.0
    min_depth: float = 0.1

    @classmethod
    def from_config(cls, cfg: dict) -> TrackParams:
        """Read ``track``, ``degenerate`` and ``solver.min_depth`` (defaults where missing)."""
        t, d = cfg.get("track", {}), cfg.get("degenerate", {})
        keys = ("score_threshold", "min_iou", "max_centre_dist", "max_gap", "min_length",
                "min_mean_score", "use_3d")
        kw = {k: t[k] for k in keys if k in t}
        kw.update({k: d[k] for k in ("min_baseline", "min_parallax_deg") if k in d})
        if "min_depth" in cfg.get("solver", {}):
            kw["min_depth"] = cfg["solver"]["min_depth"]
        return cls(**kw)


@dataclass
class Track:
    """A growing track: its observations, class votes and running 3D centre."""

    obs: list[Observation]
    last: int                                   # frame-list position of the newest detection
    votes: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    centre: np.ndarray | None = None            # (3,) triangulated world centre

    @property
    def cls(self) -> str:
        """Score-weighted majority class so far (ties: alphabetical)."""
        return max(sorted(self.votes), key=lambda k: self.votes[k])

    @property
    def mean_score(self) -> float:
        """Mean detection score."""
        return float(np.mean([d.score for _, _, d in self.obs]))

    def add(self, obs: Observation, pos: int, p: TrackParams) -> None:
        """Append an observation seen at frame-list position ``pos``; update the 3D centre."""
        self.obs.append(obs)
        self.last = pos
        self.votes[obs[2].cls] += obs[2].score
        if p.use_3d and len(self.obs) >= 2:
            self.centre = track_centre(self.obs, p.min_baseline, p.min_parallax_deg,
                                       p.min_depth)


def track_detections(detections: DetectionSet, cfg: dict) -> list[list[Observation]]:
    """Group the detections of a video into tracks of one physical object each.

    Parameters
    ----------
    detections : the video; frames in temporal order.
    cfg : the resolved configuration (``track`` section; ``degenerate`` and
        ``solver.min_depth`` for the 3D prediction).

    Returns
    -------
    Tracks, each a list of ``(frame.index, frame.camera, detection)`` in frame order, ordered
    by their first frame (ties: detection order).
    """
    p = TrackParams.from_config(cfg)
    tracks: list[Track] = []
    for pos, frame in enumerate(detections.frames):
        dets = [d for d in frame.detections if d.score >= p.score_threshold]
        live = [t for t in tracks if pos - t.last - 1 <= p.max_gap]
        links = link(live, dets, frame.camera, p)
        for j, det in enumerate(dets):
            obs = (frame.index, frame.camera, det)
            if j in links:
                links[j].add(obs, pos, p)
            else:
                tracks.append(Track([], pos))
                tracks[-1].add(obs, pos, p)
    return [t.obs for t in tracks
            if len(t.obs) >= p.min_length and t.mean_score >= p.min_mean_score]


def link(tracks: list[Track], dets: list[Detection], camera: Camera,
         p: TrackParams) -> dict[int, Track]:
    """One-to-one links of a frame's detections to live tracks: detection index -> track."""
    if not tracks or not dets:
        return {}
    preds = [predict(t.obs[-1], t.centre, camera, p.use_3d, p.min_depth) for t in tracks]
    cost, ok = link_cost(preds, dets, camera, p.min_iou, p.max_centre_dist)
    ok &= np.array([[t.cls == d.cls for d in dets] for t in tracks])
    rows, cols = linear_sum_assignment(np.where(ok, cost, GATED))
    return {int(c): tracks[r] for r, c in zip(rows, cols) if ok[r, c]}


def link_cost(preds: list[Prediction | None], dets: list[Detection], camera: Camera,
              min_iou: float, max_centre_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Geometric cost and gate of linking each prediction to each detection.

    Parameters
    ----------
    preds : T predictions (None: the track cannot be seen in this frame).
    dets : D detections. camera : the frame's camera (for the image diagonal).

    Returns
    -------
    cost : (T, D) ``(1 - IoU) + d / max_centre_dist``, ``d`` the centre distance over the
        image diagonal. ok : (T, D) bool, ``IoU >= min_iou or d <= max_centre_dist``.
    """
    seen = np.array([q is not None for q in preds])
    boxes = np.stack([q.box if q is not None else np.zeros(4) for q in preds])
    centres = np.stack([q.centre if q is not None else np.zeros(2) for q in preds])
    iou = iou_matrix(boxes, np.stack([d.box for d in dets]))
    diag = float(np.hypot(camera.width, camera.height))
    dist = np.linalg.norm(centres[:, None] - np.stack([d.center for d in dets])[None], axis=2)
    dist = dist / diag
    ok = ((iou >= min_iou) | (dist <= max_centre_dist)) & seen[:, None]
    return (1.0 - iou) + dist / max(max_centre_dist, 1e-9), ok
