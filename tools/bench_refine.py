#!/usr/bin/env python
"""Camera refinement on simulated pose drift: Scan2CAD accuracy and camera errors.

Each seeded simulated video (profile ``medium`` by default) is solved four times with the
default configuration: with the true poses (plain and refined: refinement must cost nothing
there), with drifted poses
(:func:`vid2cad_fg.kit.synth.drift.drift_poses`: a random walk of 2 cm and 0.6 degrees per frame
plus 1 cm / 0.5 degree jitter, RMS norms; the detections unchanged, made with the true
cameras) and with the drifted poses refined (``cameras.refine``). Reported: class and global
accuracy of each, the share of the drift's loss the refinement recovers, and the mean camera
errors (centre distance, rotation angle) of the drifted and the refined poses against the
truth. Writes ``benchmarks/refine/bench.json`` and ``bench.md``.

    python tools/bench_refine.py                      # 20 medium videos, seeds 0-19
    python tools/bench_refine.py --seed 100 --videos 10 --cameras '{"rounds": 2}'   # tuning

The ``cameras`` section (the model, its sigmas, ``floor_sigma_m``, the object check) was
chosen on seeds 100-109 and 100-119 (``--seed 100 --videos 20``); the reported runs use the
held-out seeds 0-19, 500-519 and 600-619 (docs/refine.md).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.eval.scan2cad import EvalResult, aggregate, evaluate
from vid2cad_fg.io import parse_detections, parse_scene, write_json_atomic
from vid2cad_fg.kit.synth.drift import DriftModel, drift_poses, pose_errors
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.pipeline import solve

ROWS = ("true", "true_refined", "drifted", "refined")
"""true_refined: the true poses refined (refinement must cost nothing there)."""


CAMERA_ROWS = ("drifted", "refined", "true_refined")


def run_video(job: tuple) -> dict:
    """One video: the four solves' evaluations, times and the camera errors."""
    profile, seed, frames, cameras = job
    with tempfile.TemporaryDirectory() as tmp:
        video = generate(Path(tmp), seed=seed, n_frames=frames, profile=profile)
        gt = parse_scene(video.scene)
        true = parse_detections(video.detections, base_dir=Path(tmp))
        drifted = parse_detections(drift_poses(video.detections, seed, DriftModel()),
                                   base_dir=Path(tmp))
        base = merge(default_config(), {"solver": {"workers": 1}})
        refine = merge(base, {"cameras": {**cameras, "refine": True}})
        out = {"seed": seed}
        results = {}
        for row, ds, cfg in (("true", true, base), ("true_refined", true, refine),
                             ("drifted", drifted, base), ("refined", drifted, refine)):
            t0 = time.perf_counter()
            results[row] = solve(ds, cfg)
            out[row] = {"eval": evaluate(gt, parse_scene(results[row].to_json())),
                        "seconds": time.perf_counter() - t0}
        result = results["refined"]
        given = np.stack([f.camera.camera_to_world for f in drifted.frames])
        refined = np.stack([np.asarray(c["camera_to_world"]) for c in result.cameras])
        exact = np.stack([np.asarray(c["camera_to_world"])
                          for c in results["true_refined"].cameras])
        out["camera"] = {"drifted": _errors(given, video.poses),
                         "refined": _errors(refined, video.poses),
                         "true_refined": _errors(exact, video.poses)}
    return out


def _errors(poses: np.ndarray, truth: np.ndarray) -> dict:
    t, r = pose_errors(poses, truth)
    return {"t_m": float(t.mean()), "r_deg": float(r.mean()), "t_last_m": float(t[-1]),
            "r_last_deg": float(r[-1])}


def summarise(videos: list[dict]) -> dict:
    rows = {}
    for row in ROWS:
        acc: EvalResult = aggregate([v[row]["eval"] for v in videos])
        rows[row] = {"class_avg": 100 * acc.class_average(),
                     "global_avg": 100 * acc.global_average(),
                     "per_class": {c: 100 * a for c, a in acc.per_class().items()},
                     "seconds": sum(v[row]["seconds"] for v in videos),
                     **_object_errors(acc)}
    recovered = {k: _recovered(rows, k) for k in ("class_avg", "global_avg")}
    cams = {state: {k: float(np.mean([v["camera"][state][k] for v in videos]))
                    for k in ("t_m", "r_deg", "t_last_m", "r_last_deg")}
            for state in CAMERA_ROWS}
    per_video = [{"seed": v["seed"],
                  **{row: round(100 * v[row]["eval"].global_average(), 1) for row in ROWS},
                  "camera": v["camera"]} for v in videos]
    return {"rows": rows, "recovered": recovered, "camera": cams, "videos": per_video}


def _object_errors(acc: EvalResult) -> dict:
    """Median and capped mean (at 0.5 m) of the ground-truth objects' translation errors
    (metres; an object without a same-class prediction counts 0.5 m): a continuous companion
    of the thresholded accuracy."""
    t = np.array([0.5 if o.t_err is None else min(o.t_err, 0.5) for o in acc.objects])
    return {"t_median_m": float(np.median(t)) if t.size else float("nan"),
            "t_mean_capped_m": float(t.mean()) if t.size else float("nan")}


def _recovered(rows: dict, key: str) -> float | None:
    """Share of the drift's loss that refinement wins back (1 = all, target >= 0.5)."""
    lost = rows["true"][key] - rows["drifted"][key]
    return None if lost <= 0 else (rows["refined"][key] - rows["drifted"][key]) / lost


def markdown(r: dict) -> str:
    s = r["summary"]
    lines = [f"# bench_refine\n\nCommand: `{r['command']}`  ",
             f"Machine: {r['machine']}, {r['wall_s']:.0f} s wall\n",
             (f"{r['settings']['videos']} simulated `{r['settings']['profile']}` videos, "
             f"{r['settings']['frames']} frames, seeds {r['settings']['seed']}-"
             f"{r['settings']['seed'] + r['settings']['videos'] - 1}; drift (RMS norms per "
             f"frame): walk {r['settings']['drift']['walk_m']} m / "
             f"{r['settings']['drift']['walk_deg']} deg, jitter "
             f"{r['settings']['drift']['jitter_m']} m / {r['settings']['drift']['jitter_deg']}"
             f" deg; cameras config: `{json.dumps(r['settings']['cameras'])}`. Accuracy in % "
             "(Scan2CAD 20 cm / 20 deg / 20 %), time summed over the videos.\n"),
             ("| poses | class avg. | global avg. | object error median (m) | object error "
              "mean, capped at 0.5 m | time (s) |"), "|---|---|---|---|---|---|"]
    for row in ROWS:
        x = s["rows"][row]
        lines.append(f"| {row} | {x['class_avg']:.1f} | {x['global_avg']:.1f} | "
                     f"{x['t_median_m']:.3f} | {x['t_mean_capped_m']:.3f} | "
                     f"{x['seconds']:.1f} |")
    rec = s["recovered"]
    lines.append("\nShare of the drift's loss recovered by refinement (target >= 0.5): class "
                 f"{_fmt(rec['class_avg'])}, global {_fmt(rec['global_avg'])}.\n")
    lines += [("| camera error vs truth | mean centre (m) | mean rotation (deg) | last frame "
               "centre (m) | last frame rotation (deg) |"), "|---|---|---|---|---|"]
    for state in CAMERA_ROWS:
        c = s["camera"][state]
        lines.append(f"| {state} | {c['t_m']:.4f} | {c['r_deg']:.3f} | {c['t_last_m']:.4f} | "
                     f"{c['r_last_deg']:.3f} |")
    lines += ["\nPer video (global %): " + ", ".join(
        f"{v['seed']}: {v['true']:.0f} / {v['true_refined']:.0f} / {v['drifted']:.0f} / "
        f"{v['refined']:.0f}"
        for v in s["videos"]) + " (true / true, refined / drifted / drifted, refined)"]
    return "\n".join(lines) + "\n"


def _fmt(x: float | None) -> str:
    return "n/a (no loss)" if x is None else f"{x:.2f}"


def machine() -> str:
    return (f"{platform.platform()}, {os.cpu_count()} cores, Python "
            f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="medium")
    ap.add_argument("--videos", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--workers", type=int, default=0, help="processes (0: one per core)")
    ap.add_argument("--cameras", default="{}",
                    help="JSON overrides of the cameras config section (tuning)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "refine")
    args = ap.parse_args()
    cameras = json.loads(args.cameras)
    merge(default_config(), {"cameras": cameras})             # a bad key fails here
    jobs = [(args.profile, args.seed + k, args.frames, cameras) for k in range(args.videos)]
    t0 = time.perf_counter()
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(min(args.workers or os.cpu_count() or 1, len(jobs))) as pool:
        videos = list(pool.imap(run_video, jobs))
    report = {"command": "python " + " ".join(shlex.quote(a) for a in sys.argv),
              "machine": machine(), "wall_s": time.perf_counter() - t0,
              "settings": {"profile": args.profile, "videos": args.videos, "seed": args.seed,
                           "frames": args.frames, "cameras": cameras,
                           "drift": vars(DriftModel())},
              "summary": summarise(videos)}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "bench.json", report)
    (args.out / "bench.md").write_text(markdown(report))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
