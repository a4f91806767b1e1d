"""The online mapper: frames in one at a time, objects out as they become observable.

Per frame (:meth:`OnlineMapper.add_frame`): the frame is validated like a frame of a
detections.json file (nothing changes on a bad one), its detections are associated by the
tracker's per-frame step, and one ``gtsam.ISAM2`` holds the live objects. The iSAM2 would
re-linearise every Python factor of an object each time the object gets a new one (it does
for all factors of the affected cliques), so an object's terms enter it as one Gaussian
summary: all its detections' terms (:func:`~vid2cad_fg.graph.add_object_factors`, stacked
over frames, on the object's own :class:`~vid2cad_fg.graph.ObjectKeys`) linearised at its
estimate, a ``LinearContainerFactor`` the iSAM2 re-linearises in C++. Every
``online.linearize_every`` frames (objects staggered) an object with new detections gets a
new summary at its current estimate, replacing the old one (``removeFactorIndices``): one
Gauss-Newton step of its whole problem; detections older than the last ``online.window``
stay linearised where they left the window, so the cost of a turn is bounded in time.

A track enters the estimator once it has ``online.min_detections`` detections and is
constrained (centre rays with enough baseline and parallax, ``degenerate.*``, or a predicted
scale with the box term), initialised by the batch per-object solve of its detections so far
(at most ``online.start_iterations`` iterations, ``online.max_new_per_frame`` per frame). An
object whose tracks all ended (missed for more than ``track.max_gap`` frames in view; up to
``track.max_unseen`` frames out of view are no misses) is frozen: its
estimate is kept and its factors leave the iSAM2, so the cost of a frame does not grow with
the video's length. A new or ended object that matches another of its class (the merge
gates ``merge.t``, ``r_deg``, ``s``) and never shares a frame with it is merged into it (both
objects' factors removed, one object re-created from all their detections).

:meth:`OnlineMapper.result` is the alignments.json document of the objects so far (online
estimates, no scene priors); :meth:`OnlineMapper.finish` solves the finished tracks as the
batch solve does and runs its final passes.
"""

from __future__ import annotations

import copy
import logging
import operator
import statistics
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import gtsam
import numpy as np

from ..associate.tracker import Observation, TrackParams, drop_record
from ..cad.vote import CadVoter, RunningVote, vote_class
from ..core.config import check_recommendation, default_config, merge
from ..core.errors import ConfigError, InputError, SolverError
from ..core.geometry import matrix_to_quat
from ..core.rays import centre_rays, geometry_status
from ..core.types import DetectionSet, Frame
from ..graph import (
    ObjectKeys,
    ObjectProblem,
    ObjectResult,
    add_object_factors,
    add_weak_priors,
    box_mask,
    insert_auxiliaries,
    insert_object_values,
    object_estimate,
)
from ..graph.frame_terms import SPLIT_CENTRE_TERMS
from ..graph.problem import build_problem
from ..graph.scene import PER_FRAME
from ..graph.solve import object_cost, solve_object
from ..graph.stacked import StackedBatch, information_factor
from ..io.detections import parse_frame, parse_header
from ..merge.cluster import ClusterThresholds, Estimate, same_object
from ..pipeline import SolveResult, build_problems, final_passes, object_json
from .association import AutoAssociation, GivenAssociation
from .cameras import OnlineCameras
from .covariance import object_covariance_online
from .start import start_solve

log = logging.getLogger(__name__)

YOUNG = 2
"""An object with n detections in its estimate is re-linearised every n // YOUNG frames
(at least every frame, at most every ``online.linearize_every``): young objects, whose
estimates move most, more often."""
REVOTE_EVERY = 8
HOLD = 1e6          # whitened weight pinning a held camera's step (its sigma: 1 / HOLD)
"""A live object's CAD is re-voted on every this many detections (and whenever its class
vote changes); a changed vote re-creates the object with the new CAD."""


@dataclass
class OnlineUpdate:
    """What one :meth:`OnlineMapper.add_frame` changed, by object id (the ``id`` of the
    objects of :meth:`OnlineMapper.result`).

    Attributes:
        frame: the frame's ``index``.
        created: objects that entered the estimator (one merged into an older object in the
            same frame is listed under ``merged`` only). :meth:`OnlineMapper.result` may
            still leave out an object of too low a mean score, as the batch solve does.
        updated: objects that got this frame's detections (or were re-created).
        merged: ``{"into": id, "from": [ids]}`` per online merge (``from`` ids are gone).
        dropped: objects no longer in the result (merged into another).
        frozen: objects whose tracks ended: their estimate stays as it is until finish().
        seconds: wall time of the call.
    """

    frame: int
    created: list[int] = field(default_factory=list)
    updated: list[int] = field(default_factory=list)
    merged: list[dict] = field(default_factory=list)
    dropped: list[int] = field(default_factory=list)
    frozen: list[int] = field(default_factory=list)
    seconds: float = 0.0

    def to_json(self) -> dict:
        """The update as a JSON-ready dict."""
        return asdict(self)


@dataclass
class _Object:
    """One object of the map: its tracks, CAD and estimate (iSAM2 keys while live)."""

    id: int
    tracks: list[int]
    cls: str
    cad_id: str | None
    first_frame: int
    result: ObjectResult                # the latest estimate (R, centre, s, t, q, ...)
    keys: ObjectKeys | None = None      # None: frozen (not in the iSAM2)
    factors: list[int] = field(default_factory=list)   # iSAM2 indices: weak priors, summary
    summary: int | None = None          # iSAM2 index of the linearised terms (one factor)
    pending: int = 0                    # detections not yet in the summary
    history: gtsam.LinearContainerFactor | None = None   # the first ``retired`` detections
    retired: int = 0                    # ... linearised once, when they left the window
    included: int = 0                   # detections in the estimate (the first ones)
    updates: int = 0


class _At(NamedTuple):
    """An estimate to linearise at: (3, 3) ``R``, (3,) box ``centre``, (3,) scale ``s``
    (an :class:`~vid2cad_fg.graph.ObjectResult` serves too)."""

    R: np.ndarray
    centre: np.ndarray
    s: np.ndarray


@dataclass
class _Batch:
    """The new factors and values of one iSAM2 update, who owns them, and the removals."""

    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    values: gtsam.Values = field(default_factory=gtsam.Values)
    owners: list[tuple[int, int, bool]] = field(default_factory=list)
    # (object id, n factors, whether they are the object's summary)
    remove: list[int] = field(default_factory=list)

    def empty(self) -> bool:
        return self.graph.size() == 0 and not self.remove


class OnlineMapper:
    """Incremental object mapping for a SLAM system that delivers posed frames in order.

    Not thread-safe: use one mapper per thread (or guard it with a lock). It never prints;
    it logs to ``vid2cad_fg.online.mapper``.

    Args:
        header: a detections.json document without ``frames`` (format, version, scene,
            boxes, cad_models, solver_config), validated as in the file.
        config: a partial configuration merged over the defaults and the header's
            ``solver_config`` (``solver.method`` must be ``fg``).
        base_dir: the folder ``cad_models[].path`` are relative to (and must stay under).
        cad_roots: further folders CAD files may lie under.
        source: the name error messages give the input.

    Raises:
        InputError: a bad header (or CAD file: every model is read here, so that no frame
            fails on one later). ConfigError: a bad configuration.
    """

    def __init__(self, header: dict, config: dict | None = None,
                 base_dir: str | Path = ".", cad_roots: tuple = (), source: str = "<online>"):
        self.source = source
        self.header: DetectionSet = parse_header(header, file=source, base_dir=Path(base_dir),
                                                 cad_roots=cad_roots)
        check_recommendation(self.header.solver_config)
        self.config = merge(merge(default_config(), self.header.solver_config), config or {})
        if self.config["solver"]["method"] != "fg":
            raise ConfigError("the online mapper solves with solver.method fg, not "
                              f"'{self.config['solver']['method']}'")
        self._cameras = OnlineCameras(self.config) if self.config["cameras"]["refine"] else None
        online = self.config["online"]
        self._quick = merge(self.config, {"solver": {
            "covariance": False, "max_iterations": int(online["start_iterations"])}})
        self._models = _load_models(self.header, self.config["cad"]["vertex_count"])
        self._voter = CadVoter(self.header.cad_models, self.config["cad_vote"]["use_shape_code"])
        self._votes: dict[int, RunningVote] = {}   # track key -> the votes of its detections
        self._stacked = self.config["solver"]["centre_term"] in SPLIT_CENTRE_TERMS
        self._cache: dict[int, tuple] = {}   # object id -> (observations, problem, rays, mask)
        self._assoc = _association(self.config, source)
        self._isam = gtsam.ISAM2(_isam_params(self.config["online"]))
        self._objects: dict[int, _Object] = {}
        self._live: set[int] = set()         # ids of the objects in the iSAM2
        self._waiting: dict[int, None] = {}  # tracks without an object, oldest first
        self._of_track: dict[int, int] = {}
        self._below: dict[str, list[Observation]] = {}
        self._next_id = self._next_slot = 0
        self._last: Frame | None = None
        self._time: float | None = None      # the latest frame time so far
        self.frames = 0
        self.latencies: list[float] = []

    # --- frames -------------------------------------------------------------------------

    def add_frame(self, frame: dict) -> OnlineUpdate:
        """Add one element of detections.json ``frames`` (index, K, width, height,
        camera_to_world or world_to_camera, detections); returns what changed.

        Raises:
            InputError: the frame breaks a rule of docs/formats.md, or its ``index`` is not
                above the previous frame's (or its ``time`` below); the JSON path is
                ``frames[N]...`` with N the number of frames accepted so far (the frame's
                position in a file). The mapper is then exactly as before the call.
        """
        start = time.perf_counter()
        parsed = self._validated(frame)
        update = OnlineUpdate(parsed.index)
        self._note_below(parsed)
        touched = self._assoc.step(parsed.index, parsed.camera, parsed.detections)
        self._last, self.frames = parsed, self.frames + 1
        self._time = parsed.time if parsed.time is not None else self._time
        batch = _Batch()
        if self._cameras is not None:                # camera keys before any object factor
            self._cameras.add_frame(batch.values, parsed, self._isam)
        self._freeze_ended(batch, update)
        new: dict[int, list[Observation]] = {}
        for key, obs in touched:
            oid = self._of_track.get(key)
            if oid is None:
                self._waiting[key] = None
            else:
                new.setdefault(oid, []).append(obs)
        self._create_waiting(parsed.index, batch, update)
        for oid, obs in new.items():
            self._extend(self._objects[oid], obs, batch, update)
        self._relinearise_due(batch)
        if self._cameras is not None:                # after the objects' (see _commit)
            self._cameras.add_factors(batch.graph)
        self._commit(batch)
        if self.config["online"]["merge"]:
            self._merge_new(update)
        update.created = [i for i in update.created if i in self._objects]  # not merged away
        update.updated = [i for i in dict.fromkeys(update.updated) if i not in update.created
                          and i in self._objects]
        update.seconds = time.perf_counter() - start
        self.latencies.append(update.seconds)
        return update

    def _validated(self, frame: dict) -> Frame:
        """The parsed frame, or InputError (nothing is changed before this returns)."""
        parsed = parse_frame(frame, self.frames, self.header.boxes, self.source)
        where = f"frames[{self.frames}]"
        if self._last is not None and parsed.index <= self._last.index:
            raise InputError(self.source, f"{where}.index", "a frame index above "
                             f"{self._last.index} (frames in order, each index once)",
                             parsed.index)
        if parsed.time is not None and self._time is not None and parsed.time < self._time:
            raise InputError(self.source, f"{where}.time", f"a time >= {self._time} (frames "
                             "in temporal order)", parsed.time)
        return parsed

    def _note_below(self, frame: Frame) -> None:
        """Keep the detections below the tracker's score threshold (dropped records)."""
        if not isinstance(self._assoc, AutoAssociation):
            return
        threshold = self._assoc.params.score_threshold
        for det in frame.detections:
            if det.score < threshold:
                self._below.setdefault(det.cls, []).append((frame.index, frame.camera, det))

    # --- objects entering, growing, ending ----------------------------------------------

    def _create_waiting(self, frame: int, batch: _Batch, update: OnlineUpdate) -> None:
        """Try the tracks without an object that got a detection (or wait for a start solve),
        oldest first, at most ``online.max_new_per_frame`` start solves per frame (the
        others wait for the next frame), so that many objects appearing at once do not stall
        one frame."""
        budget = int(self.config["online"]["max_new_per_frame"])
        for key in list(self._waiting):
            if budget <= 0:
                return
            solved = self._try_create(key, frame, batch, update)
            del self._waiting[key]
            budget -= solved

    def _try_create(self, key: int, frame: int, batch: _Batch, update: OnlineUpdate) -> bool:
        """Let track ``key`` enter the estimator if it has enough detections and is
        constrained; its start is the batch per-object solve of its detections so far
        (at most ``online.start_iterations`` iterations). Whether it ran that solve."""
        obs = self._assoc.observations(key)
        if len(obs) < int(self.config["online"]["min_detections"]):
            return False
        run = self._running(key)
        cls = run.cls()
        cad_id = run.cad(cls)
        problem = self._problem(obs, cls, cad_id)
        rays = _rays(problem)
        if not self._constrained(problem, rays):
            return False
        start = start_solve(problem, self._quick, rays=rays)
        if start.result.status == "numerical-failure":
            log.debug("track %d stays pending: its solve failed", key)
            return True
        obj = _Object(self._next_id, [key], cls, cad_id, frame, start.result)
        self._next_id += 1
        self._objects[obj.id] = obj
        self._of_track[key] = obj.id
        self._insert(obj, problem, batch, start.information, rays)
        update.created.append(obj.id)
        log.debug("object %d (%s) created at frame %d from %d detections", obj.id, cls, frame,
                  len(obs))
        return True

    def _constrained(self, problem: ObjectProblem, rays: tuple[np.ndarray, np.ndarray]) -> bool:
        """Enough baseline and parallax between the centre rays ((N, 3) origins and
        directions), or a predicted scale that the box term turns into a depth."""
        sol, deg = self.config["solver"], self.config["degenerate"]
        origins, dirs = rays
        if geometry_status(origins, dirs, deg["min_baseline"], deg["min_parallax_deg"]) is None:
            return True
        return bool(sol["use_scale_prior"] and sol["use_box_term"] and problem.has_scale.any())

    def _extend(self, obj: _Object, obs: list[Observation], batch: _Batch,
                update: OnlineUpdate) -> None:
        """Add a known object's new detections (of one frame): their factors, or the whole
        object re-created when the class / CAD vote changed or it was frozen."""
        n = sum(len(self._assoc.observations(k)) for k in obj.tracks)
        cls, cad_id = obj.cls, obj.cad_id
        run = self._running(obj.tracks[0]) if len(obj.tracks) == 1 else None
        if any(d.cls != cls for _, _, d in obs):     # else the score-weighted vote stands
            cls = run.cls() if run is not None else \
                vote_class([d for _, _, d in self._observations(obj)])
        if cls != obj.cls or n % REVOTE_EVERY < len(obs):
            if run is not None:                      # a single track's running sums
                cls = run.cls()
                cad_id = run.cad(cls)
            else:
                cls, cad_id = self._vote(self._observations(obj))
        if obj.keys is None or (cls, cad_id) != (obj.cls, obj.cad_id):
            obj.cls, obj.cad_id = cls, cad_id
            self._recreate(obj, self._observations(obj), batch)
        else:
            obj.pending += len(obs)
        update.updated.append(obj.id)

    def _freeze_ended(self, batch: _Batch, update: OnlineUpdate) -> None:
        """Freeze the live objects none of whose tracks the next frame can continue."""
        live_tracks = self._assoc.live()
        for oid in sorted(self._live):
            obj = self._objects[oid]
            if not live_tracks.intersection(obj.tracks):
                obj.result = self._settled(obj)
                self._take_out(obj, batch)
                update.frozen.append(obj.id)

    def _take_out(self, obj: _Object, batch: _Batch) -> None:
        """Remove a live object's factors from the estimator (in the next update)."""
        batch.remove += obj.factors
        obj.keys, obj.factors, obj.summary, obj.pending = None, [], None, 0
        self._live.discard(obj.id)
        self._cache.pop(obj.id, None)

    # --- the iSAM2 ------------------------------------------------------------------------

    def _insert(self, obj: _Object, problem: ObjectProblem, batch: _Batch,
                information: tuple | None = None, rays: tuple | None = None) -> None:
        """Put a live object into the next update on fresh keys, at ``obj.result``: its
        weak priors and the summary of all its terms linearised there (``information``:
        ``(G, g, f)`` of the terms there when its start solve evaluated them, used on the
        numpy path while all the detections are in the window; ``rays``: the problem's centre
        rays when known)."""
        obj.keys = ObjectKeys.for_object(self._next_slot)
        self._next_slot += 1
        self._live.add(obj.id)
        obj.factors, obj.summary, obj.pending = [], None, 0
        obj.history, obj.retired = None, 0
        r = obj.result
        insert_object_values(batch.values, r.R, r.centre, r.s, obj.keys)
        before = batch.graph.size()
        add_weak_priors(batch.graph, obj.keys)
        batch.owners.append((obj.id, batch.graph.size() - before, False))
        window = max(int(self.config["online"]["window"]), 1)
        if information is None or self._cameras is not None or not self._stacked or \
                problem.n > 2 * window:
            self._add_summary(obj, problem.observations, r, batch)
            return
        values = _values(obj, r)
        linear = _with_history(obj, information_factor(obj.keys, *information), values)
        self._put_summary(obj, linear, values, problem.n, batch)
        self._keep(obj, problem.observations, problem, rays)   # as the summary's evaluation

    def _add_summary(self, obj: _Object, obs: list[Observation], at: ObjectResult | _At,
                     batch: _Batch) -> None:
        """:meth:`_add_summaries` of one object."""
        self._add_summaries([(obj, obs, at)], batch)

    def _add_summaries(self, todo: list[tuple[_Object, list[Observation], ObjectResult | _At]],
                       batch: _Batch) -> None:
        """Per ``(object, observations, estimate)`` of ``todo``: the object's terms linearised
        at the estimate ``at`` (Huber weights there) as one Gaussian factor on its three keys:
        a ``LinearContainerFactor`` of a ``HessianFactor``, which the iSAM2 re-linearises in
        C++ (no Python call). The detections ``obs`` (all of the object's, in order) of the
        last ``online.window`` or so are linearised anew each time; older ones were linearised
        once, when they left the window (``obj.history``), so the cost of a turn does not grow
        with the track's length. The previous summary leaves in the same update. The objects'
        terms are evaluated together (:meth:`_retire_and_linearise`)."""
        window = max(int(self.config["online"]["window"]), 1)
        values = [_values(obj, at) for obj, _, at in todo]
        ends = {i: len(obs) - window for i, (obj, obs, _) in enumerate(todo)
                if len(obs) - obj.retired > 2 * window}       # the oldest rows leave the window
        old = [(todo[i][0], todo[i][1], (todo[i][0].retired, end), todo[i][2], values[i])
               for i, end in ends.items()]
        new = [(obj, obs, (ends.get(i, obj.retired), len(obs)), at, values[i])
               for i, (obj, obs, at) in enumerate(todo)]
        linears = self._retire_and_linearise(old, new)
        for (obj, obs, _), v, linear in zip(todo, values, linears):
            self._put_summary(obj, linear, v, len(obs), batch)

    def _put_summary(self, obj: _Object, linear: gtsam.GaussianFactorGraph,
                     values: gtsam.Values, n: int, batch: _Batch) -> None:
        """The object's summary of its first ``n`` detections, ``linear`` at ``values``,
        into the next update in place of its previous one."""
        if obj.summary is not None:
            batch.remove.append(obj.summary)
            obj.factors.remove(obj.summary)
        batch.graph.add(gtsam.LinearContainerFactor(gtsam.HessianFactor(linear), values))
        batch.owners.append((obj.id, 1, True))
        obj.pending, obj.included = 0, n

    def _settled(self, obj: _Object) -> ObjectResult:
        """The estimate of a live object about to leave the iSAM2, with the detections not
        yet in its summary: one more Gauss-Newton step of its terms (and weak priors)."""
        at = self._estimate(obj)
        if not obj.pending:
            return at
        obs = self._observations(obj)
        values = gtsam.Values()
        insert_object_values(values, at.R, at.centre, at.s, obj.keys)
        mine = gtsam.Values()                       # the object's keys only
        insert_object_values(mine, at.R, at.centre, at.s, obj.keys)
        priors = gtsam.NonlinearFactorGraph()
        add_weak_priors(priors, obj.keys)
        try:
            linear = self._linear(obj, obs, (obj.retired, len(obs)), at, values,
                                  fixed_cameras=self._cameras is not None)
            linear.push_back(priors.linearize(mine))
            stepped = mine.retract(linear.optimize())
        except RuntimeError:            # an indeterminate step: keep the estimate
            return at
        obj.included = len(obs)
        return self._estimate(obj, stepped)

    def _linear(self, obj: _Object, obs: list[Observation], rows: tuple[int, int],
                at: ObjectResult | _At, values: gtsam.Values,
                fixed_cameras: bool = False) -> gtsam.GaussianFactorGraph:
        """The terms of ``obs[lo:hi]`` (``rows``; ``obs``: all the object's observations;
        stacked over frames) and ``obj.history`` linearised at ``values`` (= ``at``), the
        ``paper`` form's auxiliaries eliminated. With ``cameras.refine`` the current
        estimates of the cameras the terms touch are inserted into ``values`` and their keys
        stay in the result, unless ``fixed_cameras``: then every camera is held at that
        estimate (the new terms are built on it, the history's camera steps are pinned to
        zero before they are eliminated). Without ``cameras.refine``, for the split centre
        terms: one numpy evaluation of the stacked terms (:class:`StackedBatch`, on the
        object's cached arrays), the same linearisation."""
        if self._cameras is None and self._stacked:
            return self._stacked_linears([(obj, obs, rows, at, values)])[0]
        keys, problem = obj.keys, self._problem(obs[rows[0]:rows[1]], obj.cls, obj.cad_id)
        graph = gtsam.NonlinearFactorGraph()
        own = {keys.rot, keys.centre, keys.logscale}
        if self._cameras is None or fixed_cameras:
            if self._cameras is not None:
                problem = self._cameras.current(problem, self._isam)
            add_object_factors(graph, problem, self.config, keys=keys)
        else:                                       # the cameras' keys stay in the summary
            self._cameras.add_object_factors(graph, problem, keys, np.arange(problem.n))
        if obj.history is not None:
            graph.add(obj.history)
        cameras: set[int] = set()
        if self._cameras is not None:               # their estimates join ``values``
            cameras = self._cameras.insert_current(values, graph, self._isam)
            if not fixed_cameras:
                own |= cameras
        point = values
        if self.config["solver"]["centre_term"] == "paper":
            point = gtsam.Values(values)
            started = problem if self._cameras is None else \
                self._cameras.current(problem, self._isam)
            insert_auxiliaries(point, started, at.centre, self.config["solver"]["min_depth"],
                               keys)
        linear = graph.linearize(point)
        if fixed_cameras:                           # the cameras' steps held at zero
            for key in cameras:
                linear.push_back(_held(key))
        aux = [k for k in linear.keyVector() if k not in own]
        if aux:
            _, linear = linear.eliminatePartialSequential(gtsam.Ordering(aux))
        return linear

    def _retire_and_linearise(self, old: list[tuple], new: list[tuple]
                              ) -> list[gtsam.GaussianFactorGraph]:
        """The histories of the ``old`` items (``(obj, obs, rows, at, values)``: the rows
        leaving the window, with the object's history so far) set, then :meth:`_linear` of
        the ``new`` items (their rows in the window, with those histories). For constant
        cameras and a split centre term, the rows of both in one numpy evaluation."""
        stacked = self._cameras is None and self._stacked
        factors = self._stacked_terms(old + new) if stacked else []
        linears = [_with_history(item[0], f, item[4]) for item, f in zip(old, factors)] \
            if stacked else self._linears(old)
        for (obj, _, (_, end), _, v), linear in zip(old, linears):
            obj.history = gtsam.LinearContainerFactor(gtsam.HessianFactor(linear), v)
            obj.retired = end
        if not stacked:
            return self._linears(new)
        return [_with_history(item[0], f, item[4]) for item, f in zip(new, factors[len(old):])]

    def _linears(self, items: list[tuple]) -> list[gtsam.GaussianFactorGraph]:
        """:meth:`_linear` of each ``(obj, obs, rows, at, values)`` of ``items``: for constant
        cameras and a split centre term, all their terms in one numpy evaluation."""
        if self._cameras is None and self._stacked:
            return self._stacked_linears(items)
        return [self._linear(*item) for item in items]

    def _stacked_linears(self, items: list[tuple]) -> list[gtsam.GaussianFactorGraph]:
        """:meth:`_linear` of constant cameras and a split centre term, for each
        ``(obj, obs, rows, at, values)`` of ``items``: :meth:`_stacked_terms` and the
        object's history linearised at ``values``."""
        return [_with_history(item[0], factor, item[4])
                for item, factor in zip(items, self._stacked_terms(items))]

    def _stacked_terms(self, items: list[tuple]) -> list[gtsam.HessianFactor]:
        """Per ``(obj, obs, rows, at, values)`` of ``items``: the terms of ``obs[lo:hi]``
        (``rows``) at ``at`` as one ``HessianFactor`` on the object's keys, all the items'
        rows evaluated together (:class:`StackedBatch`)."""
        arrays = self._arrays([(obj, obs) for obj, obs, _, _, _ in items])
        states = [item[3] for item in items]
        terms = StackedBatch(arrays, self.config, [item[2] for item in items])
        G, g, f = terms.information(
            np.stack([r.R for r in states]), np.stack([r.centre for r in states]),
            np.log(np.stack([r.s for r in states])))
        return [information_factor(item[0].keys, *info) for item, info in zip(items, zip(G, g, f))]

    def _arrays(self, todo: list[tuple[_Object, list[Observation]]]
                ) -> list[tuple[ObjectProblem, tuple[np.ndarray, np.ndarray], np.ndarray]]:
        """Per ``(object, observations)`` of ``todo``: the object's problem of all its
        observations ``obs``, their (N, 3) centre rays and (N, 4) box masks, kept per object
        and extended by the new observations only (rebuilt when the earlier ones, the class
        or the CAD changed); the new observations of all the objects are stacked at once."""
        grow = []
        for obj, obs in {obj.id: (obj, obs) for obj, obs in todo}.values():
            cached = self._cache.get(obj.id)
            if cached is not None and _extends(cached, obj, obs):
                if len(cached[0]) < len(obs):
                    grow.append((obj, obs, cached))
                continue
            self._keep(obj, obs, self._problem(obs, obj.cls, obj.cad_id))
        if grow:
            self._grow(grow)
        return [self._cache[obj.id][1:4] for obj, _ in todo]

    def _keep(self, obj: _Object, obs: list[Observation], problem: ObjectProblem,
              rays: tuple | None = None) -> None:
        """Cache the object's problem of ``obs``, its centre rays (``rays`` when known) and
        box masks, afresh."""
        rays = _rays(problem) if rays is None else rays
        self._cache[obj.id] = (list(obs), problem, rays, self._mask(problem), None)

    def _grow(self, grow: list[tuple[_Object, list[Observation], tuple]]) -> None:
        """Extend the cached arrays of each ``(object, observations, cache)`` of ``grow`` by
        its new observations (those after the cached ones), all stacked at once; appended
        to the object's :class:`_Rows` (amortised, not a copy of the whole track)."""
        new_obs = [o for _, obs, cached in grow for o in obs[len(cached[0]):]]
        new_rows = self._rows_of(new_obs)
        lo = 0
        for obj, obs, (seen, problem, rays, mask, rows) in grow:
            hi = lo + len(obs) - len(seen)
            if rows is None:
                rows = _Rows({**{name: getattr(problem, name) for name in PER_FRAME},
                              "origins": rays[0], "dirs": rays[1], "mask": mask})
            views = rows.append({name: a[lo:hi] for name, a in new_rows.items()})
            added = new_obs[lo:hi]
            ids = _track_ids(added)
            problem = copy.copy(problem)            # as dataclasses.replace, without __init__
            problem.__dict__.update(
                observations=problem.observations + added,
                track_ids=sorted(set(problem.track_ids) | set(ids), key=str) if ids
                else list(problem.track_ids), **{name: views[name] for name in PER_FRAME})
            self._cache[obj.id] = (list(obs), problem, (views["origins"], views["dirs"]),
                                   views["mask"], rows)
            lo = hi

    def _rows_of(self, obs: list[Observation]) -> dict[str, np.ndarray]:
        """The per-frame arrays of ``obs`` (``build_problem``'s :data:`PER_FRAME` fields, the
        same values), their centre rays (``origins``, ``dirs``) and box ``mask``, each
        ``(N, ...)``: the rows a cache grows by (stacked by ``np.array``, cheaper than
        ``np.stack`` for many small arrays; no CAD arrays)."""
        dets = [d for _, _, d in obs]
        cams = [c for _, c, _ in obs]
        rows = {"frames": np.array([f for f, _, _ in obs], dtype=int),
                "K": np.array([c.K for c in cams], dtype=float),
                "T_cw": np.array([c.world_to_camera for c in cams], dtype=float),
                "size": np.array([[c.width, c.height] for c in cams], dtype=float),
                "boxes": np.array([d.box for d in dets], dtype=float),
                "centres": np.array([d.center for d in dets], dtype=float),
                "scores": np.array([d.score for d in dets], dtype=float),
                "rotations": np.array([_EYE if d.rotation is None else d.rotation
                                       for d in dets], dtype=float),
                "has_rotation": np.array([d.rotation is not None for d in dets]),
                "scales": np.array([_NO_SCALE if d.scale is None else d.scale for d in dets],
                                   dtype=float)}
        rows["origins"], rows["dirs"] = centre_rays(rows["K"], rows["T_cw"], rows["centres"])
        rows["mask"] = box_mask(rows["boxes"], rows["size"][:, 0], rows["size"][:, 1],
                                self.header.boxes, self.config["modal"]["border_margin"])
        return rows

    def _mask(self, problem: ObjectProblem) -> np.ndarray:
        """(N, 4) the box sides that count (:func:`~vid2cad_fg.graph.box_mask`)."""
        return box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1],
                        problem.box_kind, self.config["modal"]["border_margin"])

    def _relinearise_due(self, batch: _Batch) -> None:
        """Re-linearise the summary of each live object with new detections whose turn it
        is: every ``online.linearize_every`` frames, objects staggered by id (so about
        1 / linearize_every of them per frame), at its current estimate (one Gauss-Newton
        step of its whole problem per turn)."""
        every = max(int(self.config["online"]["linearize_every"]), 1)
        due = []
        for oid in sorted(self._live):
            obj = self._objects[oid]
            period = min(every, max(1, obj.included // YOUNG))   # young objects more often
            if obj.pending and obj.summary is not None and (self.frames + oid) % period == 0:
                due.append((obj, self._observations(obj), self._state(obj)))
        if due:                                     # evaluated together
            self._add_summaries(due, batch)

    def _recreate(self, obj: _Object, obs: list[Observation], batch: _Batch) -> None:
        """Remove the object's factors and solve it again from all ``obs`` (warm, from its
        estimate); back into the estimator when one of its tracks is live."""
        if obj.keys is not None:
            start = self._estimate(obj)
            self._take_out(obj, batch)
        else:
            start = obj.result
        problem = self._problem(obs, obj.cls, obj.cad_id)
        rays = _rays(problem)
        solved = start_solve(problem, self._quick, start=start, retry_yaw=True, rays=rays)
        failed = solved.result.status == "numerical-failure"
        obj.result = start if failed else solved.result
        if self._assoc.live().intersection(obj.tracks):
            self._insert(obj, problem, batch, None if failed else solved.information, rays)

    def _commit(self, batch: _Batch) -> None:
        """One iSAM2 update with the batch; records each object's new factor indices."""
        if batch.empty():
            return
        try:
            out = self._isam.update(batch.graph, batch.values, batch.remove)
        except RuntimeError as exc:      # never with the weak priors; rebuild to be safe
            log.warning("iSAM2 update failed (%s): rebuilding the estimator", exc)
            self._rebuild()
            return
        self._own(batch, out)
        for oid in dict.fromkeys(oid for oid, _, _ in batch.owners):
            self._objects[oid].updates += 1

    def _own(self, batch: _Batch, out: gtsam.ISAM2Result) -> None:
        """Give each object the iSAM2 indices of its new factors."""
        indices = iter(out.getNewFactorsIndices())
        for oid, n, summary in batch.owners:
            obj = self._objects[oid]
            new = [next(indices) for _ in range(n)]
            obj.factors += new
            if summary:
                obj.summary = new[0]

    def _rebuild(self) -> None:
        """A fresh iSAM2 with every live object re-inserted at its last estimate."""
        for oid in self._live:
            obj = self._objects[oid]
            if not self._isam.valueExists(obj.keys.rot):   # inserted by a failed update
                continue
            try:
                obj.result = self._estimate(obj)
            except RuntimeError:         # the old estimator cannot say: the last solve's
                log.debug("object %d re-enters at its last solve", oid)
        old, self._isam = self._isam, gtsam.ISAM2(_isam_params(self.config["online"]))
        batch = _Batch()
        if self._cameras is not None:                # the cameras' values first, as they were
            self._cameras.reinsert_values(batch.values, old)
        for oid in sorted(self._live):
            obj = self._objects[oid]
            problem = self._problem(self._observations(obj), obj.cls, obj.cad_id)
            self._insert(obj, problem, batch)
        if self._cameras is not None:                # after the objects' factors
            self._cameras.reinsert_factors(batch.graph)
        try:
            out = self._isam.update(batch.graph, batch.values)
        except RuntimeError as exc:      # a typed error, not gtsam's, reaches the caller
            raise SolverError(f"online mapper: iSAM2 rebuild failed: {exc}") from exc
        self._own(batch, out)

    def _state(self, obj: _Object) -> _At:
        """A live object's current (R, centre, s) in the iSAM2 (as :meth:`_estimate`'s)."""
        keys = obj.keys
        return _At(self._isam.calculateEstimateRot3(keys.rot).matrix(),
                   self._isam.calculateEstimatePoint3(keys.centre),
                   np.exp(self._isam.calculateEstimateVector(keys.logscale)))

    def _estimate(self, obj: _Object, values: gtsam.Values | None = None) -> ObjectResult:
        """The object's current estimate (from the iSAM2 while live)."""
        if obj.keys is None:
            return obj.result
        if values is None:
            keys = obj.keys
            R = self._isam.calculateEstimateRot3(keys.rot).matrix()
            centre = self._isam.calculateEstimatePoint3(keys.centre)
            s = np.exp(self._isam.calculateEstimateVector(keys.logscale))
        else:
            R, centre, s = object_estimate(values, obj.keys)
        box_centre = self._model(obj.cad_id)[0].box_center
        t = centre - R @ (s * box_centre)
        return ObjectResult(R=R, centre=centre, s=s, t=t, q=matrix_to_quat(R),
                            status=obj.result.status, cost=obj.result.cost,
                            initial_cost=obj.result.initial_cost,
                            iterations=obj.result.iterations)

    # --- online merging ---------------------------------------------------------------------

    def _merge_new(self, update: OnlineUpdate) -> None:
        """Merge each object created or frozen by this frame into a matching older one."""
        todo = [i for i in update.created + update.frozen if i in self._objects]
        if not todo:
            return
        m = self.config["merge"]
        thr = ClusterThresholds(t=m["t"], r_deg=m["r_deg"], s=m["s"])
        for oid in todo:
            if oid not in self._objects:
                continue
            other = self._match(self._objects[oid], self._isam.calculateEstimate(), thr)
            if other is None:
                continue
            into, gone = sorted((oid, other))
            batch = _Batch()
            self._merge(self._objects[into], self._objects.pop(gone), batch)
            self._commit(batch)
            update.merged.append({"into": into, "from": [gone]})
            update.dropped.append(gone)
            update.updated.append(into)
            log.debug("object %d merged into %d", gone, into)

    def _match(self, obj: _Object, values: gtsam.Values, thr: ClusterThresholds) -> int | None:
        """The id of another object of the same class within the merge gates that never
        shares a frame with ``obj``, else None."""
        mine = Estimate.from_json(self._as_json(obj, values))
        frames = {f for f, _, _ in self._observations(obj)}
        for other in self._objects.values():
            if other.id == obj.id or other.cls != obj.cls:
                continue
            theirs = Estimate.from_json(self._as_json(other, values))
            seen = {f for f, _, _ in self._observations(other)}
            if same_object(theirs, mine, thr) and not frames & seen:
                return other.id
        return None

    def _as_json(self, obj: _Object, values: gtsam.Values) -> dict:
        live = obj.keys is not None and values.exists(obj.keys.rot)
        r = self._estimate(obj, values) if live else obj.result
        return {"class": obj.cls, "t": r.t, "q": r.q, "s": r.s,
                "symmetry": self._model(obj.cad_id)[1]}

    def _merge(self, into: _Object, gone: _Object, batch: _Batch) -> None:
        """Re-create ``into`` from the detections of both (``gone``'s factors removed)."""
        if gone.keys is not None:
            self._take_out(gone, batch)
        into.tracks += gone.tracks
        for key in gone.tracks:
            self._of_track[key] = into.id
        obs = self._observations(into)
        into.cls, into.cad_id = self._vote(obs)
        self._recreate(into, obs, batch)

    # --- documents ----------------------------------------------------------------------------

    def result(self) -> dict:
        """The alignments.json document (docs/formats.md) of the objects so far: online
        estimates (status ``online`` while their tracks live, ``frozen`` after), ids as in the
        updates, no scene priors; objects whose tracks fail the tracker's final length and
        score filters so far are left out."""
        values = self._isam.calculateEstimate()
        poses = None if self._cameras is None else self._cameras.estimates(values)
        objects = []
        for obj in self._objects.values():
            if not any(self._assoc.kept(k) for k in obj.tracks):
                continue
            problem = self._problem(self._observations(obj), obj.cls, obj.cad_id)
            if poses is not None:
                problem = self._cameras.refined(problem, poses)
            objects.append(object_json(obj.id, problem, self._reported(obj, problem, values),
                                       self.config))
        dropped = self._below_records()
        doc = SolveResult(objects=objects, config=self.config, scene=self.header.scene,
                          seconds=sum(self.latencies), dropped=dropped,
                          cameras=None if poses is None else self._cameras.json(poses)).to_json()
        doc["solver"]["online"] = self.stats()
        return doc

    def _reported(self, obj: _Object, problem: ObjectProblem,
                  values: gtsam.Values) -> ObjectResult:
        """The object's estimate with its status, cost and (when configured) covariance."""
        live = obj.keys is not None
        r = self._estimate(obj, values if live else None)
        cost = object_cost(problem, self.config, r.R, r.centre, r.s)
        cov = None
        if self.config["solver"]["covariance"]:     # of the detections in the estimate
            used = problem
            if obj.included < problem.n:
                used = self._problem(self._observations(obj)[:obj.included], obj.cls,
                                     obj.cad_id)
                if self._cameras is not None:       # on the refined cameras, as ``problem``
                    used = self._cameras.current(used, self._isam)
            cov = object_covariance_online(used, self.config, r.R, r.centre, r.s)
        return ObjectResult(R=r.R, centre=r.centre, s=r.s, t=r.t, q=r.q,
                            status="online" if live else "frozen", cost=cost,
                            initial_cost=obj.result.initial_cost, iterations=obj.updates,
                            covariance=cov)

    def finish(self) -> dict:
        """The alignments.json document of the whole video so far, of the batch solve's
        quality: the finished tracks (split and filtered as the batch tracker does, the same
        tracker), each solved from the data as the batch solve starts it, then the batch's
        final passes (fragment merging, verification, reassignment, short-weak drop, floor
        and layout priors): the batch result of the frames so far. The online estimates
        are not used as starts: warm starts reach other local minima on some tracks, which
        then change what the merge passes do. The mapper is not changed (frames may still
        be added)."""
        start = time.perf_counter()
        dropped = self._below_records()
        groups = self._assoc.finished(dropped)
        problems = build_problems(self.header, self.config, groups)
        results = [solve_object(p, self.config) for p in problems]
        problems, results = final_passes(self.header, problems, results, self.config,
                                         solve_object, dropped, self.frames)
        cameras = None
        if self._cameras is not None:                # the batch's joint solve
            problems, results, cameras = self._cameras.finish(
                problems, results, self._cameras.estimates(self._isam.calculateEstimate()))
        objects = [object_json(i, p, r, self.config)
                   for i, (p, r) in enumerate(zip(problems, results))]
        doc = SolveResult(objects=objects, config=self.config, scene=self.header.scene,
                          seconds=time.perf_counter() - start, dropped=dropped,
                          cameras=cameras).to_json()
        doc["solver"]["online"] = {**self.stats(), "final_ids": self._final_ids(problems)}
        return doc

    def _final_ids(self, problems: list[ObjectProblem]) -> dict[str, int | None]:
        """Online object id (as text, a JSON key) -> the id in finish() of the object
        holding most of its detections (None: none of them is in the final result)."""
        final = {id(o): i for i, p in enumerate(problems) for o in p.observations}
        out = {}
        for oid, obj in self._objects.items():
            votes = Counter(final.get(id(o)) for o in self._observations(obj))
            votes.pop(None, None)
            out[str(oid)] = min(votes, key=lambda i: (-votes[i], i)) if votes else None
        return out

    def stats(self) -> dict:
        """Frames so far, objects (live / frozen) and the per-frame latency in seconds
        (median, p95, max)."""
        live = len(self._live)
        lat = sorted(self.latencies)
        out = {"frames": self.frames, "live": live, "frozen": len(self._objects) - live}
        if lat:
            out.update(latency_median_s=statistics.median(lat),
                       latency_p95_s=float(np.percentile(lat, 95)), latency_max_s=lat[-1])
        return out

    # --- helpers --------------------------------------------------------------------------------

    def _observations(self, obj: _Object) -> list[Observation]:
        if len(obj.tracks) == 1:                    # a copy of the track's own list
            return list(self._assoc.observations(obj.tracks[0]))
        obs = [o for k in obj.tracks for o in self._assoc.observations(k)]
        return sorted(obs, key=lambda o: o[0])

    def _running(self, key: int) -> RunningVote:
        """The :class:`~vid2cad_fg.cad.vote.RunningVote` of track ``key``'s observations so
        far, extended by those added since the last call (started afresh if the track's list
        no longer begins with the detections it summed)."""
        obs = self._assoc.observations(key)
        run = self._votes.get(key)
        if run is None or len(run.dets) > len(obs) or \
                (run.dets and run.dets[-1] is not obs[len(run.dets) - 1][2]):
            run = self._votes[key] = RunningVote(self._voter)
        run.extend([d for _, _, d in obs[len(run.dets):]])
        return run

    def _vote(self, obs: list[Observation]) -> tuple[str, str | None]:
        dets = [d for _, _, d in obs]
        cls = vote_class(dets)
        return cls, self._voter.vote(dets, cls)

    def _model(self, cad_id: str | None):
        return self._models.get(cad_id) or self._models[None]

    def _problem(self, obs: list[Observation], cls: str, cad_id: str | None) -> ObjectProblem:
        """The object's problem (``track_ids``: the detections' own, as the batch's)."""
        model, symmetry = self._model(cad_id)
        return build_problem(obs, cls, symmetry, model.vertices, model.box_center,
                             self.header.boxes, cad_id, _track_ids(obs))

    def _below_records(self) -> list[dict]:
        return [drop_record("track", "below-score-threshold", cls, self._below[cls])
                for cls in sorted(self._below)]


_EYE = np.eye(3)
_NO_SCALE = np.full(3, np.nan)


def _track_ids(obs: list[Observation]) -> list:
    """The detections' own track ids, sorted as text."""
    return sorted({d.track_id for _, _, d in obs if d.track_id is not None}, key=str)


def _extends(cached: tuple, obj: _Object, obs: list[Observation]) -> bool:
    """Whether the cache ``(observations, problem, rays, mask)`` holds the first of ``obs``
    for the object's class and CAD."""
    seen, problem = cached[0], cached[1]
    return (problem.cls, problem.cad_id) == (obj.cls, obj.cad_id) and \
        len(seen) <= len(obs) and all(map(operator.is_, seen, obs))


class _Rows:
    """Per-detection arrays (each ``(N, ...)``) that grow by appended rows at amortised cost:
    each in a buffer of doubling capacity, handed out as read-only views of its first ``n``
    rows. Rows once handed out are never written again, so earlier views keep their values
    (equal to ``np.concatenate`` of the parts, bit for bit).

    Args:
        arrays: name -> the first rows (not written: the first append copies them).
    """

    def __init__(self, arrays: dict[str, np.ndarray]) -> None:
        self.n = len(next(iter(arrays.values())))
        self._buf = dict(arrays)

    def append(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Append ``rows`` (name -> ``(k, ...)``, the same names); name -> the first ``n``
        rows so far (read-only views)."""
        need = self.n + len(next(iter(rows.values())))
        out = {}
        for name, new in rows.items():
            buf = self._buf[name]
            dtype = buf.dtype if new.dtype == buf.dtype else np.result_type(buf, new)
            if len(buf) < need or buf.dtype != dtype:
                grown = np.empty((max(need, 2 * len(buf)), *buf.shape[1:]), dtype)
                grown[:self.n] = buf[:self.n]
                self._buf[name] = buf = grown
            buf[self.n:need] = new
            view = buf[:need]
            view.flags.writeable = False
            out[name] = view
        self.n = need
        return out


def _with_history(obj: _Object, factor: gtsam.HessianFactor,
                  values: gtsam.Values) -> gtsam.GaussianFactorGraph:
    """``factor`` and the object's history (if any) linearised at ``values``."""
    linear = gtsam.GaussianFactorGraph()
    linear.push_back(factor)
    if obj.history is not None:
        linear.push_back(obj.history.linearize(values))
    return linear


def _values(obj: _Object, at: ObjectResult | _At) -> gtsam.Values:
    """The estimate ``at`` on the object's keys."""
    values = gtsam.Values()
    insert_object_values(values, at.R, at.centre, at.s, obj.keys)
    return values


def _rays(problem: ObjectProblem) -> tuple[np.ndarray, np.ndarray]:
    return centre_rays(problem.K, problem.T_cw, problem.centres)


def _held(key: int) -> gtsam.JacobianFactor:
    """A linear factor pinning the (6,) step of the camera ``key`` to zero (sigma 1e-6)."""
    return gtsam.JacobianFactor(key, HOLD * np.eye(6), np.zeros(6),
                                gtsam.noiseModel.Unit.Create(6))


def _load_models(header: DetectionSet, vertex_count: int) -> dict:
    """cad_id (None: no CAD) -> (CadModel, symmetry) of every model the header names."""
    from ..pipeline import _model

    return {cid: _model(header, cid, vertex_count)
            for cid in [None] + [m.id for m in header.cad_models]}


def _association(cfg: dict, source: str):
    mode = cfg["association"]["mode"]
    if mode == "auto":
        return AutoAssociation(TrackParams.from_config(cfg))
    if mode == "given":
        return GivenAssociation(cfg["track"]["max_gap"], source)
    raise ConfigError(f"unknown association.mode '{mode}' (auto or given)")


def _isam_params(online: dict) -> gtsam.ISAM2Params:
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(float(online["relinearize_threshold"]))
    params.relinearizeSkip = int(online["relinearize_skip"])
    return params
