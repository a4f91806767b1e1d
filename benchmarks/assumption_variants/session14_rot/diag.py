"""Stage-by-stage rotation diagnosis of every object, given association (main's code).

    python diag.py VARIANT SEED0 N [PROFILE] > data/diag_VARIANT_PROFILE_....jsonl

One JSON line per object (a track of the given association) with, against the ground truth
(angles in degrees, minimised over the ground truth's symmetry):
  sh          score-weighted share of the per-frame rotations (lifted to the world) within 45 deg
              of the truth turned by 0 / 90 / 180 / 270 deg about the CAD up
  init        graph.init.init_rotation's start
  lm          the first LM solve alone (solver.yaw_hypothesis_support = 0)
  full        solve_object (with the yaw re-solves); hyps / aspect: the +-90 deg turns offered
              and the footprint aspect that gates them
  truth_start LM started at the ground-truth pose; c_truth / c_full: that run's cost and the
              full solve's (the same graph)
  final_r     the rotation error of the object the evaluation matched after every pass (the
              scene priors included); ok: right at 20 cm / 20 deg / 20 %
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from vid2cad_fg import pipeline
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import (
    normalize_symmetry,
    quat_to_matrix,
    rot_y,
    symmetric_rotation_error,
)
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph import solve as S
from vid2cad_fg.graph.init import init_rotation, symmetry_distance
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video


def share(W: np.ndarray, w: np.ndarray, A: np.ndarray) -> float:
    """Score-weighted share of the (N, 3, 3) world rotations W within 45 deg of A."""
    return float(w[symmetry_distance(A[None], W, "none")[0] < np.deg2rad(45)].sum() / w.sum())


def object_row(seed, p, go, ev_obj, cfg) -> dict:
    Rg = quat_to_matrix(np.array(go["q"]))
    sym = normalize_symmetry(go["symmetry"]) or "none"

    def err(R):
        return float(np.rad2deg(symmetric_rotation_error(R, Rg, sym)))

    has = p.has_rotation
    W = np.einsum("nji,njk->nik", p.T_cw[has, :3, :3], p.rotations[has])
    w = p.scores[has]
    sh = {str(a % 360): share(W, w, Rg @ rot_y(np.deg2rad(a))) for a in (0, 90, 180, -90)}
    first = S.solve_object(p, merge(cfg, {"solver": {"yaw_hypothesis_support": 0}}))
    full = S.solve_object(p, cfg)
    s_g = np.array(go["s"])
    truth = S.ObjectResult(R=Rg, centre=np.array(go["t"]) + Rg @ (s_g * p.box_centre), s=s_g,
                           t=np.array(go["t"]), q=np.array(go["q"]), status="converged",
                           cost=0.0, initial_cost=0.0, iterations=0)
    from_truth = S.solve_object(p, cfg, start=truth)
    hyps = S.yaw_hypotheses(p, first.R, p.symmetry, cfg["solver"]["yaw_hypothesis_support"])
    return {"seed": seed, "tid": int(p.track_ids[0]), "cls": p.cls, "sym": sym,
            "psym": p.symmetry, "cad_ok": p.cad_id == go["cad_id"], "n": int(has.sum()),
            "sh": sh, "init": err(init_rotation(p, p.symmetry)), "lm": err(first.R),
            "full": err(full.R), "hyps": len(hyps), "aspect": S.footprint_aspect(p, first.s),
            "truth_start": err(from_truth.R), "c_full": full.cost, "c_truth": from_truth.cost,
            "final_r": ev_obj.r_err, "ok": ev_obj.pred_index is not None,
            "wall": go.get("wall"), "support": go.get("support")}


def main() -> None:
    variant, seed0, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    profile = sys.argv[4] if len(sys.argv) > 4 else "harsh"
    for seed in range(seed0, seed0 + n):
        with tempfile.TemporaryDirectory() as tmp:
            det, scene = synth_video(Path(tmp), seed=seed, n_objects=8, n_frames=40,
                                     profile=profile, variant=variant)
            ds = parse_detections(det, file="x", base_dir=Path(tmp))
            cfg = merge(merge(default_config(), ds.solver_config),
                        {"association": {"mode": "given"}, "solver": {"workers": 1}})
            res = pipeline.solve(ds, cfg)
            ev = evaluate(parse_scene(scene, file="gt"), parse_scene(res.to_json(), file="g"))
            for p in pipeline.build_problems(ds, cfg, pipeline.associate(ds, cfg, [])):
                go = scene["objects"][int(p.track_ids[0])]
                row = object_row(seed, p, go, ev.objects[int(p.track_ids[0])], cfg)
                print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
