"""Score pairs of prior tolerances (floor / manhattan ``max_cost_increase``) with one solve.

Usage::

    python tools/prior_tolerance_sweep.py record PROFILE VARIANT FIRST_SEED END_SEED OUT.jsonl \
        [LAYOUT.json,...]
    python tools/prior_tolerance_sweep.py score OUT.jsonl [...]

``record`` solves each video once with given association; for every object offered a prior it
re-solves every candidate of :func:`vid2cad_fg.graph.priors.accepted_priors` (both priors,
each alone) and writes its data-cost growth and pose errors (one JSON line per object, one per
video). ``score`` then prints a4's class average (20 cm / 20 deg / 20 %) for a grid of
tolerances, choosing per object as ``accepted_priors`` would. The room and floor estimates
are those of the unconstrained solve, as in the pipeline. Results: benchmarks/tuning.md.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

from vid2cad_fg.core.types import DetectionSet, ObjectPose, Scene
from vid2cad_fg.eval.scan2cad import benchmark_class, object_errors
from vid2cad_fg.graph.priors import scene_pass
from vid2cad_fg.graph.solve import data_cost, solve_object
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.pipeline import solve

TOLS = [0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 3.0, 10.0, math.inf]
CADS = Path(__file__).resolve().parents[1] / "../shared/data/cads/cads.json"


def record(profile: str, variant: str, first: int, end: int, out: str,
           layouts: list[str]) -> None:
    """Write the candidates of every object offered a prior, video by video."""
    gt: dict = {}
    recs: list[dict] = []
    keep = scene_pass.accepted_priors

    def err(problem, res):
        pose = ObjectPose(problem.cls, res.t, res.q, res.s, problem.symmetry)
        return object_errors(pose, gt[problem.track_ids[0]])

    def spy(problem, free, floor, wall, cfg, tol):
        plain = replace(problem, floor=None, layout=None)
        ref = data_cost(plain, cfg, free)
        rec = {"kinds": [floor is not None, wall is not None], "tid": problem.track_ids[0],
               "gcls": gt[problem.track_ids[0]].cls, "cls": problem.cls,
               "free": err(problem, free), "cands": {}}
        both = floor is not None and wall is not None
        for name, f, w in (("both", floor, wall), ("floor", floor, None), ("wall", None, wall)):
            if name != "both" and not both:
                continue
            cand = replace(plain, floor=f and f[0], layout=w and w[0])
            if not any(p is not None and p[1] for p in (f, w)):
                rec["cands"][name] = {"ratio": 0.0, "err": rec["free"], "moved": False}
                continue
            res = solve_object(cand, cfg, start=free)
            rec["cands"][name] = {"ratio": (data_cost(plain, cfg, res) - ref) / max(ref, 1e-12),
                                  "err": err(problem, res), "moved": True}
        recs.append(rec)
        return keep(problem, free, floor, wall, cfg, (math.inf, math.inf))

    scene_pass.accepted_priors = spy             # the scene pass looks it up there
    with open(out, "w") as fh:
        for k, seed in enumerate(range(first, end)):
            with tempfile.TemporaryDirectory() as t:
                det, truth = sweep_video(Path(t), seed, k, profile, variant, layouts)
                gt.clear()
                gt.update({o.id: o for o in truth.objects})
                recs.clear()
                res = solve(det, {"association": {"mode": "given"}, "solver": {"workers": 1}})
                offered = {r["tid"] for r in recs}
                others = [{"gcls": gt[o.extra["track_ids"][0]].cls,
                           "err": object_errors(o, gt[o.extra["track_ids"][0]])}
                          for o in parse_scene(res.to_json(), file="p").objects
                          if o.extra["track_ids"][0] not in offered]
                fh.writelines(json.dumps(r) + "\n" for r in recs)
                fh.write(json.dumps({"seed": seed, "classes": [o.cls for o in truth.objects],
                                     "others": others}) + "\n")


def sweep_video(folder: Path, seed: int, k: int, profile: str, variant: str,
                layouts: list[str]) -> tuple[DetectionSet, Scene]:
    """The ``k``-th video of a sweep, written to ``folder``: 40 frames of ``profile``, in
    the ``k``-th of the real ``layouts`` (cycled; their CADs under :data:`CADS`) or else a
    procedural room of 8 objects (``variant``); its detections and ground truth."""
    lay = Path(layouts[k % len(layouts)]).resolve() if layouts else None
    kw = {} if lay else {"n_objects": 8, "variant": variant}
    d, s = synth_video(folder, seed=seed, n_frames=40, profile=profile, layout=lay,
                       cad_index=CADS.resolve() if lay else None, **kw)
    det = parse_detections(d, file="x", base_dir=folder,
                           cad_roots=[CADS.resolve().parent] if lay else [])
    return det, parse_scene(s, file="gt")


def _ok(e) -> bool:
    return e[0] <= 0.2 and e[1] <= 20 and e[2] <= 0.2


def choose(rec: dict, tf: float, tm: float):
    """The pose errors of the candidate ``accepted_priors`` keeps at tolerances tf, tm."""
    kf, kw = rec["kinds"]
    order = ([("both", min(tf, tm)), ("floor", tf), ("wall", tm)] if kf and kw
             else [("both", tf if kf else tm)])
    for name, tol in order:
        c = rec["cands"].get(name)
        if c is not None and (not c["moved"] or c["ratio"] <= tol):
            return c["err"]
    return rec["free"]


def score(path: str, tf: float, tm: float) -> float:
    """a4's class average (%) over the recorded videos at tolerances tf, tm."""
    n, k, pending = defaultdict(int), defaultdict(int), []
    with open(path) as fh:
        for line in fh:
            r = json.loads(line)
            if "classes" not in r:
                pending.append(r)
                continue
            for cls in r["classes"]:
                n[benchmark_class(cls)] += 1
            for o in r["others"]:
                k[benchmark_class(o["gcls"])] += _ok(o["err"])
            for p in pending:
                k[benchmark_class(p["gcls"])] += _ok(choose(p, tf, tm))
            pending = []
    return 100 * sum(k[c] / n[c] for c in n) / len(n)


def main(argv: list[str]) -> None:
    if argv[0] == "record":
        record(argv[1], argv[2], int(argv[3]), int(argv[4]), argv[5],
               argv[6].split(",") if len(argv) > 6 else [])
        return
    for path in argv[1:]:
        print(f"{path}: a4 class average; rows floor, columns manhattan tolerance {TOLS}")
        print(f"  no prior accepted: {score(path, -1, -1):.1f}")
        for tf in TOLS:
            print(f"  {tf:<6}", " ".join(f"{score(path, tf, tm):5.1f}" for tm in TOLS))


if __name__ == "__main__":
    main(sys.argv[1:])
