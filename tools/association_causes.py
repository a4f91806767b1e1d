#!/usr/bin/env python
"""Why automatic association gets a different estimate than the given one, object by object.

For every ground-truth object that ``--association given`` gets right and ``auto`` does not
(a loss, as :mod:`association_loss` counts them), and every one right only under ``auto``
(a win), the automatic object holding most of its detections is taken apart: which detections differ from the given object's (missing frames,
false positives or other objects' detections folded in), whether class or CAD differ, and a
set of swaps that each change one thing of the automatic result and re-evaluate the scene:

- ``cold``: the automatic object's final solve re-done cold from the data (as the given mode
  solves each object), then the same final prior pass;
- ``given_ctx``: the automatic object (its problem and free solution) put into the given
  result's scene before the given mode's final prior pass (floor and walls from the given
  objects);
- ``given_obj``: the given object (problem and free solution) put into the automatic result's
  scene before its final prior pass.

The costs printed are the full free cost (every term, no floor / layout prior) of the
automatic object's free solution and of the cold re-solve, on the automatic object's
detections. ``cause``: ``context`` when the two objects hold the same detections and
swapping the scene context alone turns the outcome (``given_ctx`` and ``given_obj`` disagree
the right way), ``detections`` when they hold different detections, else ``estimate``.
Output: one JSON line per object on stdout, a summary at the end.

    python tools/association_causes.py --profile harsh --seed 11000 --videos 60
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.associate import associate
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph.factors.centre import centre_rays
from vid2cad_fg.graph.priors import scene_prior_pass
from vid2cad_fg.graph.solve import build_graph, solve_object, warm_values
from vid2cad_fg.io import parse_scene
from vid2cad_fg.merge.fragments import merge_steps
from vid2cad_fg.pipeline import SolveResult, _solve_one, build_problems, object_json, problem_for

sys.path.insert(0, str(ROOT / "tools"))
from association_loss import bench_video, overrides, owners, video_parser


def full_cost(problem, cfg, result) -> float:
    """Every term of the free graph (no floor / layout prior) at ``result``."""
    plain = replace(problem, floor=None, layout=None)
    sym = problem.symmetry if cfg["solver"]["use_symmetry"] else "none"
    o, d = centre_rays(plain.K, plain.T_cw, plain.centres)
    _, values = warm_values(plain, cfg, o, d, result)
    return float(build_graph(plain, cfg, o, d, sym).error(values))


def pre_and_final(ds, cfg):
    """(problems, results) before the last scene-prior pass, and after it."""
    problems = build_problems(ds, cfg, associate(ds, cfg, []))
    results = [solve_object(p, cfg) for p in problems]
    if cfg["association"]["mode"] == "auto":
        _, held = scene_prior_pass(problems, results, cfg)
        problems, results = merge_steps(
            problems, results, lambda obs: problem_for(ds, cfg, obs),
            lambda p, start=None: _solve_one((solve_object, p, cfg, start)), cfg,
            len(ds.frames), [], held)
    return (problems, results), scene_prior_pass(problems, results, cfg)


def right_set(gt, ids, cfg, problems, results) -> set:
    objs = [object_json(i, p, r, cfg) for i, (p, r) in enumerate(zip(problems, results))]
    doc = SolveResult(objects=objs, config=cfg).to_json()
    ev = evaluate(gt, parse_scene(doc, file="x"))
    return {ids[o.gt_index] for o in ev.objects if o.pred_index is not None}


def held(problems, key):
    return [Counter(key.get((int(fi), tuple(np.round(b, 6)))) for fi, b in
                    zip(p.frames, p.boxes)) for p in problems]


def video(seed: int, profile: str, variant: str, over: dict) -> tuple[list[dict], dict]:
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        ds, gt, ids = bench_video(Path(tmp), seed, profile, variant)
        key = owners(ds)
        n_det = Counter(v for v in key.values() if v is not None)
        base = merge(merge(default_config(), over), {"solver": {"workers": 1}})
        cg = merge(base, {"association": {"mode": "given"}})
        ca = merge(base, {"association": {"mode": "auto"}})
        (gp, gr), (gpf, grf) = pre_and_final(ds, cg)
        (ap, ar), (apf, arf) = pre_and_final(ds, ca)
        rg, ra = right_set(gt, ids, cg, gpf, grf), right_set(gt, ids, ca, apf, arf)
        hg, ha = held(gp, key), held(ap, key)
        for tid, way in ([(t, "loss") for t in sorted(rg - ra, key=str)]
                         + [(t, "win") for t in sorted(ra - rg, key=str)]):
            k = max(range(len(ha)), key=lambda i: ha[i][tid], default=None)
            g = next(i for i, c in enumerate(hg) if c[tid])
            rec = {"seed": seed, "object": tid, "cls": gp[g].cls, "way": way}
            if k is None or ha[k][tid] == 0:
                rec["kind"] = "lost"
                out.append(rec)
                continue
            share, purity = ha[k][tid] / n_det[tid], ha[k][tid] / sum(ha[k].values())
            rec["kind"] = ("fragmented" if share < 0.7 else "impure" if purity < 0.8
                           else "same-detections")
            fg = {(int(f), tuple(np.round(b, 6))) for f, b in zip(gp[g].frames, gp[g].boxes)}
            fa = {(int(f), tuple(np.round(b, 6))) for f, b in zip(ap[k].frames, ap[k].boxes)}
            extra = Counter("fp" if key.get(x) is None else "other" for x in fa - fg)
            rec.update(n_given=len(fg), n_auto=len(fa), missing=len(fg - fa),
                       extra_fp=extra["fp"], extra_other=extra["other"],
                       cls_auto=ap[k].cls, cad_same=ap[k].cad_id == gp[g].cad_id,
                       pre_right=tid in right_set(gt, ids, ca, ap, ar),
                       auto_status=ar[k].status)
            cold = solve_object(replace(ap[k], floor=None, layout=None), ca)
            rec["cost_auto"] = round(full_cost(ap[k], ca, ar[k]), 3)
            rec["cost_cold"] = round(full_cost(ap[k], ca, cold), 3)
            if set(fa) == set(fg):
                rec["cost_given_free"] = round(full_cost(ap[k], ca, gr[g]), 3)
            swap_r = list(ar)
            swap_r[k] = cold
            rec["cold"] = tid in right_set(gt, ids, ca, *scene_prior_pass(ap, swap_r, ca))
            p2, r2 = list(gp), list(gr)
            p2[g], r2[g] = ap[k], ar[k]
            rec["given_ctx"] = tid in right_set(gt, ids, cg, *scene_prior_pass(p2, r2, cg))
            p3, r3 = list(ap), list(ar)
            p3[k], r3[k] = gp[g], gr[g]
            rec["given_obj"] = tid in right_set(gt, ids, ca, *scene_prior_pass(p3, r3, ca))
            rec["given_obj_free"] = tid in right_set(gt, ids, ca, p3, r3)
            same = set(fa) == set(fg)
            ctx = rec["given_ctx"] != rec["given_obj"] and rec["given_ctx"] == (way == "loss")
            rec["cause"] = ("context" if same and ctx else "detections" if not same
                            else "estimate")
            out.append(rec)
        summary = {"seed": seed, "given_right": len(rg), "auto_right": len(ra),
                   "auto_only": len(ra - rg)}
    return out, summary


def main() -> int:
    a = video_parser(11000).parse_args()
    over = overrides(a.set)
    kinds, tot = Counter(), Counter()
    for s in range(a.seed, a.seed + a.videos):
        recs, summ = video(s, a.profile, a.variant, over)
        tot.update({k: v for k, v in summ.items() if k != "seed"})
        for r in recs:
            kinds[f'{r["way"]} {r["kind"]} {r.get("cause", "lost")}'] += 1
            sys.stdout.write(json.dumps(r) + "\n")
        sys.stdout.write(json.dumps(summ) + "\n")
        sys.stdout.flush()
    sys.stdout.write("total " + json.dumps({**tot, **kinds}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
