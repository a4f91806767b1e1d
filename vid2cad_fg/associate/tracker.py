"""Tracking-by-detection: link the per-frame detections of one physical object (paper Sec. 3.4,
after Marin et al. IJCV 2014 Sec. 4.2).

Frame by frame, every live track predicts where its object appears in the new frame
(:mod:`.motion`: the reprojected running 3D centre, or the newest box), and detections are
assigned to tracks one-to-one by :func:`scipy.optimize.linear_sum_assignment`.

Gate (a link is allowed only if both hold):
  * class: the detection's class is the track's score-weighted majority class, or, with
    ``class_switch``, another class whose box overlaps the predicted box by at least
    ``class_switch_iou`` (such a link costs ``class_switch_cost`` more, so a detection of the
    track's own class always wins; :func:`class_gate`);
  * overlap or proximity: IoU(predicted box, box) >= ``min_iou`` OR the centre distance,
    over the image diagonal, <= ``max_centre_dist`` (half that for a prediction from a
    triangulated centre, which is accurate). Either is evidence on its own: IoU survives
    large shifts of near (big) objects, the distance survives the small shifts that already
    empty the overlap of far (small) objects.
Cost of an allowed link: ``(1 - IoU) + min(d / max_centre_dist, 1)``, in [0, 2] -- both terms
are 1 at the edge of the gate, so neither dominates. Each track and each detection may also stay
unlinked at cost 1 (:func:`assign`), so the assignment never trades one good link for two poor
ones just to link more detections.

Detections scoring below ``score_threshold`` are never tracked; they are recorded as one
``below-score-threshold`` drop per class (:func:`below_threshold`). Unmatched detections start
tracks; a track missed for more than ``max_gap`` frames (positions in the frame list, not
differences of ``index``) ends. A frame where the track's 3D point projects outside the
image or behind the camera is no miss, for up to ``max_unseen`` such frames
(:func:`out_of_view`): an object that left the view keeps its track, and its re-entry is gated
by the 3D prediction like any link. The point is the triangulated centre, or, while the views
are too degenerate to triangulate, the newest ray's single-view point; a track whose views
could triangulate but fit no static point (``Track.located`` False) has none, and a track whose
mean score is below ``min_mean_score`` (most often a false positive, which would otherwise wait
to take a re-entering object's detections) does not wait. Tracks shorter than
``min_length`` (or than the video, if it is shorter) or with a mean score below
``min_mean_score`` are dropped at the end; with ``use_3d``, a track that no static 3D point
explains is first split into the parts that one does (:func:`static_parts`: split, never
drop -- only detections that fit no part are lost), and with ``min_relative_score`` > 0
(off by default) a detection scoring below it times its track's (part's) median score leaves
it (:func:`without_weak`: a false positive linked into a well-detected object). Input ``track_id``
values are never read; the result depends only on the input order.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..core.config import defaults
from ..core.rays import centre_rays
from ..core.types import Camera, Detection, DetectionSet, Observation
from . import motion
from .anchors import Anchor, Predictions, anchors, predict_anchors
from .boxes import iou_matrix, row_iou
from .motion import (
    MIN_PARALLAX_DEG,
    Prediction,
    RaySpread,
    RayTable,
    collinear,
    fit_centre,
    static_error,
)
from .split import split_track

_TRACK = defaults("track")

GATED = 1e6               # cost of a forbidden link inside the assignment problem
UNLINKED = 1.0            # cost of leaving a track or a detection unlinked in a frame
REFIT_ALL = 16            # a track's 3D centre is refitted on each of its first detections,
REFIT_EVERY = 8           #   then every this many (triangulation is the tracker's main cost)
TRIANGULATED_REACH = 0.5  # a triangulated prediction is accurate: its distance gate is this
                          #   fraction of max_centre_dist (the IoU gate is unchanged)
DENSE_MAX = 1024          # frames with at most this many live tracks + detections are assigned
                          #   densely; above it, only gated pairs (found through k-d trees) are
                          #   costed and matched sparsely: (T+D)^2 would reach gigabytes
SPARSE_K = 32             # ... each track's candidates there: its nearest detections by box and
                          #   by centre (more than any real detector's frame holds near one box)
MAX_STATIC_ERROR = 0.3    # with use_3d, tracks whose centres stray further from one static
                          #   3D point (in box diagonals, 3/4 of them) are split into parts
                          #   that do not (associate/split.py); None: keep every track whole


@dataclass(frozen=True)
class TrackParams:
    """The ``track`` config section plus the degeneracy thresholds the 3D prediction uses;
    the defaults are configs/default.yaml's (so ``track_detections(d, {})`` tracks as the
    command line does).

    ``min_parallax_deg`` is the larger of ``degenerate.min_parallax_deg`` and
    :data:`~.motion.MIN_PARALLAX_DEG`.
    """

    score_threshold: float = _TRACK["score_threshold"]
    min_iou: float = _TRACK["min_iou"]
    max_centre_dist: float = _TRACK["max_centre_dist"]
    max_gap: int = _TRACK["max_gap"]
    max_unseen: int = _TRACK["max_unseen"]
    min_length: int = _TRACK["min_length"]
    min_mean_score: float = _TRACK["min_mean_score"]
    min_relative_score: float = _TRACK["min_relative_score"]
    use_3d: bool = _TRACK["use_3d"]
    class_switch: bool = _TRACK["class_switch"]
    class_switch_cost: float = _TRACK["class_switch_cost"]
    class_switch_iou: float = _TRACK["class_switch_iou"]
    min_baseline: float = defaults("degenerate")["min_baseline"]
    min_parallax_deg: float = max(defaults("degenerate")["min_parallax_deg"], MIN_PARALLAX_DEG)
    min_depth: float = defaults("solver")["min_depth"]

    @classmethod
    def from_config(cls, cfg: dict) -> TrackParams:
        """Read ``track``, ``degenerate`` and ``solver.min_depth`` of a configuration; a missing
        section or key is configs/default.yaml's (as the class defaults are)."""
        sec = {s: {**defaults(s), **cfg.get(s, {})} for s in ("track", "degenerate", "solver")}
        t, d = sec["track"], sec["degenerate"]
        return cls(**{k: t[k] for k in TRACK_KEYS}, min_baseline=d["min_baseline"],
                   min_parallax_deg=max(d["min_parallax_deg"], MIN_PARALLAX_DEG),
                   min_depth=sec["solver"]["min_depth"])


TRACK_KEYS = ("score_threshold", "min_iou", "max_centre_dist", "max_gap", "max_unseen",
              "min_length", "min_mean_score", "min_relative_score", "use_3d", "class_switch",
              "class_switch_cost", "class_switch_iou")
"""The keys of the ``track`` section that :class:`TrackParams` holds (all of them)."""


@dataclass(eq=False)
class Track:
    """A growing track: its observations, class votes and running 3D centre.

    ``obs`` and ``votes`` change through :meth:`add` only (it resets the cached class); the
    cached :class:`~.anchors.Anchor` is checked against the newest observation and the
    centre, so a caller that changes those is predicted afresh.
    """

    obs: list[Observation]
    last: int                                   # frame-list position of the newest detection
    away: int = 0                               # frames since then predicted out of view
    votes: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    centre: np.ndarray | None = None            # (3,) triangulated world centre
    located: bool = True                        # has a centre, or its rays are too
                                                #   degenerate for one yet (False: they
                                                #   fit no static point)
    rays: RayTable = field(default_factory=RayTable, repr=False)   # rows of obs, for refits
    spread: RaySpread = field(default_factory=RaySpread, repr=False)  # obs' ray directions
    _cls: str | None = field(default=None, init=False, repr=False)
    _anchor: tuple | None = field(default=None, init=False, repr=False)

    @property
    def cls(self) -> str:
        """Score-weighted majority class so far (ties: alphabetical); cached until the
        next :meth:`add`."""
        if self._cls is None:
            self._cls = max(sorted(self.votes), key=lambda k: self.votes[k])
        return self._cls

    def anchor(self, p: TrackParams) -> Anchor | None:
        """The cached :class:`~.anchors.Anchor` of the newest observation, the current
        centre and ``p``'s ``use_3d`` and ``min_depth``, or None when any changed since
        :meth:`set_anchor`."""
        a = self._anchor                       # (newest obs, centre, use_3d, min_depth, A)
        if (a is None or not self.obs or a[0] is not self.obs[-1] or a[1] is not self.centre
                or a[2:4] != (p.use_3d, p.min_depth)):
            return None
        return a[4]

    def set_anchor(self, anchor: Anchor, p: TrackParams) -> None:
        """Cache ``anchor`` (of the newest observation, the current centre and ``p``)."""
        self._anchor = (self.obs[-1], self.centre, p.use_3d, p.min_depth, anchor)

    @property
    def mean_score(self) -> float:
        """Mean detection score (from the class votes, which sum the scores of ``obs``)."""
        return sum(self.votes.values()) / len(self.obs)

    def add(self, obs: Observation, pos: int, p: TrackParams,
            direction: np.ndarray | None = None) -> None:
        """Append an observation seen at frame-list position ``pos``; update the 3D centre
        (on each of the first :data:`REFIT_ALL` detections, then on every
        :data:`REFIT_EVERY`-th once it has one). ``direction``: the (3,) direction of
        ``obs``'s centre ray, when the caller has it: while every two of the track's rays are
        within ``min_parallax_deg`` (:func:`~.motion.collinear`), the centre is None without
        a refit (the refit would find them degenerate)."""
        if direction is not None and self.spread.n == len(self.obs):
            self.spread.add(direction)
        self.obs.append(obs)
        self.last = pos
        self.away = 0
        self.votes[obs[2].cls] += obs[2].score
        self._cls = None
        n = len(self.obs)
        refit = self.centre is None or n <= REFIT_ALL or n % REFIT_EVERY == 0
        if not (p.use_3d and n >= 2 and refit):
            return
        if self.spread.n == n and collinear(self.spread, p.min_parallax_deg):
            self.centre, self.located = None, True
        else:
            self.centre, degenerate = fit_centre(self.obs, p.min_baseline, p.min_parallax_deg,
                                                 p.min_depth, motion.MAX_CENTRE_ERROR,
                                                 self.table())
            self.located = self.centre is not None or degenerate

    def table(self) -> RayTable:
        """The :class:`~.motion.RayTable` of ``obs``, extended by the observations added
        since the last call (``obs`` only grows, by :meth:`add`; rebuilt if it got shorter)."""
        if len(self.rays) > len(self.obs):
            self.rays = RayTable()
        self.rays.extend(self.obs[len(self.rays):])
        return self.rays


def track_detections(detections: DetectionSet, cfg: dict,
                     dropped: list[dict] | None = None) -> list[list[Observation]]:
    """Group the detections of a video into tracks of one physical object each.

    Parameters
    ----------
    detections : the video; frames in temporal order.
    cfg : the resolved configuration (``track`` section; ``degenerate`` and
        ``solver.min_depth`` for the 3D prediction).

    dropped : when given, a :func:`drop_record` is appended per class with detections below
        ``score_threshold`` (:func:`below_threshold`), then for every track dropped.

    Returns
    -------
    Tracks, each a list of ``(frame.index, frame.camera, detection)`` in frame order, ordered
    by their first frame (ties: detection order).
    """
    p = TrackParams.from_config(cfg)
    below_threshold(detections, p.score_threshold, dropped)
    tracker = Tracker(p)
    for frame in detections.frames:
        tracker.step(frame.index, frame.camera, frame.detections)
    return tracker.finished(dropped)


class Tracker:
    """The per-frame step of :func:`track_detections`, for frames that arrive one at a time
    (the online mapper). Not thread-safe.

    Attributes:
        params: the tracking parameters. tracks: every track so far, in creation order.
        frames: frames stepped so far (a frame's position in the video is its step number).
    """

    def __init__(self, params: TrackParams):
        self.params = params
        self.tracks: list[Track] = []
        self.frames = 0
        self._live: list[Track] = []      # creation order; none ended before ``frames``

    def live(self, pos: int | None = None) -> list[Track]:
        """Tracks that frame position ``pos`` (default: the next frame) may still continue:
        missed for at most ``max_gap`` frames, in creation order. A frame where a located
        track's 3D point projected outside the image (or behind the camera) is no miss, up to
        ``max_unseen`` such frames (:func:`out_of_view`); frames after the last step count as
        misses. From the next frame on it scans only the tracks live so far (a track once
        ended stays ended), so a step's cost does not grow with the number of tracks the video
        ever had."""
        pos = self.frames if pos is None else pos
        pool = self._live if pos >= self.frames else self.tracks
        p = self.params
        live = [t for t in pool if pos - t.last - 1 - min(t.away, p.max_unseen) <= p.max_gap]
        if pos == self.frames:
            self._live = live
        return live

    def step(self, index: int, camera: Camera, detections: list[Detection]) -> list[Track]:
        """Link one frame's detections (those scoring at least ``score_threshold``) to the
        live tracks or start new ones; returns the tracks that got a detection, in detection
        order."""
        p, pos = self.params, self.frames
        dets = [d for d in detections if d.score >= p.score_threshold]
        live = self.live(pos)
        aging = p.max_unseen > 0 and bool(live)
        preds = (predict_anchors(anchor_tracks(live, p), camera, p.min_depth)
                 if aging or (live and dets) else None)
        links = link(live, dets, camera, p, preds)
        if aging:
            age_unseen(live, links, preds, camera, self.params.min_mean_score)
        dirs = frame_directions(camera, dets) if p.use_3d else [None] * len(dets)
        touched = []
        for j, det in enumerate(dets):
            track = links.get(j)
            if track is None:
                track = Track([], pos)
                self.tracks.append(track)
                self._live.append(track)
            track.add((index, camera, det), pos, p, dirs[j])
            touched.append(track)
        anchor_tracks(touched, p)
        self.frames += 1
        return touched

    def finished(self, dropped: list[dict] | None = None) -> list[list[Observation]]:
        """The tracks of the frames so far as :func:`track_detections` returns them: split
        into static parts and filtered by length and score (drops recorded in ``dropped``)."""
        p = replace(self.params, min_length=min(self.params.min_length, self.frames))
        return [kept for t in self.tracks for part in static_parts(t, p, dropped)
                if keep(kept := without_weak(part, p, t.cls, dropped), p, t.cls, dropped)]


def frame_directions(camera: Camera, dets: list[Detection]) -> np.ndarray:
    """(D, 3) directions of the centre rays of one frame's detections (D may be 0)."""
    if not dets:
        return np.empty((0, 3))
    n = len(dets)
    return centre_rays(np.repeat(camera.K[None], n, axis=0),
                       np.repeat(camera.world_to_camera[None], n, axis=0),
                       np.array([d.center for d in dets]))[1]


def below_threshold(detections: DetectionSet, threshold: float,
                    dropped: list[dict] | None = None) -> None:
    """Record the detections scoring below ``threshold`` (never tracked) in ``dropped``: one
    ``below-score-threshold`` record per class (classes in alphabetical order) with all its
    frames and its detection count."""
    if dropped is None:
        return
    per_class: dict[str, list[Observation]] = defaultdict(list)
    for frame in detections.frames:
        for d in frame.detections:
            if d.score < threshold:
                per_class[d.cls].append((frame.index, frame.camera, d))
    for cls in sorted(per_class):
        _drop(dropped, "below-score-threshold", cls, per_class[cls])


def static_parts(track: Track, p: TrackParams,
                 dropped: list[dict] | None = None) -> list[list[Observation]]:
    """A finished track, or (with ``use_3d``) the parts of it that one static 3D point
    explains within :data:`MAX_STATIC_ERROR` (:func:`~.split.split_track`: a track that
    jumped to a neighbour is split, not dropped). Detections that fit no part are recorded in
    ``dropped`` as ``not-static``."""
    if not p.use_3d or MAX_STATIC_ERROR is None:
        return [track.obs]
    table, pos = track.table(), {id(o): k for k, o in enumerate(track.obs)}

    def error(part: list[Observation]) -> float:      # parts are runs of track.obs
        k = pos.get(id(part[0]), -1) if part else -1
        run = k >= 0 and pos.get(id(part[-1])) == k + len(part) - 1
        rows = table.take(slice(k, k + len(part))) if run else None
        return static_error(part, p.min_baseline, p.min_depth, rows)

    parts = split_track(track.obs, error, MAX_STATIC_ERROR)
    used = {id(o) for part in parts for o in part}
    rest = [o for o in track.obs if id(o) not in used]
    if rest:
        _drop(dropped, "not-static", track.cls, rest)
    return parts


def keep(obs: list[Observation], p: TrackParams, cls: str = "",
         dropped: list[dict] | None = None) -> bool:
    """Whether a finished (static) track or part of class ``cls`` is kept: long enough and
    confident enough. A dropped one is recorded in ``dropped`` with its reason
    (``too-short``, ``low-score``)."""
    if len(obs) < p.min_length:
        return _drop(dropped, "too-short", cls, obs)
    if float(np.mean([d.score for _, _, d in obs])) < p.min_mean_score:
        return _drop(dropped, "low-score", cls, obs)
    return True


def without_weak(obs: list[Observation], p: TrackParams, cls: str = "",
                 dropped: list[dict] | None = None) -> list[Observation]:
    """``obs`` without the detections scoring below ``min_relative_score`` times the median
    score of ``obs`` (recorded in ``dropped``, reason ``weak-in-track``): a false positive
    linked into a well-detected track (scores about 0.25 against 0.9) pulls its solution and
    its class and CAD votes, where given association never sees it."""
    if p.min_relative_score <= 0 or len(obs) < 2:
        return obs
    scores = np.array([d.score for _, _, d in obs])
    weak = scores < p.min_relative_score * np.median(scores)
    if not weak.any():
        return obs
    _drop(dropped, "weak-in-track", cls, [o for o, w in zip(obs, weak) if w])
    return [o for o, w in zip(obs, weak) if not w]


def drop_record(stage: str, reason: str, cls: str, obs: list[Observation]) -> dict:
    """A JSON-ready record of detections that became no object (alignments.json ``dropped``):
    ``stage`` (track, merge), ``reason`` code, ``class``, ``n_detections``, ``frames``,
    ``mean_score``."""
    return {"stage": stage, "reason": reason, "class": cls, "n_detections": len(obs),
            "frames": sorted({int(k) for k, _, _ in obs}),
            "mean_score": round(float(np.mean([d.score for _, _, d in obs])), 4)}


def _drop(dropped: list[dict] | None, reason: str, cls: str, obs: list[Observation]) -> bool:
    """Record a dropped track (when ``dropped`` is a list); always False."""
    if dropped is not None:
        dropped.append(drop_record("track", reason, cls, obs))
    return False


def anchor_tracks(tracks: list[Track], p: TrackParams) -> list[Anchor]:
    """The :class:`~.anchors.Anchor` of each track: its cached one, else computed (those of
    all such tracks at once) and cached."""
    out = [t.anchor(p) for t in tracks]
    stale = [i for i, a in enumerate(out) if a is None]
    if stale:
        fresh = anchors([tracks[i].obs[-1] for i in stale], [tracks[i].centre for i in stale],
                        p.use_3d, p.min_depth)
        for i, a in zip(stale, fresh):
            tracks[i].set_anchor(a, p)
            out[i] = a
    return out


def age_unseen(live: list[Track], links: dict[int, Track], preds: Predictions,
               camera: Camera, min_score: float = 0.0) -> None:
    """Count a frame out of view (``Track.away``) for each located live track that got no
    detection in it while its prediction was out of view (:func:`out_of_view`), unless its
    mean detection score is below ``min_score`` (``track.min_mean_score``: a track that weak
    would be dropped at the end; waiting, a false positive would take a re-entering object's
    detections)."""
    linked = {id(t) for t in links.values()}
    for t, away in zip(live, out_of_view(preds, camera)):
        if away and t.located and id(t) not in linked and t.mean_score >= min_score:
            t.away += 1


def out_of_view(preds: Predictions, camera: Camera) -> np.ndarray:
    """(T,) bool: the prediction reprojects a 3D point (the triangulated centre, or before
    that the point on the newest centre ray at its single-view depth) that lies behind (or
    nearer than ``min_depth`` to) the camera or outside the image: the object left the view,
    so a frame without its detection is no evidence that the track ended."""
    inside = ((preds.centre >= 0) & (preds.centre <= [camera.width, camera.height])).all(1)
    point = np.array([k != "2d" for k in preds.kinds], dtype=bool)
    return point & ~(preds.seen & inside)


def link(tracks: list[Track], dets: list[Detection], camera: Camera,
         p: TrackParams, preds: Predictions | None = None) -> dict[int, Track]:
    """One-to-one links of a frame's detections to live tracks: detection index -> track.
    ``preds``: the tracks' :func:`~.anchors.predict_anchors` in ``camera``, if the caller
    has them."""
    if not tracks or not dets:
        return {}
    if preds is None:
        preds = predict_anchors(anchor_tracks(tracks, p), camera, p.min_depth)
    if len(tracks) + len(dets) > DENSE_MAX and p.min_iou > 0:
        return sparse_link(tracks, dets, preds.as_list(), camera, p)
    cost, ok, iou = link_terms(preds, dets, camera, p.min_iou, p.max_centre_dist)
    cost, ok = class_gate(cost, ok, tracks, dets, preds, p, iou)
    rows, cols = assign(np.where(ok, cost, GATED))
    return {int(c): tracks[r] for r, c in zip(rows, cols) if ok[r, c]}


def sparse_link(tracks: list[Track], dets: list[Detection], preds: list[Prediction | None],
                camera: Camera, p: TrackParams) -> dict[int, Track]:
    """:func:`link` for a large frame: the same gates and costs, evaluated only on the pairs
    that can pass them (:func:`gated_pairs`), and the same optimum by :func:`assign_sparse`."""
    rows, cols = gated_pairs(preds, dets, camera, p.max_centre_dist)
    if not len(rows):
        return {}
    cost, ok = pair_cost(tracks, preds, dets, camera, p, rows, cols)
    rows, cols, cost = rows[ok], cols[ok], cost[ok]
    linked_rows, linked_cols = assign_sparse(len(tracks), len(dets), rows, cols, cost)
    return {int(c): tracks[r] for r, c in zip(linked_rows, linked_cols)}


def gated_pairs(preds: list[Prediction | None], dets: list[Detection], camera: Camera,
                max_centre_dist: float, k: int = SPARSE_K) -> tuple[np.ndarray, np.ndarray]:
    """(P,) track rows and (P,) detection columns of the pairs that may pass the gate of
    :func:`link_cost`: for each seen track, the ``k`` detections
    with the nearest box centres among those whose boxes may overlap its box (IoU > 0; the
    class-switch IoU gate needs overlap too), and the ``k`` nearest centres within the
    distance gate. Exact whenever no track has more than ``k`` of either; in a frame crowded
    beyond that, a track's far-off candidates are left out (they would cost more)."""

    k = k or SPARSE_K
    seen = np.array([i for i, q in enumerate(preds) if q is not None], dtype=int)
    if not len(seen):
        return np.empty(0, int), np.empty(0, int)
    det_boxes = np.stack([d.box for d in dets])
    det_half = np.hypot(*(det_boxes[:, 2:] - det_boxes[:, :2]).T) / 2
    pred_boxes = np.stack([preds[i].box for i in seen])
    pred_half = np.hypot(*(pred_boxes[:, 2:] - pred_boxes[:, :2]).T) / 2
    diag = float(np.hypot(camera.width, camera.height))
    pad = 1 + 1e-9
    near_box = _nearest(det_boxes, pred_boxes, (pred_half + det_half.max()) * pad + 1e-9, k)
    near_centre = _nearest(np.stack([d.center for d in dets]),
                           np.stack([preds[i].centre for i in seen]),
                           np.full(len(seen), max_centre_dist * diag * pad + 1e-9), k, True)
    rows = np.concatenate([np.repeat(seen, near_box.shape[1]),
                           np.repeat(seen, near_centre.shape[1])])
    cols = np.concatenate([near_box.ravel(), near_centre.ravel()])
    keep = cols < len(dets)
    pairs = np.unique(np.stack([rows[keep], cols[keep]], axis=1), axis=0)
    return pairs[:, 0], pairs[:, 1]


def _nearest(targets: np.ndarray, queries: np.ndarray, radius: np.ndarray, k: int,
             points: bool = False) -> np.ndarray:
    """(Q, k') indices of the ``k`` nearest targets (box centres of (N, 4) boxes, or (N, 2)
    points) within ``radius[q]`` of each query's; ``N`` where there are fewer."""
    from scipy.spatial import cKDTree

    def mid(b: np.ndarray) -> np.ndarray:
        return b if points else (b[:, :2] + b[:, 2:]) / 2

    k = min(k, len(targets))
    dist, idx = cKDTree(mid(targets)).query(mid(queries), k=k)
    dist, idx = dist.reshape(len(queries), k), idx.reshape(len(queries), k)
    return np.where(dist <= radius[:, None], idx, len(targets))


def pair_cost(tracks: list[Track], preds: list[Prediction | None], dets: list[Detection],
              camera: Camera, p: TrackParams, rows: np.ndarray,
              cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P,) link cost and gate of the pairs ``(rows[k], cols[k])`` (every row's prediction
    exists): :func:`link_cost` and :func:`class_gate` evaluated on those pairs only."""
    boxes = np.stack([preds[i].box for i in rows])
    det_boxes = np.stack([dets[j].box for j in cols])
    iou = row_iou(boxes, det_boxes)
    centres = np.stack([preds[i].centre for i in rows])
    dist = np.linalg.norm(centres - np.stack([dets[j].center for j in cols]), axis=1)
    dist = dist / float(np.hypot(camera.width, camera.height))
    reach = np.array([p.max_centre_dist * (TRIANGULATED_REACH if preds[i].kind ==
                                           "triangulated" else 1.0) for i in rows])
    ok = (iou >= p.min_iou) | (dist <= reach)
    cost = (1.0 - iou) + np.minimum(dist / max(p.max_centre_dist, 1e-9), 1.0)
    classes = [t.cls for t in tracks]
    same = np.array([classes[i] == dets[j].cls for i, j in zip(rows, cols)])
    if not p.class_switch:
        return cost, ok & same
    return (np.where(same, cost, cost + float(p.class_switch_cost)),
            ok & (same | (iou >= p.class_switch_iou)))


def assign_sparse(T: int, D: int, rows: np.ndarray, cols: np.ndarray,
                  cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`assign` of a (T, D) problem given only its allowed links ``(rows[k], cols[k])``
    at ``cost[k]`` (unique pairs): the same augmented problem as a sparse graph.

    Besides the links and the unlinked diagonals, the dummy block holds only the transposes of
    the links (a linked pair's two dummies pair up), which leaves the optimum unchanged; every
    weight is shifted by 1 (each perfect matching has T + D edges), so none is zero.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    r = np.concatenate([rows, np.arange(T), T + np.arange(D), T + cols])
    c = np.concatenate([cols, D + np.arange(T), np.arange(D), D + rows])
    w = np.concatenate([cost, np.full(T + D, UNLINKED), np.zeros(len(rows))]) + 1.0
    graph = coo_matrix((w, (r, c)), shape=(T + D, D + T)).tocsr()
    row_ind, col_ind = min_weight_full_bipartite_matching(graph)
    real = (row_ind < T) & (col_ind < D)
    return row_ind[real], col_ind[real]


def same_class(track_classes: list[str], det_classes: list[str]) -> np.ndarray:
    """(T, D) bool: track ``i``'s class is detection ``j``'s."""
    code: dict[str, int] = {}
    t = np.array([code.setdefault(c, len(code)) for c in track_classes])
    d = np.array([code.setdefault(c, len(code)) for c in det_classes])
    return t[:, None] == d[None, :]


def class_gate(cost: np.ndarray, ok: np.ndarray, tracks: list[Track], dets: list[Detection],
               preds: list[Prediction | None] | Predictions, p: TrackParams,
               iou: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Apply the class gate to the (T, D) link costs and gate of :func:`link_cost`.

    A detection of the track's class links as before. One of another class links only with
    ``class_switch``, at ``class_switch_cost`` more, and only when its box overlaps the
    track's predicted box by ``class_switch_iou`` or more: a per-frame network's class
    confusions then stay on their object instead of starting tracks of their own.
    ``iou``: the (T, D) IoU of the predicted and detected boxes, if the caller has it.
    """
    same = same_class([t.cls for t in tracks], [d.cls for d in dets])
    if not p.class_switch:
        return cost, ok & same
    if iou is None:
        boxes = (preds if isinstance(preds, Predictions) else Predictions.of(preds)).box
        iou = iou_matrix(boxes, np.array([d.box for d in dets]))
    overlap = iou >= p.class_switch_iou
    return (np.where(same, cost, cost + float(p.class_switch_cost)),
            ok & (same | overlap))


def assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost partial assignment of a (T, D) cost matrix: (rows, cols) of the links.

    Every row and column may also stay unlinked at cost :data:`UNLINKED`, so a link costing
    more than ``2 * UNLINKED`` is never made, and one good link is never traded for two poor
    ones just to link more (which a plain square assignment with large gated costs does).
    """
    T, D = cost.shape
    full = np.full((T + D, D + T), GATED)
    full[:T, :D] = cost
    full[:T, D:][np.diag_indices(T)] = UNLINKED
    full[T:, :D][np.diag_indices(D)] = UNLINKED
    full[T:, D:] = 0.0
    rows, cols = linear_sum_assignment(full)
    real = (rows < T) & (cols < D)
    return rows[real], cols[real]


def link_cost(preds: list[Prediction | None] | Predictions, dets: list[Detection],
              camera: Camera, min_iou: float,
              max_centre_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Geometric cost and gate of linking each prediction to each detection.

    Parameters
    ----------
    preds : T predictions (None: the track cannot be seen in this frame), or their
        :class:`~.anchors.Predictions`.
    dets : D detections. camera : the frame's camera (for the image diagonal).

    Returns
    -------
    cost : (T, D) ``(1 - IoU) + min(d / max_centre_dist, 1)`` in [0, 2], ``d`` the centre
        distance over the image diagonal. ok : (T, D) bool, ``IoU >= min_iou or d <= reach``
        with ``reach = max_centre_dist``, times :data:`TRIANGULATED_REACH` for a
        triangulated prediction.
    """
    return link_terms(preds, dets, camera, min_iou, max_centre_dist)[:2]


def link_terms(preds: list[Prediction | None] | Predictions, dets: list[Detection],
               camera: Camera, min_iou: float,
               max_centre_dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`link_cost`'s cost and gate, and the (T, D) IoU they came from."""
    q = preds if isinstance(preds, Predictions) else Predictions.of(preds)
    seen, boxes, centres = q.seen, q.box, q.centre
    iou = iou_matrix(boxes, np.array([d.box for d in dets]))
    diag = float(np.hypot(camera.width, camera.height))
    dist = np.linalg.norm(centres[:, None] - np.array([d.center for d in dets])[None], axis=2)
    dist = dist / diag
    reach = np.where(q.triangulated, max_centre_dist * TRIANGULATED_REACH,
                     max_centre_dist * 1.0)
    ok = ((iou >= min_iou) | (dist <= reach[:, None])) & seen[:, None]
    return (1.0 - iou) + np.minimum(dist / max(max_centre_dist, 1e-9), 1.0), ok, iou
