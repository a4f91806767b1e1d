#!/usr/bin/env python
"""Issue 14, session 14: would "a short weak object is kept when its absence is explained" pay?

Measurement only, no library change: ``merge.fragments.drop_short`` is wrapped. For each
object it drops (``short-weak``), the object's solved 3D box is projected into every other
frame of the video where its centre is in front of the camera; in each, the share of the
projected box that lies in the image and outside the projected boxes of the nearer *surely
kept* objects (n >= min_detections or mean score >= short_min_score) is sampled on a 24 x 24
grid. The absence is explained when that visible share stays below ``--max-visible`` in every
such frame. Ground truth: the simulator's track ids (a dropped object is true when most of its
detections carry one; tools/association_loss.py). Each video is solved with the defaults
(``association auto``), and again with the explained objects kept, for every threshold asked;
both are evaluated (Scan2CAD 20 cm / 20 deg / 20 %, and F1 at 3D IoU 0.25 as in bench.md).

    python benchmarks/assumption_variants/session14_hidden/measure_hidden.py \
        --profile harsh --variant standard --seed 12500 --videos 20 --max-visible 0.15 0.5

``--min-own-visible``: also ask that the object be at least that visible (the same measure,
with the same occluders) in the frames where it was detected: a detection must have been
visible where it was made.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT))

import vid2cad_fg.merge.fragments as frag
from vid2cad_fg import pipeline
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.eval.odam import odam_metrics
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph.factors.box import box_residual
from vid2cad_fg.io import parse_scene
from vid2cad_fg.kit.bench import cad_boxes

sys.path.insert(0, str(ROOT / "tools"))
from association_loss import bench_video, owners

ORIGINAL = frag.drop_short
STATE: dict = {"frames": None, "keep_below": None, "min_own": 0.0, "log": []}
NEAR = 0.05


def projected(p, r, K, T):
    """(F, 4) unclipped projected boxes of object ``r`` in the F frames, (F,) centre depth."""
    zero = np.zeros((len(K), 4))
    side, _ = box_residual(r.R, r.centre, np.log(r.s), p.verts, K, T, zero, np.ones_like(zero),
                           NEAR, jacobians=False)
    return side.reshape(-1, 4), T[:, 2, :3] @ r.centre + T[:, 2, 3]


def visible_share(box, covers, w, h, g=24):
    """Share of a 24 x 24 grid over ``box`` inside the image and outside every ``covers`` box."""
    X, Y = np.meshgrid(np.linspace(box[0], box[2], g), np.linspace(box[1], box[3], g))
    X, Y = X.ravel(), Y.ravel()
    vis = (X >= 0) & (X <= w) & (Y >= 0) & (Y <= h)
    for c in covers:
        vis &= ~((X >= c[0]) & (X <= c[2]) & (Y >= c[1]) & (Y <= c[3]))
    return float(vis.mean())


def absence(i, problems, results, sure, frames):
    """Worst visible share over the other frames, frames in front, frames occluded, and the
    least visible share in the object's own frames (where it was detected)."""
    K = np.stack([f.camera.K for f in frames])
    T = np.stack([f.camera.world_to_camera for f in frames])
    box, depth = projected(problems[i], results[i], K, T)
    others = [projected(problems[j], results[j], K, T) for j in sure]
    own = set(problems[i].frames.tolist())
    worst, front, occluded, least_own = 0.0, 0, 0, 1.0
    for k, f in enumerate(frames):
        if depth[k] <= NEAR:
            continue
        w, h = f.camera.width, f.camera.height
        v = visible_share(box[k], [b[k] for b, d in others if NEAR < d[k] < depth[k]], w, h)
        if f.index in own:
            least_own = min(least_own, v)
            continue
        front += 1
        occluded += int(visible_share(box[k], [], w, h) >= 0.5 and v < 0.5)
        worst = max(worst, v)
    return worst, front, occluded, least_own


def wrapped(problems, results, merge_cfg, n_frames, dropped=None):
    need = min(int(merge_cfg["min_detections"]), n_frames)
    low = float(merge_cfg["short_min_score"])
    sure = [j for j, p in enumerate(problems) if p.n >= need or float(np.mean(p.scores)) >= low]
    extra = []
    for i in sorted(set(range(len(problems))) - set(sure)):
        worst, front, occluded, own = absence(i, problems, results, sure, STATE["frames"])
        p = problems[i]
        STATE["log"].append({"cls": p.cls, "n": int(p.n), "score": float(np.mean(p.scores)),
                             "worst_visible": worst, "n_front": front, "n_occluded": occluded,
                             "own_visible": own,
                             "obs": [(int(f), tuple(np.round(b, 6)))
                                     for f, b in zip(p.frames, p.boxes)]})
        if (STATE["keep_below"] is not None and worst < STATE["keep_below"]
                and own >= STATE["min_own"]):
            extra.append(i)
    out_p, out_r = ORIGINAL(problems, results, merge_cfg, n_frames, dropped)
    return out_p + [problems[i] for i in extra], out_r + [results[i] for i in extra]


frag.drop_short = wrapped


def scored(ds, cfg, gt, ids, box_of, keep_below):
    STATE.update(frames=ds.frames, keep_below=keep_below, log=[])
    res = pipeline.solve(ds, cfg)
    pred = parse_scene(res.to_json(), file="pred")
    right = {ids[o.gt_index] for o in evaluate(gt, pred).objects if o.pred_index is not None}
    odam = odam_metrics(gt, pred, box_of)["0.25"]
    return right, odam["tp"], odam["n_pred"], STATE["log"]


def video(profile, variant, seed, thresholds, min_own=0.0):
    with tempfile.TemporaryDirectory() as tmp:
        ds, gt, ids = bench_video(Path(tmp), seed, profile, variant)
        owner = owners(ds)
        STATE["min_own"] = min_own
        cfg = merge(default_config(), {"association": {"mode": "auto"}, "solver": {"workers": 1}})
        box_of = cad_boxes(ds)
        right0, tp0, n0, log = scored(ds, cfg, gt, ids, box_of, None)
        for e in log:
            tids = [owner.get(o) for o in e.pop("obs")]
            named = [t for t in tids if t is not None]
            e["true"] = max(set(named), key=named.count) if 2 * len(named) > len(tids) else None
            e["true_right_already"] = e["true"] in right0
        row = {"seed": seed, "min_own_visible": min_own, "gt": len(ids),
               "base": {"right": len(right0), "tp": tp0, "n_pred": n0},
               "dropped": log}
        for t in thresholds:
            if any(e["worst_visible"] < t and e["own_visible"] >= min_own for e in log):
                right, tp, n, _ = scored(ds, cfg, gt, ids, box_of, t)
            else:
                right, tp, n = right0, tp0, n0
            row[f"keep<{t:g}"] = {"right": len(right), "tp": tp, "n_pred": n,
                                  "new_right": sorted(map(str, right - right0)),
                                  "lost_right": sorted(map(str, right0 - right))}
        return row


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="harsh")
    ap.add_argument("--variant", default="standard")
    ap.add_argument("--seed", type=int, default=12500)
    ap.add_argument("--videos", type=int, default=20)
    ap.add_argument("--max-visible", type=float, nargs="+", default=[0.15, 0.5])
    ap.add_argument("--min-own-visible", type=float, default=0.0,
                    help="keep only objects this visible (same measure) in their own frames")
    a = ap.parse_args()
    for k in range(a.videos):
        row = video(a.profile, a.variant, a.seed + k, a.max_visible, a.min_own_visible)
        sys.stdout.write(json.dumps(row) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
