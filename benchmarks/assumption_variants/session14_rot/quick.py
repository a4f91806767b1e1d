"""Paired A/B of rotation-stage ideas on simulated videos, by patching main's code in-process.

    python quick.py VARIANT SEED0 N MODE SETTINGS [PROFILE]

MODE: given or auto (association). SETTINGS: comma-separated, ``base`` for none, else
  mode45      init_rotation's mode window (graph.init.ROT_TRUNCATION, as init reads it) 30 -> 45
              degrees; the yaw hypotheses' support window (graph.solve's copy) stays 30
  turn180     yaw_hypotheses also offers R Ry(180 deg) (symmetry none), with the same support
              test as the +-90 deg turns
  aspect1     solver.yaw_hypothesis_aspect = 1.0 (the footprint gate never blocks)
  weightR=X   weights.R = X
  robustR=X   robust.R = X
Prints objects right, class average and solve seconds; writes data/ab/VARIANT_SETTINGS_SEED0_N.json
(per ground-truth object: [seed, class, right]) for summarise_ab.py.
"""

import json
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from vid2cad_fg import pipeline
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph import init as init_module
from vid2cad_fg.graph import solve as solve_module
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video


def with_turn180(original):
    def hypotheses(problem, R, symmetry, min_support):
        out = original(problem, R, symmetry, min_support)
        has = problem.has_rotation
        if symmetry != "none" or min_support <= 0 or not has.any():
            return out
        W = np.einsum("nji,njk->nik", problem.T_cw[has, :3, :3], problem.rotations[has])
        w = problem.scores[has] / problem.scores[has].sum()
        cand = R @ rot_y(np.pi)
        near = init_module.symmetry_distance(cand[None], W, symmetry)[0]
        if w[near < solve_module.ROT_TRUNCATION].sum() >= min_support:
            out.append(cand)
        return out
    return hypotheses


def settings(opts: list[str]) -> dict:
    """Apply the patches; return the default configuration with the overrides."""
    over = default_config()
    for o in opts:
        if o == "mode45":
            init_module.ROT_TRUNCATION = np.deg2rad(45.0)
        elif o == "turn180":
            solve_module.yaw_hypotheses = with_turn180(solve_module.yaw_hypotheses)
        elif o == "aspect1":
            over = merge(over, {"solver": {"yaw_hypothesis_aspect": 1.0}})
        elif o.startswith("weightR="):
            over = merge(over, {"weights": {"R": float(o.split("=")[1])}})
        elif o.startswith("robustR="):
            over = merge(over, {"robust": {"R": float(o.split("=")[1])}})
        elif o != "base":
            raise SystemExit(f"unknown setting {o}")
    return over


def main() -> None:
    variant, seed0, n, mode, tag = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), *sys.argv[4:6]
    profile = sys.argv[6] if len(sys.argv) > 6 else "harsh"
    over = settings(tag.split(","))
    tab, per, seconds = defaultdict(Counter), [], 0.0
    for seed in range(seed0, seed0 + n):
        with tempfile.TemporaryDirectory() as tmp:
            det, scene = synth_video(Path(tmp), seed=seed, n_objects=8, n_frames=40,
                                     profile=profile, variant=variant)
            ds = parse_detections(det, file="x", base_dir=Path(tmp))
            cfg = merge(over, {"association": {"mode": mode}, "solver": {"workers": 1}})
            start = time.perf_counter()
            res = pipeline.solve(ds, cfg)
            seconds += time.perf_counter() - start
            ev = evaluate(parse_scene(scene, file="gt"), parse_scene(res.to_json(), file=mode))
        for o in ev.objects:
            tab[o.cls]["n"] += 1
            tab[o.cls]["ok"] += o.pred_index is not None
            per.append([seed, o.cls, o.pred_index is not None])
    ok, total = sum(c["ok"] for c in tab.values()), sum(c["n"] for c in tab.values())
    cavg = 100 * np.mean([c["ok"] / c["n"] for c in tab.values()])
    print(f"{variant} {mode} {tag} ok {ok}/{total} class {cavg:.1f} solve_s {seconds:.1f}")
    out = Path(__file__).parent / "data" / "ab" / f"{variant}_{tag.replace(',', '+')}_{seed0}_{n}.json"
    out.write_text(json.dumps(per))


if __name__ == "__main__":
    main()
