"""The library entry point: ``solve(detections, config) -> SolveResult``.

The stages in order: association groups detections into objects (:mod:`.associate`: the
tracker, or by ``track_id``); each object's class and CAD are picked by vote and its factor
graph solved (:mod:`.graph`, in parallel across cores for large videos); fragments are merged
(:mod:`.merge`, automatic association only); the scene priors are applied
(:mod:`.graph.priors`); results come back in the alignments.json form of docs/formats.md.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from .associate import associate
from .cad.mesh import model_for
from .cad.vote import vote_cad, vote_class
from .core.config import check_recommendation, default_config, merge
from .core.errors import CadError, ConfigError, InputError
from .core.types import DetectionSet, Observation
from .graph.priors import scene_prior_pass
from .graph.problem import ObjectProblem, build_problem
from .graph.solve import ObjectResult, solve_object
from .merge.fragments import merge_steps

if TYPE_CHECKING:                      # typing.Self is Python 3.11+
    from typing import Self

log = logging.getLogger(__name__)


@dataclass
class SolveResult:
    """All objects of one video plus the resolved configuration.

    Attributes:
        objects: one alignments.json object dict per solved object.
        config: the resolved configuration.
        seconds: wall time of the solve.
        dropped: one record per group of detections that became no object (docs/formats.md,
            alignments.json ``dropped``: stage, reason code, class, detections, frames).
        cameras: with ``cameras.refine``, the refined pose of every frame (alignments.json
            ``cameras``: frame index, camera_to_world), else None.
        solver: further alignments.json ``solver`` keys (the online replay's ``online``
            latency statistics), beside ``seconds``.
    """

    objects: list[dict]
    config: dict
    scene: str | None = None
    seconds: float = 0.0
    problems: list[ObjectProblem] = field(default_factory=list, repr=False)
    dropped: list[dict] = field(default_factory=list)
    cameras: list[dict] | None = None
    solver: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The alignments.json document (docs/formats.md), with the resolved config embedded;
        ``cameras`` (the refined poses) only when the cameras were refined."""
        doc = {"format": "vid2cad-alignments", "version": 1, "scene": self.scene,
               "objects": self.objects, "config": self.config,
               "solver": {"seconds": round(self.seconds, 6), **self.solver},
               "dropped": self.dropped}
        if self.cameras is not None:
            doc["cameras"] = self.cameras
        return doc

    def save(self, path: str | Path) -> Path:
        """Write the alignments.json document atomically to ``path``; returns the path.

        Raises:
            OutputError: the file cannot be written.
        """
        from .io import write_json_atomic

        return write_json_atomic(path, self.to_json())


def solve(detections: DetectionSet | dict | str | os.PathLike, config: dict | None = None,
          progress: bool = False) -> SolveResult:
    """Solve every object of a video.

    Args:
        detections: a validated detections.json (see :func:`vid2cad_fg.io.load_detections`),
            a detections.json document (dict), or the path of one.
        config: a full or partial configuration, merged over the defaults and the
            detections' ``solver_config`` (what their detector recommends).
        progress: show a tqdm progress bar on stderr.
    """
    detections = as_detections(detections)
    check_recommendation(detections.solver_config)
    cfg = merge(merge(default_config(), detections.solver_config), config or {})
    start = time.perf_counter()
    method = cfg["solver"]["method"]
    if cfg["cameras"]["refine"] and method != "fg":
        raise ConfigError(f"cameras.refine needs solver.method fg, not '{method}'")
    if method in SINGLE_FRAME_METHODS:
        from .baselines.single_frame import single_frame_objects

        objects = single_frame_objects(detections, cfg, SINGLE_FRAME_METHODS[method])
        _log_diagnostics(detections, objects, [])
        return SolveResult(objects=objects, config=cfg, scene=detections.scene,
                           seconds=time.perf_counter() - start)
    solver = object_solver(method)
    dropped: list[dict] = []
    problems, results = _batch(detections, cfg, progress, solver, dropped)
    cameras = None
    if cfg["cameras"]["refine"]:
        problems, results, cameras = refine_cameras(detections, problems, results, cfg,
                                                    progress, dropped)
    objects = [object_json(i, p, r, cfg) for i, (p, r) in enumerate(zip(problems, results))]
    _log_diagnostics(detections, objects, dropped)
    return SolveResult(objects=objects, config=cfg, scene=detections.scene,
                       seconds=time.perf_counter() - start, problems=problems, dropped=dropped,
                       cameras=cameras)


def _batch(detections: DetectionSet, cfg: dict, progress: bool, solver: Solver,
           dropped: list[dict]) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """Association, the per-object solves, the merging passes and the scene priors, with the
    cameras ``detections`` give; the groups that became no object go to ``dropped``."""
    problems = build_problems(detections, cfg, associate(detections, cfg, dropped))
    with Runner(cfg["solver"]["workers"] or os.cpu_count() or 1) as runner:
        results = _solve_all(problems, cfg, progress, solver, runner)
        return final_passes(detections, problems, results, cfg, solver, dropped,
                            runner=runner)


def final_passes(detections: DetectionSet, problems: list[ObjectProblem],
                 results: list[ObjectResult], cfg: dict, solver: Solver,
                 dropped: list[dict] | None = None, n_frames: int | None = None,
                 runner: Runner | None = None
                 ) -> tuple[list[ObjectProblem], list[ObjectResult]]:
    """The passes after the per-object solves: with automatic association, fragment merging,
    verification, reassignment and the short-weak drop; with method fg, the scene priors.

    ``detections`` supplies the CAD models (its frames are not read); ``n_frames`` is the
    video's frame count (default ``len(detections.frames)``). The online mapper's ``finish``
    runs the same passes on its tracks. ``runner`` runs their independent solves (default:
    in-process, one after another); the results are the same either way.
    """
    method = cfg["solver"]["method"]
    n_frames = len(detections.frames) if n_frames is None else n_frames
    runner = runner or Runner(1)
    prior_map = runner.mapper(lambda args: args[0].n)
    if cfg["association"]["mode"] == "auto" and cfg["merge"]["enabled"]:
        held = results                    # clustered as the priors hold them, kept free:
        if method == "fg" and cfg["merge"]["priors_first"]:     # the last pass decides
            _, held = scene_prior_pass(problems, results, cfg, prior_map)
        solve_many = runner.mapper(lambda args: args[1].n)
        problems, results = merge_steps(
            problems, results, lambda obs: problem_for(detections, cfg, obs),
            lambda p, start=None: _solve_one((solver, p, cfg, start)), cfg, n_frames,
            dropped, held,
            lambda ps, starts=None: solve_many(
                _solve_one, [(solver, q, cfg, s) for q, s in zip(ps, starts or [None] * len(ps))]),
            lambda: runner.width)
    if method == "fg":
        problems, results = scene_prior_pass(problems, results, cfg, prior_map)
    return problems, results


def refine_cameras(detections: DetectionSet, problems: list[ObjectProblem],
                   results: list[ObjectResult], cfg: dict, progress: bool = False,
                   dropped: list[dict] | None = None,
                   ) -> tuple[list[ObjectProblem], list[ObjectResult], list[dict]]:
    """The objects and the frames' poses solved together (:mod:`vid2cad_fg.graph.scene`):
    the refined problems, results and the alignments.json ``cameras`` list.

    With ``cameras.rounds`` > 1, the batch passes (association, merging, priors) are run
    again on the refined poses before each further joint solve (whose priors and odometry
    stay at the given poses); ``dropped`` then holds the last round's records.
    """
    from .graph.scene import refine_scene

    frames = np.array([f.index for f in detections.frames], dtype=int)
    given = np.stack([f.camera.camera_to_world for f in detections.frames])
    out = refine_scene(problems, results, frames, given, cfg)
    for _ in range(int(cfg["cameras"]["rounds"]) - 1):
        if out.status == "failed":
            break
        moved = with_poses(detections, out.frames, out.poses)
        again: list[dict] = []
        problems, results = _batch(moved, cfg, progress, object_solver("fg"), again)
        out = refine_scene(problems, results, frames, given, cfg, start=out.poses,
                           reference=out.reference)
        if dropped is not None:
            dropped[:] = again
    log.info("cameras refined: %s, %d iterations, cost %.4g -> %.4g", out.status,
             out.iterations, out.initial_cost, out.cost)
    cameras = [{"frame": int(f), "camera_to_world": T.tolist()}
               for f, T in zip(out.frames, out.poses)]
    return out.problems, out.results, cameras


def with_poses(detections: DetectionSet, frames: np.ndarray, poses: np.ndarray) -> DetectionSet:
    """A copy of ``detections`` whose frames ``frames`` (T,) have the (T, 4, 4) camera ->
    world ``poses``; detections and intrinsics shared."""
    pose = {int(f): T for f, T in zip(frames, poses)}
    out = []
    for fr in detections.frames:
        T_cw = np.linalg.inv(pose[fr.index]) if fr.index in pose else fr.camera.world_to_camera
        out.append(replace(fr, camera=replace(fr.camera, world_to_camera=T_cw)))
    return replace(detections, frames=out)


def _log_diagnostics(detections: DetectionSet, objects: list[dict], dropped: list[dict]) -> None:
    """Log the dropped groups (info) and the warnings of :mod:`vid2cad_fg.diagnose`."""
    from .diagnose import solve_warnings

    if dropped:
        log.info("%d groups of detections dropped (SolveResult.dropped)", len(dropped))
    for warning in solve_warnings(detections, objects):
        log.warning("%s", warning)


SINGLE_FRAME_METHODS = {"single-frame": "pred", "single-frame-avg": "avg"}
Solver = Callable[[ObjectProblem, dict], ObjectResult]


def as_detections(value: object) -> DetectionSet:
    """A :class:`DetectionSet` from itself, a detections.json document (dict) or a path.

    Raises:
        InputError: anything else, or a document / file that breaks docs/formats.md.
    """
    from .io import load_detections, parse_detections

    if isinstance(value, DetectionSet):
        return value
    if isinstance(value, dict):
        return parse_detections(value)
    if isinstance(value, (str, os.PathLike)):
        return load_detections(value)
    raise InputError(None, "detections", "a DetectionSet, a detections.json document (dict) "
                     "or a path to one", type(value).__name__)


def object_solver(method: str) -> Solver:
    """The per-object solver of a method name (``fg`` or ``paper-gd``)."""
    if method == "fg":
        return solve_object
    if method == "paper-gd":
        from .baselines.paper_gd import solve_object_gd

        return solve_object_gd
    raise ConfigError(f"unknown solver.method '{method}' (fg, paper-gd, single-frame, "
                      "single-frame-avg)")


def build_problems(detections: DetectionSet, cfg: dict,
                   groups: list[list[Observation]]) -> list[ObjectProblem]:
    """One :class:`ObjectProblem` per observation group: class and CAD by vote."""
    return [problem_for(detections, cfg, obs) for obs in groups if obs]


def problem_for(detections: DetectionSet, cfg: dict, obs: list[Observation]) -> ObjectProblem:
    """The problem of one object: class and CAD by score-weighted vote, CAD geometry loaded."""
    dets = [d for _, _, d in obs]
    cls = vote_class(dets)
    cad_id = vote_cad(dets, detections.cad_models, cls, cfg["cad_vote"]["use_shape_code"])
    model, symmetry = _model(detections, cad_id, cfg["cad"]["vertex_count"])
    tracks = sorted({d.track_id for d in dets if d.track_id is not None}, key=str)
    return build_problem(obs, cls, symmetry, model.vertices, model.box_center,
                         detections.boxes, cad_id, tracks)


def _model(detections: DetectionSet, cad_id: str | None, vertex_count: int):
    """:func:`model_for` of a ``cad_id``; a bad CAD file is an InputError naming its JSON
    path (``cad_models[3].path``), not the file's resolved location."""
    ref = detections.cad_by_id().get(cad_id)
    try:
        return model_for(ref, vertex_count)
    except CadError as exc:
        i = detections.cad_models.index(ref)
        raise InputError(detections.source, f"cad_models[{i}].path", "a readable CAD model",
                         getattr(exc, "reason", str(exc))) from None


POOL_WORTH_S = 1.0
"""Serial seconds still to go (estimated from the objects solved so far) above which the rest
of a video's objects are solved in a process pool, even below ``solver.parallel_min_frames``
detections: forking the workers and shipping the results back costs a few tenths of a second,
and the cost per detection varies tenfold with the CADs (real ShapeNet models make longer
solves than procedural ones), so a count of detections alone misjudges it."""


POOL_REUSE_S = 0.0
"""Serial seconds (estimated) above which a batch of independent solves after the first
solves (merging, reassignment, scene priors, verification's pairs) goes to the process pool
once it exists: then only the problems and results travel (a few milliseconds a task, less
than one solve), so any batch of two or more does."""


def _solve_all(problems: list[ObjectProblem], cfg: dict, progress: bool,
               solver: Solver = solve_object, runner: Runner | None = None
               ) -> list[ObjectResult]:
    """Solve every problem: in a pool when there are at least ``parallel_min_frames``
    detections, else in-process until the measured cost predicts more than
    :data:`POOL_WORTH_S` to go, then the rest in a pool (same results either way).
    ``runner`` keeps the pool (and the measured cost) for the later passes."""
    sol = cfg["solver"]
    workers = sol["workers"] or os.cpu_count() or 1
    total = sum(p.n for p in problems)
    bar = tqdm(total=len(problems), desc="solve", unit="obj", disable=not progress, leave=False)
    can_pool = workers > 1 and len(problems) >= 2
    results, done, start = [], 0, time.perf_counter()
    if can_pool and total >= sol["parallel_min_frames"]:
        results = _pooled(problems, cfg, solver, workers, bar, runner)
    else:
        for k, p in enumerate(problems):
            if can_pool and done and len(problems) - k >= 2 and (
                    (time.perf_counter() - start) / done * (total - done) > POOL_WORTH_S):
                results += _pooled(problems[k:], cfg, solver, workers, bar, runner)
                break
            results.append(solver(p, cfg))
            done += p.n
            bar.update()
    if runner is not None and total:
        pooled = total - done
        runner.measured(time.perf_counter() - start, done, pooled)
    bar.close()
    return results


def _pooled(problems: list[ObjectProblem], cfg: dict, solver: Solver, workers: int,
            bar, runner: Runner | None = None) -> list[ObjectResult]:
    """Solve ``problems`` in a process pool of at most ``workers`` (``runner``'s, which
    stays open for the later passes, if given), in order."""
    tasks = [(solver, p, cfg) for p in problems]
    if runner is not None and runner.workers > 1:
        results = []
        for r in runner.pool().imap(_solve_one, tasks):
            results.append(r)
            bar.update()
        return results
    results = []
    with _context().Pool(min(workers, len(problems))) as pool:
        for r in pool.imap(_solve_one, tasks):
            results.append(r)
            bar.update()
    return results


def _context():
    return mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")


class Runner:
    """Runs a solve's batches of independent calls: in-process, or in one process pool that
    is forked when a batch's estimated cost first pays for it and then serves every later
    batch of the solve (the per-track solves, the merged fragments, the reassigned objects,
    the scene priors' re-solves). The results are the same either way, in order.

    The cost of a batch is estimated from the seconds per detection measured on the
    per-track solves (:meth:`measured`), else measured on its first calls.
    """

    def __init__(self, workers: int):
        self.workers = max(1, int(workers))
        self._pool = None
        self.rate: float | None = None        # seconds of one detection's solve, serial

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind, *_) -> None:
        self.close(failed=kind is not None)

    def close(self, failed: bool = False) -> None:
        """Shut the pool down (if one was forked): let it finish, or stop it at once when
        the solve ``failed``."""
        if self._pool is not None:
            if failed:
                self._pool.terminate()
            else:
                self._pool.close()
            self._pool.join()
            self._pool = None

    @property
    def width(self) -> int:
        """How many solves are worth making ahead of their turn (verification's pairs):
        ``workers`` while the pool is open, else 1 (in-process, a solve ahead that is not
        needed would only cost)."""
        return self.workers if self._pool is not None else 1

    def pool(self):
        """The process pool of ``workers`` processes, forked on first use."""
        if self._pool is None:
            self._pool = _context().Pool(self.workers)
        return self._pool

    def measured(self, seconds: float, serial: int, pooled: int) -> None:
        """Record that ``serial`` detections were solved in-process and ``pooled`` in the
        pool in ``seconds`` of wall time (the pool counted as ``workers`` times faster)."""
        work = serial + pooled / self.workers
        if work > 0:
            self.rate = seconds / work

    def mapper(self, weight: Callable[[tuple], int]) -> Callable[[Callable, list], list]:
        """``map(fn, args_list) -> [fn(args) for args in args_list]`` for module-level
        ``fn`` (picklable), ``weight(args)`` the detections a call solves."""
        return lambda fn, tasks: self.map(fn, tasks, [weight(t) for t in tasks])

    def map(self, fn: Callable, tasks: list, weights: list[int]) -> list:
        """``[fn(t) for t in tasks]``; in the pool where the estimated serial cost of the
        rest (``weights``: detections per task) exceeds :data:`POOL_REUSE_S` (pool open) or
        :data:`POOL_WORTH_S` (pool still to fork)."""
        out, done, start, total = [], 0, time.perf_counter(), sum(weights)
        for k, (t, w) in enumerate(zip(tasks, weights)):
            if self.workers > 1 and len(tasks) - k >= 2 and self._worth(
                    total - done, done, time.perf_counter() - start):
                return out + self.pool().map(fn, tasks[k:], chunksize=1)
            out.append(fn(t))
            done += w
        return out

    def _worth(self, rest: int, done: int, elapsed: float) -> bool:
        rate = elapsed / done if done else self.rate
        if rate is None:
            return False
        return rate * rest > (POOL_REUSE_S if self._pool is not None else POOL_WORTH_S)


def _solve_one(args: tuple) -> ObjectResult:
    """``solver(problem, cfg)`` of ``(solver, problem, cfg[, start])``; with a ``start`` (an
    earlier solution of part of the detections) the fg solver starts there, warm, and still
    tries the +-90 degree yaw turns of its solution (:func:`~.graph.solve.solve_object`);
    other solvers have no warm start and ignore it."""
    solver, problem, cfg, *rest = args
    start = rest[0] if rest else None
    if start is not None and solver is solve_object:
        return solver(problem, cfg, start=start, retry_yaw=True)
    return solver(problem, cfg)


def _finite_or_none(x: float) -> float | None:
    """``x``, or None (JSON null) when it is not finite (a failed object's cost)."""
    return float(x) if np.isfinite(x) else None


def object_json(i: int, p: ObjectProblem, r: ObjectResult, cfg: dict) -> dict:
    """One alignments.json object (docs/formats.md keys plus solver diagnostics)."""
    out = {
        "id": i, "class": p.cls, "cad_id": p.cad_id, "symmetry": p.symmetry,
        "score": float(p.scores.mean()),
        "t": r.t.tolist(), "q": r.q.tolist(), "s": r.s.tolist(),
        "n_frames": int(p.n), "frames": p.frames.tolist(), "cost": _finite_or_none(r.cost),
        "initial_cost": _finite_or_none(r.initial_cost), "iterations": r.iterations,
        "status": r.status,
        "box_centre": r.centre.tolist(), "track_ids": p.track_ids,
        "on_floor": p.floor is not None, "wall_aligned": p.layout is not None,
    }
    if r.covariance is not None:
        out["covariance"] = r.covariance.tolist()
        out["covariance_order"] = ["rot_x", "rot_y", "rot_z", "t_x", "t_y", "t_z",
                                   "s_x", "s_y", "s_z"]
    return out
