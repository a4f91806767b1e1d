"""The merge steps of automatic association, over a video's problems and their results.

After the per-track solve (paper Sec. 3.4): cluster the results in 3D and re-solve each
cluster with all the detections of its tracks (:func:`merge_fragments`), join the fragments
that one object explains in the image (:func:`verify_fragments`, :mod:`.verify`), move
detections to the object that fits their box much better (:func:`reassign_detections`,
:mod:`.reassign`), and drop the short, weak objects that joined nothing (:func:`drop_short`).
:func:`merge_steps` runs them as the ``merge`` section of the configuration says.

Every step works on parallel lists of ``ObjectProblem`` and ``ObjectResult``; it builds the
problem of a new group of observations with ``build`` (class and CAD by vote: the pipeline's)
and solves it with ``solve``: ``solve(problem)`` cold, or ``solve(problem, start)`` from an
earlier solution. With ``merge.warm_start`` a merged cluster starts at the (free) solution of
its member with the most detections, where one Levenberg-Marquardt run (and the +-90 degree
yaw re-solves it backs) replaces a cold initialisation. Verification and reassignment solve
cold: warm-started from a fragment's solution (whose depth is what verification doubts) or
from the object's solution before the move (pulled by the misfiled detections), they lost
accuracy on harsh real-layout videos (benchmarks/merge_warm_start/README.md).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..associate.tracker import drop_record
from ..core.types import Observation
from ..graph.problem import ObjectProblem
from ..graph.solve import ObjectResult
from .cluster import ClusterThresholds, Estimate, cluster_objects
from .reassign import reassigned
from .verify import VerifyGates, verified_merges

Build = Callable[[list[Observation]], ObjectProblem]
Solve = Callable[..., ObjectResult]
"""``solve(problem)``: a cold solve; ``solve(problem, start)``: from the ``ObjectResult``
``start`` (asked only of merge steps told to start warm)."""
Solved = tuple[list[ObjectProblem], list[ObjectResult]]
SolveMany = Callable[..., list[ObjectResult]]
"""``solve_many(problems)`` or ``solve_many(problems, starts)``: ``solve`` of each, e.g. in a
process pool."""


def merge_steps(problems: list[ObjectProblem], results: list[ObjectResult], build: Build,
                solve: Solve, cfg: dict, n_frames: int, dropped: list[dict] | None = None,
                held: list[ObjectResult] | None = None,
                solve_many: SolveMany | None = None,
                width: int | Callable[[], int] = 1) -> Solved:
    """Cluster, then (``merge.verify``) verify, (``merge.reassign``) reassign, and drop the
    short weak objects of a video of ``n_frames`` frames; ``held``: see
    :func:`merge_fragments`; ``dropped`` collects the drop records. ``solve_many`` solves a
    list of independent problems (e.g. in a process pool; default: ``solve`` on each);
    ``width``: the workers that solve verification's candidate pairs, or a function that
    says it when asked (see :func:`~.verify.verified_merges`). ``merge.warm_start``: the
    clusters start warm (module docstring)."""
    problems, results = merge_fragments(problems, results, build, solve,
                                        ClusterThresholds.from_config(cfg), held, solve_many,
                                        bool(cfg["merge"]["warm_start"]))
    if cfg["merge"]["verify"]:
        problems, results = verify_fragments(problems, results, build, solve, cfg,
                                             solve_many, width)
    if cfg["merge"]["reassign"]:
        problems, results = reassign_detections(problems, results, build, solve, cfg,
                                                solve_many)
    return drop_short(problems, results, cfg["merge"], n_frames, dropped)


def merge_fragments(problems: list[ObjectProblem], results: list[ObjectResult], build: Build,
                    solve: Solve, thr: ClusterThresholds,
                    held: list[ObjectResult] | None = None,
                    solve_many: SolveMany | None = None, warm: bool = False) -> Solved:
    """Cluster per-track results in 3D (``thr``: 40 cm / 40 deg / 40 %) and re-solve each
    cluster with all the detections of its tracks (paper Sec. 3.4). ``held``: the results to
    cluster (the per-track results under the scene priors), if not ``results``; a fragment
    that joins no other keeps its ``results`` entry. The clusters are solved together by
    ``solve_many`` (default: ``solve`` on each); ``warm``: each from the (``results``)
    solution of its member with the most detections (ties: the first in cluster order, the
    seed first), else cold."""
    estimates = [Estimate.of(p, r) for p, r in zip(problems, held or results)]
    out_p, out_r, merged, starts = [], [], [], []
    for members in cluster_objects(estimates, thr):
        if len(members) == 1:
            out_p.append(problems[members[0]])
            out_r.append(results[members[0]])
            continue
        obs = sorted((o for i in members for o in problems[i].observations),
                     key=lambda o: o[0])
        merged.append(len(out_p))
        out_p.append(build(obs))
        out_r.append(None)
        largest = max(members, key=lambda i: problems[i].n)      # first of the most
        starts.append(results[largest] if warm else None)
    todo = [out_p[k] for k in merged]
    solved = many(solve, solve_many)(todo, starts) if warm else many(solve, solve_many)(todo)
    for k, r in zip(merged, solved):
        out_r[k] = r
    return out_p, out_r


def many(solve: Solve, solve_many: SolveMany | None = None) -> SolveMany:
    """``solve_many``, or ``solve`` applied to each problem of a list (from each start of a
    second list, if given)."""
    if solve_many is not None:
        return solve_many
    return lambda problems, starts=None: [solve(p) if s is None else solve(p, s) for p, s in
                                          zip(problems, starts or [None] * len(problems))]


def verify_fragments(problems: list[ObjectProblem], results: list[ObjectResult], build: Build,
                     solve: Solve, cfg: dict, solve_many: SolveMany | None = None,
                     width: int | Callable[[], int] = 1) -> Solved:
    """Join the fragments that the 3D gates kept apart when one object explains the boxes
    of both (:mod:`.verify`; gates ``merge.verify_radius``, ``merge.verify_max_drop``;
    ``width`` workers of ``solve_many`` solve the pairs)."""
    return verified_merges(problems, results, build, solve, VerifyGates.from_config(cfg),
                           cfg["solver"]["near_clip"], solve_many, width)


def reassign_detections(problems: list[ObjectProblem], results: list[ObjectResult],
                        build: Build, solve: Solve, cfg: dict,
                        solve_many: SolveMany | None = None) -> Solved:
    """Move detections to the solved object whose projection fits their box by
    ``merge.reassign_margin`` more IoU (:mod:`.reassign`), and re-solve the objects that
    changed (together, by ``solve_many`` if given); moves into an object whose own boxes' mean
    IoU then drops by more than ``merge.reassign_max_drop`` are undone."""
    m = cfg["merge"]
    return reassigned(problems, results, build, solve, m["reassign_margin"],
                      cfg["solver"]["near_clip"], solve_many, m["reassign_max_drop"])


def drop_short(problems: list[ObjectProblem], results: list[ObjectResult], merge_cfg: dict,
               n_frames: int, dropped: list[dict] | None = None) -> Solved:
    """Drop the merged objects with fewer than ``min_detections`` detections (or than the
    video's frame count, if it is shorter) whose mean detection score is below
    ``short_min_score``: short tracks are kept for merging, but a weak one that joined nothing
    is most likely a false positive. Each dropped object is recorded in ``dropped``
    (reason ``short-weak``)."""
    need = min(int(merge_cfg["min_detections"]), n_frames)
    score = float(merge_cfg["short_min_score"])
    keep = [i for i, p in enumerate(problems)
            if p.n >= need or float(np.mean(p.scores)) >= score]
    if dropped is not None:
        kept = set(keep)
        dropped += [drop_record("merge", "short-weak", p.cls, p.observations)
                    for i, p in enumerate(problems) if i not in kept]
    return [problems[i] for i in keep], [results[i] for i in keep]
