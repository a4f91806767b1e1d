"""The library entry point: ``solve(detections, config) -> SolveResult``.

Groups detections into objects (given association: by ``track_id``), picks each object's class
and CAD by vote, solves every object's factor graph (in parallel across cores for large
videos), and returns results in the alignments.json form of FORMATS.md.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import time
from collections import defaultdict
from dataclasses import dataclass, field

from tqdm import tqdm

from .cad.mesh import canonical_box, load_cad
from .cad.vote import vote_cad, vote_class
from .config import default_config, merge
from .errors import InputError
from .graph.problem import ObjectProblem, build_problem
from .graph.solve import ObjectResult, solve_object
from .io.types import Camera, Detection, DetectionSet

log = logging.getLogger(__name__)
Observation = tuple[int, Camera, Detection]


@dataclass
class SolveResult:
    """All objects of one video plus the resolved configuration.

    Attributes:
        objects: one alignments.json object dict per solved object.
        config: the resolved configuration.
        seconds: wall time of the solve.
    """

    objects: list[dict]
    config: dict
    scene: str | None = None
    seconds: float = 0.0
    problems: list[ObjectProblem] = field(default_factory=list, repr=False)

    def to_json(self) -> dict:
        """The alignments.json document (FORMATS.md), with the resolved config embedded."""
        return {"format": "vid2cad-alignments", "version": 1, "scene": self.scene,
                "objects": self.objects, "config": self.config,
                "solver": {"seconds": round(self.seconds, 6)}}


def solve(detections: DetectionSet, config: dict | None = None,
          progress: bool = False) -> SolveResult:
    """Solve every object of a video.

    Args:
        detections: a validated detections.json (see :func:`vid2cad_fg.io.load_detections`).
        config: a full or partial configuration (merged over the defaults).
        progress: show a tqdm progress bar on stderr.
    """
    cfg = merge(default_config(), config or {})
    start = time.perf_counter()
    problems = build_problems(detections, cfg)
    results = _solve_all(problems, cfg, progress)
    objects = [object_json(i, p, r, cfg) for i, (p, r) in enumerate(zip(problems, results))]
    return SolveResult(objects=objects, config=cfg, scene=detections.scene,
                       seconds=time.perf_counter() - start, problems=problems)


def group_by_track(detections: DetectionSet) -> dict[object, list[Observation]]:
    """Observations of each ``track_id``, in frame order; every detection must have one."""
    groups: dict[object, list[Observation]] = defaultdict(list)
    for fi, frame in enumerate(detections.frames):
        for di, det in enumerate(frame.detections):
            if det.track_id is None:
                raise InputError(detections.source, f"frames[{fi}].detections[{di}].track_id",
                                 "a track_id on every detection with --association given")
            groups[det.track_id].append((frame.index, frame.camera, det))
    return groups


def build_problems(detections: DetectionSet, cfg: dict) -> list[ObjectProblem]:
    """One :class:`ObjectProblem` per track: class and CAD by vote, CAD geometry loaded."""
    mode = cfg["association"]["mode"]
    if mode != "given":
        raise InputError(None, "association.mode", "'given' (automatic tracking is not built yet)",
                         mode)
    cads = detections.cad_by_id()
    problems = []
    for track, obs in sorted(group_by_track(detections).items(), key=lambda kv: str(kv[0])):
        dets = [d for _, _, d in obs]
        cls = vote_class(dets)
        cad_id = vote_cad(dets, detections.cad_models, cls, cfg["cad_vote"]["use_shape_code"])
        ref = cads.get(cad_id) if cad_id is not None else None
        model = (load_cad(ref.path, cfg["cad"]["vertex_count"])
                 if ref is not None and ref.path is not None else canonical_box())
        symmetry = ref.symmetry if ref is not None else "none"
        problems.append(build_problem(obs, cls, symmetry, model.vertices, model.box_center,
                                      detections.boxes, cad_id, [track]))
    return problems


def _solve_all(problems: list[ObjectProblem], cfg: dict, progress: bool) -> list[ObjectResult]:
    sol = cfg["solver"]
    workers = sol["workers"] or os.cpu_count() or 1
    total = sum(p.n for p in problems)
    bar = tqdm(total=len(problems), desc="solve", unit="obj", disable=not progress, leave=False)
    if workers <= 1 or len(problems) < 2 or total < sol["parallel_min_frames"]:
        results = []
        for p in problems:
            results.append(solve_object(p, cfg))
            bar.update()
    else:
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        with ctx.Pool(min(workers, len(problems))) as pool:
            results = []
            for r in pool.imap(_solve_one, [(p, cfg) for p in problems]):
                results.append(r)
                bar.update()
    bar.close()
    return results


def _solve_one(args: tuple[ObjectProblem, dict]) -> ObjectResult:
    return solve_object(*args)


def object_json(i: int, p: ObjectProblem, r: ObjectResult, cfg: dict) -> dict:
    """One alignments.json object (FORMATS.md keys plus solver diagnostics)."""
    out = {
        "id": i, "class": p.cls, "cad_id": p.cad_id, "symmetry": p.symmetry,
        "score": float(p.scores.mean()),
        "t": r.t.tolist(), "q": r.q.tolist(), "s": r.s.tolist(),
        "n_frames": int(p.n), "frames": p.frames.tolist(), "cost": r.cost,
        "initial_cost": r.initial_cost, "iterations": r.iterations, "status": r.status,
        "box_centre": r.centre.tolist(), "track_ids": p.track_ids,
    }
    if r.covariance is not None:
        out["covariance"] = r.covariance.tolist()
        out["covariance_order"] = ["rot_x", "rot_y", "rot_z", "t_x", "t_y", "t_z",
                                   "s_x", "s_y", "s_z"]
    return out
