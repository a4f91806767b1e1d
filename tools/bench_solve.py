#!/usr/bin/env python
"""Speed and memory of ``vid2cad-fg solve`` on synthetic videos.

Measures (1) in-process solve time of 40-frame videos with 5, 15 and 40 objects, (2) the same
runs as whole processes (``python -m vid2cad_fg solve``, imports included) with their peak
resident memory, (3) per-object time for 10, 40, 160 and 640 frames, and (4) the 40 objects x
160 frames whole-process target. Writes ``benchmarks/bench_solve.json`` and ``.md``.

    python tools/bench_solve.py            # full run (about a minute on 2 cores)
    python tools/bench_solve.py --quick    # fewer repeats
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.config import default_config, merge
from vid2cad_fg.io import parse_detections, write_json_atomic
from vid2cad_fg.pipeline import solve
from vid2cad_fg.synth.video import synth_video


def make_video(folder: Path, n_objects: int, n_frames: int, seed: int = 0):
    """Write a `medium`-profile simulated video into ``folder``; returns (path, DetectionSet)."""
    folder.mkdir(parents=True, exist_ok=True)
    det, _ = synth_video(folder, seed=seed, n_objects=n_objects, n_frames=n_frames,
                         profile="medium")
    path = write_json_atomic(folder / "detections.json", det)
    return path, parse_detections(det, file=str(path), base_dir=folder)


def in_process(ds, repeats: int, association: str = "given", **solver) -> dict:
    """Median and best wall time of ``solve`` (data already loaded, CAD cache warm)."""
    cfg = merge(default_config(), {"solver": solver, "association": {"mode": association}})
    solve(ds, cfg)                                            # warm the CAD cache
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = solve(ds, cfg)
        times.append(time.perf_counter() - t0)
    n_det = sum(p.n for p in result.problems)
    return {"median_s": statistics.median(times), "best_s": min(times),
            "objects": len(result.objects), "detections": n_det}


def whole_process(path: Path, out: Path) -> dict:
    """Wall time and peak RSS of one ``python -m vid2cad_fg solve`` process."""
    cmd = [sys.executable, "-m", "vid2cad_fg", "solve", str(path), "-o", str(out), "--quiet",
           "--association", "given"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if status != 0:
        raise RuntimeError(f"{cmd} failed with status {status}")
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024.0}


def per_object(tmp: Path, frames: list[int], repeats: int) -> list[dict]:
    rows = []
    for n in frames:
        _, ds = make_video(tmp / f"one_{n}", 1, n, seed=11)
        r = in_process(ds, repeats)
        rows.append({"frames": n, "detections": r["detections"], "median_s": r["median_s"],
                     "per_detection_ms": 1e3 * r["median_s"] / max(r["detections"], 1)})
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 repeats instead of 7")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    args = parser.parse_args()
    repeats = 3 if args.quick else 7
    report = {"command": "python tools/bench_solve.py" + (" --quick" if args.quick else ""),
              "machine": machine(), "videos": [], "per_object": [], "target_40x160": None}
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for n_obj in (5, 15, 40):
            path, ds = make_video(tmp / f"v{n_obj}", n_obj, 40)
            row = {"objects": n_obj, "frames": 40, "in_process": in_process(ds, repeats),
                   "in_process_serial": in_process(ds, repeats, workers=1),
                   "in_process_auto": in_process(ds, repeats, association="auto"),
                   "process": whole_process(path, tmp / f"v{n_obj}" / "out.json")}
            report["videos"].append(row)
        report["per_object"] = per_object(tmp, [10, 40, 160, 640], repeats)
        path, _ = make_video(tmp / "big", 40, 160)
        report["target_40x160"] = whole_process(path, tmp / "big" / "out.json")
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "bench_solve.json", report)
    (args.out / "bench_solve.md").write_text(markdown(report))
    sys.stdout.write(markdown(report))
    return 0


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d")}


def markdown(r: dict) -> str:
    lines = [f"# bench_solve\n\nCommand: `{r['command']}`  ", f"Machine: {r['machine']}\n",
             "Given association (track_id) except the `auto` column (tracker + merging).\n",
             ("| objects x frames | detections | solve in-process (median) | serial | auto | "
              "whole process | peak RSS |"), "|---|---|---|---|---|---|---|"]
    for v in r["videos"]:
        ip, ser, pr = v["in_process"], v["in_process_serial"], v["process"]
        lines.append(f"| {v['objects']} x {v['frames']} | {ip['detections']} | "
                     f"{ip['median_s']:.3f} s | {ser['median_s']:.3f} s | "
                     f"{v['in_process_auto']['median_s']:.3f} s | {pr['wall_s']:.2f} s | "
                     f"{pr['peak_rss_mb']:.0f} MB |")
    lines += ["", "| frames (1 object) | detections | time | per detection |", "|---|---|---|---|"]
    for p in r["per_object"]:
        lines.append(f"| {p['frames']} | {p['detections']} | {p['median_s'] * 1e3:.1f} ms | "
                     f"{p['per_detection_ms']:.3f} ms |")
    t = r["target_40x160"]
    lines += ["", (f"40 objects x 160 frames, whole process: {t['wall_s']:.2f} s, "
              f"peak RSS {t['peak_rss_mb']:.0f} MB"), ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
