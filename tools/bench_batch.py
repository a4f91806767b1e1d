#!/usr/bin/env python
"""Throughput and memory of ``vid2cad-fg batch`` on simulated videos.

Writes ``--videos`` seeded `medium`-profile videos (40 frames, 4-12 objects) into a temporary
folder, then runs the whole command (``python -m vid2cad_fg batch ... --force``, imports and
start-up included) with 1 and 2 local workers and on a local Ray (``--engine ray --workers 2``),
and reports:

* throughput in videos per minute, and the 2-worker speed-up over 1 worker;
* Ray's start-up (a bare ``ray.init(num_cpus=2)`` + ``shutdown``) and its per-video overhead:
  ``(Ray wall - Ray start-up - 2-worker wall) x 2 / videos``, the worker-seconds Ray adds to
  each video over the local pool;
* peak RSS per worker: the largest of any worker over the 2-worker run (``ru_maxrss`` in each
  video's ``batch.json``), and of a fresh worker that solves only the largest video;
* that the three runs wrote the same alignments (to 1e-9, ``solver.seconds`` excluded);
* the same three runs through ``run_batch`` in the bench's own warm process (no Python
  start-up or imports; Ray started beforehand and its workers warmed by one pass), the
  steady-state throughput and the cleaner measure of Ray's per-video overhead.

Writes ``benchmarks/bench_batch.json`` and ``.md``.

    python tools/bench_batch.py                       # full run: 50 videos
    python tools/bench_batch.py --videos 10 --note "measured under load"
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.io import write_json_atomic
from vid2cad_fg.kit.synth.simulate import synth_video

RAY_START = ("import logging, os, ray, time; os.environ.setdefault('RAY_USAGE_STATS_ENABLED', "
             "'0'); t = time.perf_counter(); "
             "ray.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING, "
             "log_to_driver=False); ray.shutdown(); print(time.perf_counter() - t)")


def make_videos(root: Path, n: int, seed: int, frames: int) -> list[dict]:
    """``root/v000 ...``: ``n`` videos with 4-12 objects; returns their sizes."""
    sizes = []
    for i in range(n):
        folder = root / f"v{i:03d}"
        folder.mkdir(parents=True)
        det, _ = synth_video(folder, seed=seed + i, n_objects=4 + (seed + i) % 9,
                             n_frames=frames, profile="medium")
        write_json_atomic(folder / "detections.json", det)
        sizes.append({"name": folder.name, "objects": 4 + (seed + i) % 9,
                      "detections": sum(len(f["detections"]) for f in det["frames"])})
    return sizes


def batch(source: Path, out: Path, *extra: str) -> dict:
    """Wall time of one whole ``batch --force`` process, and its per-video records."""
    cmd = [sys.executable, "-m", "vid2cad_fg", "batch", str(source), "-o", str(out),
           "--force", "--quiet", *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()}")
    records = [json.loads(p.read_text()) for p in sorted(out.glob("*/batch.json"))]
    return {"args": " ".join(extra), "wall_s": wall, "records": records}


def summary(run: dict, n: int) -> dict:
    """Throughput and memory of one run (records dropped)."""
    rss = [r["peak_rss_mb"] for r in run["records"]]
    return {"args": run["args"], "wall_s": round(run["wall_s"], 3),
            "videos_per_minute": round(60 * n / run["wall_s"], 1),
            "mean_video_s": round(sum(r["seconds"] for r in run["records"]) / n, 4),
            "workers": len({r["worker"] for r in run["records"]}),
            "peak_rss_mb_max": max(rss)}


def alignments(out: Path) -> dict[str, dict]:
    docs = {}
    for path in sorted(out.glob("*/alignments.json")):
        doc = json.loads(path.read_text())
        doc["solver"].pop("seconds", None)
        docs[path.parent.name] = doc
    return docs


def same(a: object, b: object, tol: float = 1e-9) -> bool:
    """Equal structure and values, floats within ``tol``."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(
            same(a[k], b[k], tol) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(
            same(x, y, tol) for x, y in zip(a, b))
    if isinstance(a, float):
        return isinstance(b, (int, float)) and math.isclose(a, b, rel_tol=0, abs_tol=tol)
    return a == b


def in_process(source: Path, out: Path, engine: str, workers: int) -> float:
    """Wall time of ``run_batch`` in this (warm) process: the engine alone, without Python's
    start-up and imports; a Ray engine's Ray is started before and not counted."""
    from vid2cad_fg.batch import BatchSettings, discover, run_batch

    plan = discover(source)
    t0 = time.perf_counter()
    report = run_batch(plan, BatchSettings(out_dir=out), engine, workers, force=True)
    wall = time.perf_counter() - t0
    if report.failures:
        raise SystemExit(f"run_batch {engine} x{workers}: {report.failures[0]}")
    return wall


def in_process_runs(tmp: Path, n: int, ray: bool) -> dict:
    """In-process walls of 1 / 2 local workers and of Ray on 2 CPUs; videos per minute.

    Every engine is measured warm: this process after one pass of its own (the forked local
    workers inherit it), the Ray workers after one pass of theirs."""
    from vid2cad_fg.batch.work import warm_up

    warm_up()
    in_process(tmp / "videos", tmp / "ip_warm_local", "local", 1)   # first solves, CAD cache
    walls = {"local-1": in_process(tmp / "videos", tmp / "ip1", "local", 1),
             "local-2": in_process(tmp / "videos", tmp / "ip2", "local", 2)}
    if ray:
        import logging

        import ray as ray_mod

        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        t0 = time.perf_counter()
        ray_mod.init(num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
                     log_to_driver=False)
        walls["ray-start"] = time.perf_counter() - t0
        in_process(tmp / "videos", tmp / "ip_warm", "ray", 2)    # Ray workers import once
        walls["ray-2"] = in_process(tmp / "videos", tmp / "ip_ray", "ray", 2)
        ray_mod.shutdown()
    return {k: {"wall_s": round(w, 3), "videos_per_minute": round(60 * n / w, 1)}
            for k, w in walls.items()}


def ray_start_s() -> float | None:
    proc = subprocess.run([sys.executable, "-c", RAY_START], capture_output=True, text=True,
                          check=False)
    return float(proc.stdout.split()[-1]) if proc.returncode == 0 else None


def largest_alone(tmp: Path, sizes: list[dict]) -> dict:
    """Peak RSS of a fresh worker (2-worker pool, one video) on the largest video."""
    big = max(sizes, key=lambda s: s["detections"])
    (tmp / "largest.txt").write_text(f"{tmp / 'videos' / big['name']}\n")
    run = batch(tmp / "largest.txt", tmp / "out_largest", "--workers", "2")
    return {**big, "peak_rss_mb": run["records"][0]["peak_rss_mb"],
            "seconds": run["records"][0]["seconds"]}


def measure(args: argparse.Namespace, tmp: Path) -> dict:
    sizes = make_videos(tmp / "videos", args.videos, args.seed, args.frames)
    plans = {"local-1": ("--workers", "1"), "local-2": ("--workers", "2")}
    start = None
    if not args.no_ray:
        start = ray_start_s()
        plans["ray-2"] = ("--engine", "ray", "--workers", "2")
    runs = {name: batch(tmp / "videos", tmp / f"out_{name}", *extra)
            for name, extra in plans.items()}
    docs = {name: alignments(tmp / f"out_{name}") for name in runs}
    n = args.videos
    out = {"videos": n, "frames": args.frames, "seed": args.seed,
           "detections": [s["detections"] for s in sizes],
           "runs": {k: summary(r, n) for k, r in runs.items()},
           "identical": all(same(docs["local-1"], d) for d in docs.values()),
           "largest_alone": largest_alone(tmp, sizes), "ray_start_s": start}
    out["speedup_2_vs_1"] = round(runs["local-1"]["wall_s"] / runs["local-2"]["wall_s"], 2)
    if "ray-2" in runs and start is not None:
        extra = runs["ray-2"]["wall_s"] - start - runs["local-2"]["wall_s"]
        out["ray_overhead_per_video_s"] = round(extra * 2 / n, 4)
    ip = in_process_runs(tmp, n, not args.no_ray)
    out["in_process"] = ip
    out["in_process_speedup_2_vs_1"] = round(ip["local-1"]["wall_s"] / ip["local-2"]["wall_s"],
                                             2)
    if "ray-2" in ip:
        extra = ip["ray-2"]["wall_s"] - ip["local-2"]["wall_s"]
        out["in_process_ray_overhead_per_video_s"] = round(extra * 2 / n, 4)
    return out


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d %H:%M")}


def markdown(r: dict) -> str:
    lines = ["# bench_batch", "", f"Command: `{r['command']}`  ", f"Machine: {r['machine']}  ",
             *([f"Note: {r['note']}"] if r["note"] else []), "",
             (f"{r['videos']} simulated videos (`medium`, {r['frames']} frames, 4-12 objects, "
             f"{min(r['detections'])}-{max(r['detections'])} detections), whole "
             "`vid2cad-fg batch --force` processes (start-up included)."), "",
             "| run | wall | videos / min | mean video | workers seen | peak RSS / worker |",
             "|---|---|---|---|---|---|"]
    for name, s in r["runs"].items():
        lines.append(f"| {name} (`{s['args']}`) | {s['wall_s']:.1f} s | "
                     f"{s['videos_per_minute']:.1f} | {s['mean_video_s']:.3f} s | "
                     f"{s['workers']} | {s['peak_rss_mb_max']:.0f} MB |")
    big = r["largest_alone"]
    lines += ["", (f"2 workers vs 1: {r['speedup_2_vs_1']:.2f}x (target 1.7x on a quiet "
              "2-core machine).  ")]
    if r.get("ray_start_s") is not None:
        lines.append(f"Ray start-up + shutdown: {r['ray_start_s']:.1f} s; per-video overhead "
                     f"over the local pool: {r.get('ray_overhead_per_video_s', 0):.3f} "
                     "worker-seconds.  ")
    lines += [(f"Largest video alone ({big['objects']} objects, {big['detections']} detections)"
              f": peak RSS of its fresh worker {big['peak_rss_mb']:.0f} MB, "
              f"{big['seconds']:.2f} s.  "),
              (f"Same alignments in every run (1e-9, `solver.seconds` excluded): "
              f"{r['identical']}.")]
    return "\n".join(lines + in_process_markdown(r))


def in_process_markdown(r: dict) -> list[str]:
    """The in-process table (steady-state throughput, Ray's per-video overhead)."""
    ip = r["in_process"]
    lines = ["", ("`run_batch` in the bench's process, every engine warm (no Python start-up or "
                  "imports; one pass first; Ray started before):"), "",
             "| run | wall | videos / min |", "|---|---|---|"]
    lines += [f"| {k} | {v['wall_s']:.2f} s | {v['videos_per_minute']:.1f} |"
              for k, v in ip.items() if k != "ray-start"]
    lines += ["", f"2 workers vs 1: {r['in_process_speedup_2_vs_1']:.2f}x.  "]
    if "ray-2" in ip:
        lines.append(f"Ray start-up (`ray.init(num_cpus=2)`): {ip['ray-start']['wall_s']:.1f} "
                     "s; per-video overhead over the local pool: "
                     f"{r['in_process_ray_overhead_per_video_s']:.3f} worker-seconds.")
    return [*lines, ""]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--videos", type=int, default=50, help="videos (default 50)")
    parser.add_argument("--frames", type=int, default=40, help="frames per video (40)")
    parser.add_argument("--seed", type=int, default=0, help="first seed (0)")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray run")
    parser.add_argument("--note", default="", help="a note for the report (e.g. the load)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks", help="report folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        report = measure(args, Path(tmp))
    report |= {"command": shlex.join(["python", "tools/bench_batch.py", *sys.argv[1:]]),
               "machine": machine(), "note": args.note}
    write_json_atomic(args.out / "bench_batch.json", report)
    (args.out / "bench_batch.md").write_text(markdown(report))
    print(markdown(report))
    return 0 if report["identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
