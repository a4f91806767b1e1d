#!/usr/bin/env python
"""Latency and accuracy of the online mapper (vid2cad_fg/online) beside the batch solve.

Measured in one run, on seeded simulated videos:

1. Latency: ``OnlineMapper.add_frame`` wall time per frame on 20-object ``medium`` videos
   (40 and 100 frames): median, p95 and max over all frames and over the frames where at
   least 10 objects were live, with the live-object counts. Targets (issue 16): median <= 5 ms,
   p95 <= 30 ms with 20 live objects.
2. Accuracy: Scan2CAD class and global average (vid2cad_fg/eval) of ``finish()`` against the
   batch ``solve`` on the same videos, per bench profile (low, medium, high, mask2cad).
   Target: within 1 point.
3. ``result()`` halfway through each video: its objects, the ground-truth objects detected in
   the first half, and the Scan2CAD accuracy of the halfway result on those.

Writes ``benchmarks/online/bench_online.json`` and ``.md`` (with the command and the machine).

    python tools/bench_online.py                 # 3 videos per profile (some minutes)
    python tools/bench_online.py --videos 1      # quicker
"""

from __future__ import annotations

import argparse
import json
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

from vid2cad_fg.core.types import Scene
from vid2cad_fg.eval.scan2cad import aggregate, evaluate
from vid2cad_fg.io import parse_detections, parse_scene, write_json_atomic
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.online import OnlineMapper
from vid2cad_fg.pipeline import solve

OUT = ROOT / "benchmarks" / "online"
PROFILES = ("low", "medium", "high", "mask2cad")
ONE = {"solver": {"workers": 1}}
MANY_LIVE = 10


def feed(folder: Path, doc: dict) -> tuple[OnlineMapper, list[float], list[int], dict]:
    """A mapper fed every frame: per-frame seconds, live objects after each frame, and the
    result() document after the first half."""
    mapper = OnlineMapper({k: v for k, v in doc.items() if k != "frames"}, ONE,
                          base_dir=folder)
    seconds, live, half = [], [], None
    for k, frame in enumerate(doc["frames"]):
        seconds.append(mapper.add_frame(frame).seconds)
        live.append(mapper.stats()["live"])
        if k == len(doc["frames"]) // 2 - 1:
            half = mapper.result()
    return mapper, seconds, live, half


def latency_run(n_frames: int, seed: int) -> dict:
    """add_frame latency on one 20-object medium video."""
    with tempfile.TemporaryDirectory() as tmp:
        doc, _ = synth_video(Path(tmp), seed=seed, n_objects=20, n_frames=n_frames,
                             profile="medium")
        _, seconds, live, _ = feed(Path(tmp), doc)
    ms = np.array(seconds) * 1e3
    many = ms[np.array(live) >= MANY_LIVE]
    return {"frames": n_frames, "seed": seed, "objects": 20,
            "all": _stats(ms), f"live>={MANY_LIVE}": _stats(many),
            "live_max": int(max(live)), "live_median": float(np.median(live))}


def _stats(ms: np.ndarray) -> dict:
    if not len(ms):
        return {"n": 0}
    return {"n": len(ms), "median_ms": round(float(np.median(ms)), 2),
            "p95_ms": round(float(np.percentile(ms, 95)), 2),
            "max_ms": round(float(ms.max()), 2)}


def accuracy_run(profile: str, seed: int) -> dict:
    """Batch solve, online finish() and the halfway result() of one video."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        doc, scene_doc = synth_video(folder, seed=seed, n_frames=40, profile=profile)
        gt = parse_scene(scene_doc)
        t0 = time.perf_counter()
        batch = solve(parse_detections(doc, base_dir=folder), ONE).to_json()
        batch_s = time.perf_counter() - t0
        mapper, seconds, _, half = feed(folder, doc)
        t0 = time.perf_counter()
        final = mapper.finish()
        finish_s = time.perf_counter() - t0
    seen = _seen_in_first_half(doc)
    gt_half = Scene(objects=[o for o in gt.objects if o.id in seen], scene=gt.scene)
    return {"profile": profile, "seed": seed, "gt": gt, "gt_half": gt_half,
            "batch": parse_scene(batch), "finish": parse_scene(final),
            "half": parse_scene(half), "n_half": len(half["objects"]),
            "n_gt_half": len(gt_half.objects), "batch_s": batch_s,
            "online_s": sum(seconds) + finish_s, "add_frames_s": sum(seconds)}


def _seen_in_first_half(doc: dict) -> set:
    frames = doc["frames"][: len(doc["frames"]) // 2]
    return {d.get("track_id") for f in frames for d in f["detections"]} - {None}


def summarise(runs: list[dict]) -> dict:
    out = {}
    for profile in PROFILES:
        mine = [r for r in runs if r["profile"] == profile]
        if not mine:
            continue
        acc = {k: aggregate([evaluate(r["gt"], r[k]) for r in mine])
               for k in ("batch", "finish")}
        half = aggregate([evaluate(r["gt_half"], r["half"]) for r in mine])
        row = {k: {"class": round(100 * a.class_average(), 1),
                   "global": round(100 * a.global_average(), 1)} for k, a in acc.items()}
        row["halfway"] = {"objects": sum(r["n_half"] for r in mine),
                          "gt_detected_so_far": sum(r["n_gt_half"] for r in mine),
                          "class": round(100 * half.class_average(), 1),
                          "global": round(100 * half.global_average(), 1)}
        row["videos"] = len(mine)
        row["batch_s"] = round(sum(r["batch_s"] for r in mine), 2)
        row["online_s"] = round(sum(r["online_s"] for r in mine), 2)
        out[profile] = row
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or _cpu_model()}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def markdown(report: dict) -> str:
    lines = ["# Online mapper: latency and accuracy beside the batch solve", "",
             f"Command: `{report['command']}`", "",
             (f"Machine: {report['machine']['processor']}, {report['machine']['cpus']} cores "
             f"({report['machine']['platform']}, Python {report['machine']['python']}); "
             "a shared machine, other jobs running."), "",
             "## add_frame latency (20-object medium videos)", "",
             (f"| frames | live max | live median | all: median / p95 / max ms | "
             f"live >= {MANY_LIVE}: n, median / p95 ms |"), "|---|---|---|---|---|"]
    for r in report["latency"]:
        a, m = r["all"], r[f"live>={MANY_LIVE}"]
        many = (f"{m['n']}, {m['median_ms']} / {m['p95_ms']}" if m["n"] else "0")
        lines.append(f"| {r['frames']} | {r['live_max']} | {r['live_median']} | "
                     f"{a['median_ms']} / {a['p95_ms']} / {a['max_ms']} | {many} |")
    lines += ["", "Targets: median <= 5 ms, p95 <= 30 ms with 20 live objects.", "",
              "## Accuracy (Scan2CAD, %, 40-frame videos)", "",
              ("| profile | videos | batch class / global | finish() class / global | "
              "halfway result(): objects / GT detected so far, class / global | "
              "batch s | online s |"), "|---|---|---|---|---|---|---|"]
    for p, r in report["accuracy"].items():
        h = r["halfway"]
        lines.append(f"| {p} | {r['videos']} | {r['batch']['class']} / {r['batch']['global']}"
                     f" | {r['finish']['class']} / {r['finish']['global']} | {h['objects']} / "
                     f"{h['gt_detected_so_far']}, {h['class']} / {h['global']} | "
                     f"{r['batch_s']} | {r['online_s']} |")
    lines += ["", "Target: finish() within 1 point of the batch solve (class and global).", ""]
    lines += report.get("notes", [])
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=3, help="videos per profile")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    start = time.perf_counter()
    latency = [latency_run(40, args.seed), latency_run(100, args.seed)]
    runs = [accuracy_run(p, args.seed + k) for p in PROFILES for k in range(args.videos)]
    report = {"command": "python tools/bench_online.py " + shlex.join(argv or sys.argv[1:]),
              "machine": machine(), "latency": latency, "accuracy": summarise(runs),
              "seconds": round(time.perf_counter() - start, 1)}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "bench_online.json", report)
    (args.out / "bench_online.md").write_text(markdown(report))
    print(markdown(report))
    print(json.dumps({"seconds": report["seconds"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
