#!/usr/bin/env python
"""How far the scene priors' estimates (up, floor, room yaw) are from the truth, in F.

Usage::

    python tools/prior_scene_error.py record PROFILE VARIANT FIRST_SEED END_SEED OUT.jsonl
    python tools/prior_scene_error.py report OUT.jsonl [...]

``record`` solves each bench video (8 objects, 40 frames, procedural rooms, whose walls run
along the world x and y axes on the floor z = 0) with the automatic association and writes,
for the objects that enter the last scene-prior pass, their class, detections, solved
lowest point and yaw, and those of the ground-truth object holding most of their
detections. ``report`` prints the up estimate's tilt, the floor error at the true objects
that stand on the floor (the signed distance of their true lowest point from the estimated
floor plane) for several floor estimators, and the room-yaw error for several room
estimators. Results: benchmarks/assumption_variants/session14_prior/README.md.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg import pipeline
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import quat_to_matrix
from vid2cad_fg.graph.priors.floor_plane import estimate_up, weighted_median
from vid2cad_fg.graph.priors.walls import estimate_layout, horizontal_basis, offset, yaws
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.simulate import synth_video

CFG = default_config()
FLOOR = set(CFG["floor"]["classes"])
WALL = set(CFG["manhattan"]["classes"])


def _key(frame, box) -> tuple:
    return (int(frame), tuple(np.round(np.asarray(box, dtype=float), 6).tolist()))


def _lowest(R, centre, s, verts, up) -> np.ndarray:
    pts = centre + (verts * s) @ R.T
    return pts[int(np.argmin(pts @ up))]


def record_video(seed: int, profile: str, variant: str) -> dict:
    seen: dict = {}
    orig = pipeline.scene_prior_pass

    def spy(problems, results, cfg, *a, **k):          # the last call's inputs stay
        seen["last"] = (list(problems), list(results))
        return orig(problems, results, cfg, *a, **k)

    pipeline.scene_prior_pass = spy
    try:
        with tempfile.TemporaryDirectory() as tmp:
            d, s = synth_video(Path(tmp), seed=seed, n_objects=8, n_frames=40,
                               profile=profile, variant=variant)
            ds = parse_detections(d, file="x", base_dir=Path(tmp))
            pipeline.solve(ds, merge(CFG, {"association": {"mode": "auto"},
                                           "solver": {"workers": 1}}))
    finally:
        pipeline.scene_prior_pass = orig
    gt = {str(o["id"]): g for o, g in zip(s["objects"], parse_scene(s, file="gt").objects)}
    owner = {_key(f.index, det.box): str(det.track_id) for f in ds.frames
             for det in f.detections}
    problems, results = seen["last"]
    Rs = np.stack([r.R for r in results])
    up = estimate_up(Rs, np.array([p.n for p in problems], dtype=float),
                     float(CFG["floor"]["max_up_deg"]))
    if up is None:
        return {"seed": seed, "up": None, "objs": []}
    basis = horizontal_basis(up)
    objs = []
    for p, r in zip(problems, results):
        tid, k = Counter(owner.get(_key(f, b)) for f, b in zip(p.frames, p.boxes)).most_common(1)[0]
        o = {"cls": p.cls, "n": int(p.n), "low": _lowest(r.R, r.centre, r.s, p.verts, up).tolist(),
             "yaw": float(yaws(r.R[None], basis)[0][0]),
             "upright": float(yaws(r.R[None], basis)[1][0]), "purity": k / p.n}
        if tid in gt:
            g = gt[tid]
            Rg = quat_to_matrix(np.asarray(g.q, dtype=float))
            cg = np.asarray(g.t) + Rg @ (np.asarray(g.s) * p.box_centre)
            o["gt_low"] = _lowest(Rg, cg, np.asarray(g.s), p.verts, np.array([0.0, 0, 1])).tolist()
            o["gt_yaw"] = float(yaws(Rg[None], basis)[0][0])
        objs.append(o)
    return {"seed": seed, "up": up.tolist(), "objs": objs}


def fit_plane(points: np.ndarray, w: np.ndarray, up: np.ndarray, tol: float,
              sigma_up: float) -> tuple[np.ndarray, float]:
    """A robust (Tukey) weighted plane through the (N, 3) points near the median floor, its
    normal held to ``up`` with a Gaussian prior of ``sigma_up`` radians per axis."""
    normal, height = up, weighted_median(points @ up, w)
    basis = horizontal_basis(up)
    for _ in range(5):
        r = points @ normal - height
        near = np.abs(r) <= tol
        if near.sum() < 3:
            break
        sb = max(1.4826 * float(np.median(np.abs(r[near]))), 0.01)
        W = near * w / w[near].mean() * np.clip(1 - (r / (4.685 * sb)) ** 2, 0, None) ** 2 / sb ** 2
        if np.count_nonzero(W) < 3:
            break
        A = np.stack([points @ basis[0], points @ basis[1], -np.ones(len(points))], axis=1)
        M = A.T @ (A * W[:, None]) + np.diag([sigma_up ** -2, sigma_up ** -2, 0.0])
        a, b, h = np.linalg.solve(M, A.T @ (W * -(points @ up)))
        n = up + a * basis[0] + b * basis[1]
        normal, height = n / np.linalg.norm(n), float(h / np.linalg.norm(n))
    return normal, height


FLOORS = {
    "default: median, weight = detections": lambda on, up: (
        up, weighted_median(np.array([o["low"] for o in on]) @ up, _n(on))),
    "median, unweighted": lambda on, up: (
        up, weighted_median(np.array([o["low"] for o in on]) @ up, np.ones(len(on)))),
    "median, true up (oracle)": lambda on, up: (
        np.array([0.0, 0, 1]), weighted_median(np.array([o["low"] for o in on])[:, 2], _n(on))),
    "median without trash bins": lambda on, up: (
        up, weighted_median(np.array([o["low"] for o in on]) @ up,
                            np.array([0.0 if o["cls"] == "trashbin" else o["n"] for o in on])
                            + 1e-9)),
    "plane fit, sigma_up 2.5 deg": lambda on, up: fit_plane(
        np.array([o["low"] for o in on]), _n(on), up, 0.3, np.radians(2.5)),
}


def _n(on: list[dict]) -> np.ndarray:
    return np.array([o["n"] for o in on], dtype=float)


def _inlier_room(th, w, deg=10.0):
    room = estimate_layout(th, w, 0.0)
    for _ in range(3):
        near = np.abs(offset(th, room)) <= np.radians(deg)
        if w[near].sum() > 0:
            room = estimate_layout(th[near], w[near], 0.0)
    return room


ROOMS = {"default: circular mean of 4 yaw": lambda th, w: estimate_layout(th, w, 0.0),
         "mean of the objects within 10 deg of it": _inlier_room}


def report(paths: list[str]) -> None:
    videos = [v for p in paths for v in map(json.loads, Path(p).read_text().splitlines())
              if v["up"] is not None]
    tilt = [np.degrees(np.arccos(min(1.0, v["up"][2]))) for v in videos]
    print(f"{len(videos)} videos; up tilt (deg) median {np.median(tilt):.2f}, "
          f"90th pct {np.percentile(tilt, 90):.2f}")
    print("floor error at the true floor-standing objects (m):")
    for name, est in FLOORS.items():
        d = []
        for v in videos:
            on = [o for o in v["objs"] if o["cls"] in FLOOR]
            if len(on) < CFG["floor"]["min_objects"]:
                continue
            n, h = est(on, np.array(v["up"]))
            d += [abs(np.array(o["gt_low"]) @ n - h) for o in on
                  if "gt_low" in o and o["gt_low"][2] < 0.03 and o["purity"] > 0.5]
        d = np.array(d)
        print(f"  {name:40s} {len(d)} objects, median {np.median(d):.3f}, "
              f"> 0.2 m {np.mean(d > 0.2):.2f}, > 0.3 m {np.mean(d > 0.3):.2f}")
    _rooms(videos)


def _rooms(videos: list[dict]) -> None:
    print("room yaw error (deg) and the wall-class objects' own yaws:")
    aligned = [abs(np.degrees(offset(o["yaw"], 0.0))) for v in videos for o in v["objs"]
               if o["cls"] in WALL and "gt_yaw" in o and abs(np.degrees(offset(o["gt_yaw"], 0.0))) < 6]
    print(f"  true wall-aligned objects' solved yaw off the walls: median {np.median(aligned):.1f},"
          f" 75th pct {np.percentile(aligned, 75):.1f}")
    for name, est in ROOMS.items():
        e = []
        for v in videos:
            on = [o for o in v["objs"] if o["cls"] in WALL and o["upright"] >= 0.9]
            th, w = np.array([o["yaw"] for o in on]), _n(on)
            if len(on) < CFG["manhattan"]["min_objects"] or estimate_layout(
                    th, w, CFG["manhattan"]["min_coherence"]) is None:
                continue
            e.append(abs(np.degrees(offset(est(th, w), 0.0))))
        e = np.array(e)
        print(f"  {name:40s} {len(e)} videos, median {np.median(e):.1f}, > 10 deg "
              f"{np.mean(e > 10):.2f}")


def main(argv: list[str]) -> None:
    if argv[0] == "record":
        with open(argv[5], "w") as fh:
            for seed in range(int(argv[3]), int(argv[4])):
                fh.write(json.dumps(record_video(seed, argv[1], argv[2])) + "\n")
                fh.flush()
    else:
        report(argv[1:])


if __name__ == "__main__":
    main(sys.argv[1:])
