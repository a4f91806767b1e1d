#!/usr/bin/env python
"""Why the tracker fragments objects: on simulated videos (ground truth from the simulator),
count fragments per true object, classify why each track ended, and (with ``--solve``) count
the duplicate objects of the automatic solve and time it against the given association.

    python tools/track_fragments.py --objects 200 --frames 500 --seed 3 --profile medium --solve
    python tools/track_fragments.py --objects 0 --frames 40 --seed 10000 --videos 5 --profile harsh

``--objects 0``: the bench's procedural room size (``vid2cad-fg bench`` standard rooms).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.associate.tracker import Tracker, TrackParams
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.io import parse_detections, write_json_atomic
from vid2cad_fg.kit.synth.simulate import generate


def in_view(K, T_cw, X, width, height, margin=0.0):
    """Whether world point X (3,) projects inside the image (and in front)."""
    P = T_cw[:3, :3] @ X + T_cw[:3, 3]
    if P[2] <= 0.1:
        return False
    u, v = (K @ P)[:2] / P[2]
    return -margin * width <= u <= (1 + margin) * width and -margin * height <= v <= (1 + margin) * height


def analyse(centres, ds, cfg):
    p = TrackParams.from_config(cfg)
    tracker = Tracker(p)
    for frame in ds.frames:
        tracker.step(frame.index, frame.camera, frame.detections)
    n = len(ds.frames)
    cams = [f.camera for f in ds.frames]
    view = np.array([[in_view(c.K, c.world_to_camera, X, c.width, c.height) for X in centres]
                     for c in cams])                                      # (F, N)
    det_pos = defaultdict(set)                          # true id -> positions detected (>= thr)
    for k, f in enumerate(ds.frames):
        for d in f.detections:
            if d.track_id is not None and d.score >= p.score_threshold:
                det_pos[d.track_id].add(k)
    frag = Counter()
    ends = Counter()
    starts = Counter()
    sizes = []
    per_obj = defaultdict(list)
    kinds, away = Counter(), []
    for t in tracker.tracks:
        ids = Counter(d.track_id for _, _, d in t.obs)
        tid, _ = ids.most_common(1)[0]
        sizes.append(len(t.obs))
        frag["foreign_detections"] += len(t.obs) - ids.most_common(1)[0][1]
        if tid is None:
            frag["false-positive"] += 1
            continue
        frag["true"] += 1
        first = next(k for k, f in enumerate(ds.frames) if f.index == t.obs[0][0])
        per_obj[tid].append((first, t.last, t))
    for tid, fr in per_obj.items():
        fr.sort(key=lambda x: x[0])
        for j, (first, last, t) in enumerate(fr):
            gap = range(last + 1, min(last + p.max_gap + 2, n))
            if last + p.max_gap + 1 >= n:
                ends["video-end"] += 1
            elif not all(view[g, tid] for g in gap):
                ends["out-of-view" + ("+3d" if t.centre is not None else "-no3d")] += 1
            elif any(g in det_pos[tid] for g in gap):
                ends["in-view, detected but linked elsewhere"] += 1
            else:
                ends["in-view, missed"] += 1
            kinds[(t.centre is not None, min(len(t.obs), 5))] += 1
            if j:
                _, pl, _ = fr[j - 1]
                away.append(first - pl - 1)
                if first <= pl + p.max_gap + 1:
                    starts["while previous fragment live"] += 1
                elif not all(view[g, tid] for g in range(pl + 1, first)):
                    starts["after out-of-view"] += 1
                else:
                    starts["after in-view gap"] += 1
    per = [len(v) for v in per_obj.values()]
    return {"frames": n, "true_objects": len(centres),
            "tracked_objects": len(per_obj), "tracks": len(tracker.tracks),
            "tracks_1_2_detections": sum(s <= 2 for s in sizes),
            "fragments_per_tracked_object": float(np.mean(per)) if per else 0.0,
            "max_fragments": max(per) if per else 0, "tracks_by_truth": dict(frag),
            "track_ends": dict(ends), "refragment_starts": dict(starts),
            "true_tracks_by_3d_and_length": {f"{'3d' if k[0] else 'no3d'}-n{k[1]}": v
                                             for k, v in sorted(kinds.items())},
            "frames_between_fragments_quartiles":
                np.percentile(away, [10, 25, 50, 75, 90]).tolist() if away else []}


def solve_stats(ds, cfg_auto, cfg_given):
    from vid2cad_fg.pipeline import solve
    key = {}
    for f in ds.frames:
        for d in f.detections:
            key[(f.index, tuple(np.round(d.box, 6)))] = d.track_id
    out = {}
    for name, cfg in (("given", cfg_given), ("auto", cfg_auto)):
        solve(ds, cfg) if name == "given" else None            # warm the CAD cache
        t0 = time.perf_counter()
        res = solve(ds, cfg)
        dt = time.perf_counter() - t0
        owner = Counter()
        for prob in res.problems:
            ids = Counter(key.get((int(fi), tuple(np.round(b, 6)))) for fi, b in
                          zip(prob.frames, prob.boxes))
            owner[ids.most_common(1)[0][0]] += 1
        out[name] = {"seconds": round(dt, 3), "objects": len(res.objects),
                     "distinct_true": sum(1 for k in owner if k is not None),
                     "duplicates": sum(v - 1 for k, v in owner.items() if k is not None),
                     "false": owner.get(None, 0)}
    out["auto_over_given"] = round(out["auto"]["seconds"] / out["given"]["seconds"], 2)
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=200)
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--videos", type=int, default=1)
    ap.add_argument("--profile", default="medium")
    ap.add_argument("--variant", default="standard")
    ap.add_argument("--solve", action="store_true")
    ap.add_argument("--set", action="append", default=[], help="track.key=value")
    ap.add_argument("--out", type=Path)
    ap.add_argument("--cache", type=Path, help="keep the simulated videos in this folder")
    a = ap.parse_args()
    over = {}
    for s in a.set:
        k, v = s.split("=")
        sec, key = k.split(".")
        over.setdefault(sec, {})[key] = json.loads(v)
    cfg = merge(default_config(), over)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.videos):
            seed = a.seed + i
            key = f"{a.profile}-{a.variant}-{a.objects}x{a.frames}-{seed}"
            folder = (a.cache or Path(tmp)) / key
            if not (folder / "centres.npy").is_file():
                folder.mkdir(parents=True, exist_ok=True)
                kw = {"n_objects": a.objects or 8}
                video = generate(folder, seed=seed, n_frames=a.frames, profile=a.profile,
                                 variant=a.variant, **kw)
                write_json_atomic(folder / "detections.json", video.detections)
                np.save(folder / "centres.npy", [o.centre_world() for o in video.objects])
            path = folder / "detections.json"
            ds = parse_detections(json.loads(path.read_text()), file=str(path), base_dir=folder)
            centres = list(np.load(folder / "centres.npy"))
            row = {"seed": seed, **analyse(centres, ds, cfg)}
            if a.solve:
                row["solve"] = solve_stats(ds, merge(cfg, {"association": {"mode": "auto"}}),
                                           merge(cfg, {"association": {"mode": "given"}}))
            rows.append(row)
            sys.stdout.write(json.dumps(row) + "\n")
            sys.stdout.flush()
    if a.out:
        a.out.write_text(json.dumps({"command": shlex.join(["python", *sys.argv]),
                                     "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
