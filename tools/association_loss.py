#!/usr/bin/env python
"""Where automatic association loses objects that the given association solves right.

On seeded simulated videos (the bench's procedural rooms), solve with ``--association given``
and ``auto``, evaluate both (Scan2CAD 20 cm / 20 deg / 20 %), and for every ground-truth
object right under given association but not under automatic association, say what the
automatic result did with its detections: ``lost`` (in no object), ``fragmented`` (the
object holding most of them holds under 70 %), ``impure`` (that object's detections are
under 80 % this object's), else ``same-detections`` (the estimate differs for another
reason: fewer detections, priors, merging).

    python tools/association_loss.py --profile harsh --seed 10000 --videos 30
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.pipeline import solve


def owners(ds) -> dict:
    """(frame index, rounded box) -> true object id (None: a false positive)."""
    return {(f.index, tuple(np.round(d.box, 6))): d.track_id for f in ds.frames
            for d in f.detections}


def bench_video(folder: Path, seed: int, profile: str, variant: str):
    """The bench's simulated video of ``seed`` (8 objects, 40 frames), written to ``folder``:
    (parsed detections, parsed ground truth, the ground-truth object ids in scene order)."""
    det, scene = synth_video(folder, seed=seed, n_objects=8, n_frames=40, profile=profile,
                             variant=variant)
    ds = parse_detections(det, file=f"{profile}-{seed}", base_dir=folder)
    return ds, parse_scene(scene, file="gt"), [o["id"] for o in scene["objects"]]


def video_losses(seed: int, profile: str, variant: str, over: dict,
                 detail: bool = False) -> Counter:
    with tempfile.TemporaryDirectory() as tmp:
        ds, gt, ids = bench_video(Path(tmp), seed, profile, variant)
        key = owners(ds)
        right, held, err = {}, {}, {}
        for mode in ("given", "auto"):
            cfg = merge(merge(default_config(), over), {"association": {"mode": mode},
                                                        "solver": {"workers": 1}})
            res = solve(ds, cfg)
            ev = evaluate(gt, parse_scene(res.to_json(), file=mode))
            right[mode] = {ids[o.gt_index] for o in ev.objects if o.pred_index is not None}
            err[mode] = {ids[o.gt_index]: (o.t_err and round(o.t_err, 3), o.r_err and
                                           round(o.r_err, 1), o.s_err and round(o.s_err, 3))
                         for o in ev.objects}
            held[mode] = [Counter(key.get((int(fi), tuple(np.round(b, 6))))
                                  for fi, b in zip(p.frames, p.boxes)) for p in res.problems]
    out = Counter({"gt": len(ids), "given_right": len(right["given"]),
                   "auto_right": len(right["auto"])})
    n_det = Counter(v for v in key.values() if v is not None)
    for tid in right["given"] - right["auto"]:
        best = max(held["auto"], key=lambda c: c[tid], default=Counter())
        share = best[tid] / max(n_det[tid], 1)
        purity = best[tid] / max(sum(best.values()), 1)
        kind = ("lost" if best[tid] == 0 else "fragmented" if share < 0.7 else
                "impure" if purity < 0.8 else "same-detections")
        out[kind] += 1
        if detail:
            g = next(c for c in held["given"] if c[tid])
            sys.stderr.write(f"{seed} object {tid} {kind}: auto holds {best[tid]} of "
                             f"{n_det[tid]} (given {g[tid]}), purity {purity:.2f}, "
                             f"errors given {err['given'].get(tid)} auto {err['auto'].get(tid)}\n")
    out["auto_only_right"] = len(right["auto"] - right["given"])
    return out


def video_parser(first_seed: int) -> argparse.ArgumentParser:
    """The options of the per-video association tools: profile, variant, seeds, --set."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="harsh")
    ap.add_argument("--variant", default="standard")
    ap.add_argument("--seed", type=int, default=first_seed)
    ap.add_argument("--videos", type=int, default=10)
    ap.add_argument("--set", action="append", default=[], help="section.key=json value")
    return ap


def overrides(sets: list[str]) -> dict:
    """The configuration overrides of ``--set section.key=json`` options."""
    over: dict = {}
    for s in sets:
        k, v = s.split("=", 1)
        sec, name = k.split(".")
        over.setdefault(sec, {})[name] = json.loads(v)
    return over


def main() -> int:
    ap = video_parser(10000)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--detail", action="store_true", help="one line per lost object (stderr)")
    a = ap.parse_args()
    over = overrides(a.set)
    total = Counter()
    for k in range(a.videos):
        c = video_losses(a.seed + k, a.profile, a.variant, over, a.detail)
        total.update(c)
        sys.stdout.write(json.dumps({"seed": a.seed + k, **c}) + "\n")
    sys.stdout.write("total " + json.dumps(dict(total)) + "\n")
    if a.out:
        a.out.write_text(json.dumps({"command": shlex.join(["python", *sys.argv]),
                                     "total": dict(total)}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
