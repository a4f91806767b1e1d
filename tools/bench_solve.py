#!/usr/bin/env python
"""Speed and memory of ``vid2cad-fg solve`` on synthetic videos.

Measures (1) in-process solve time of 40-frame videos with 5, 15 and 40 objects, (2) the same
runs as whole processes (``python -m vid2cad_fg solve``, imports included) with their peak
resident memory, (3) per-object time for 10, 40, 160 and 640 frames, (4) the 40 objects x
160 frames whole-process target with both associations (given: track_id; auto, the default:
tracker + merging), on procedural CADs and on the real ShapeNet CADs of
``../shared/data/cads`` (``cads.json``; skipped when absent) with a cold and a warm CAD disk
cache, and with ``--scale`` (5) automatic against given association on growing videos up to
200 objects x 500 frames, with the fitted exponents of the time in objects and in frames.
Writes ``benchmarks/bench_solve.json`` and ``.md``.

    python tools/bench_solve.py            # full run (a few minutes on 2 cores)
    python tools/bench_solve.py --quick    # fewer repeats
    python tools/bench_solve.py --scale    # also the scaling grid (tens of minutes)
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.io import parse_detections, write_json_atomic
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.pipeline import solve

REAL_CADS = ROOT.parent / "shared" / "data" / "cads" / "cads.json"


def make_video(folder: Path, n_objects: int, n_frames: int, seed: int = 0,
               cad_index: Path | None = None):
    """Write a `medium`-profile simulated video into ``folder`` (real CADs from ``cad_index``
    if given); returns (path, DetectionSet)."""
    folder.mkdir(parents=True, exist_ok=True)
    det, _ = synth_video(folder, seed=seed, n_objects=n_objects, n_frames=n_frames,
                         profile="medium", cad_index=cad_index)
    path = write_json_atomic(folder / "detections.json", det)
    roots = [cad_index.parent] if cad_index else []
    return path, parse_detections(det, file=str(path), base_dir=folder, cad_roots=roots)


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


def whole_process(path: Path, out: Path, association: str = "given",
                  cad_root: Path | None = None, cache: Path | None = None) -> dict:
    """Wall time and peak RSS of one ``python -m vid2cad_fg solve`` process (CAD disk cache in
    ``cache``, default: a fresh folder beside ``out``, i.e. cold)."""
    cmd = [sys.executable, "-m", "vid2cad_fg", "solve", str(path), "-o", str(out), "--quiet",
           "--association", association]
    if cad_root is not None:
        cmd += ["--cad-root", str(cad_root)]
    env = {**os.environ, "VID2CAD_FG_CACHE": str(cache or out.parent / f"cache-{time.time()}")}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env)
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
    parser.add_argument("--scale", action="store_true", help="also the scaling grid")
    parser.add_argument("--note", default="", help="a note on the machine (e.g. under load)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    parser.add_argument("--crowded-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.crowded_child:
        crowded_child(args.crowded_child)
        return 0
    repeats = 3 if args.quick else 7
    report = {"command": shlex.join(["python", "tools/bench_solve.py", *sys.argv[1:]]),
              "note": args.note,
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
        report["target_40x160"] = targets(tmp, repeats)
        if args.scale:
            report["scaling"] = scaling(tmp)
            report["crowded_frame"] = crowded_frame()
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "bench_solve.json", report)
    (args.out / "bench_solve.md").write_text(markdown(report))
    sys.stdout.write(markdown(report))
    return 0


def crowded_child(n: int) -> None:
    """Track two frames of ``n`` random detections each (the child process of
    :func:`crowded_frame`)."""
    import numpy as np

    from vid2cad_fg.associate.tracker import track_detections
    from vid2cad_fg.core.types import Camera, Detection, DetectionSet, Frame

    rng = np.random.default_rng(0)
    K = np.array([[1000.0, 0, 648], [0, 1000, 484], [0, 0, 1]])
    frames = []
    for f in range(2):
        T = np.eye(4)
        T[0, 3] = 0.01 * f
        xy = rng.uniform(0, 1200, (n, 2)) * [1, 0.75]
        wh = rng.uniform(10, 80, (n, 2))
        dets = [Detection(cls="chair", score=0.9, box=np.r_[p, p + s], center=p + s / 2)
                for p, s in zip(xy, wh)]
        frames.append(Frame(index=f, camera=Camera(K=K, width=1296, height=968,
                                                   world_to_camera=T), detections=dets))
    track_detections(DetectionSet(frames=frames), default_config())


def crowded_frame(n: int = 20_000) -> dict:
    """Wall time and peak RSS of tracking two frames of ``n`` detections each."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--crowded-child", str(n)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    if status != 0:
        raise RuntimeError(f"{cmd} failed with status {status}")
    return {"detections_per_frame": n, "wall_s": time.perf_counter() - t0,
            "peak_rss_mb": usage.ru_maxrss / 1024.0}


def targets(tmp: Path, repeats: int) -> list[dict]:
    """40 x 160 whole processes: procedural / real CADs x given / auto association, CAD cache
    cold and warm (best of ``repeats`` warm runs, as the targets allow a warm cache)."""
    rows = []
    kinds = [("procedural", None)] + ([("real ShapeNet", REAL_CADS)] if REAL_CADS.is_file()
                                      else [])
    for name, index in kinds:
        folder = tmp / f"big-{name.split()[0]}"
        path, ds = make_video(folder, 40, 160, cad_index=index)
        root = index.parent if index else None
        for association in ("given", "auto"):
            cold = whole_process(path, folder / "out.json", association, root)
            cache = folder / "warm-cache"
            whole_process(path, folder / "out.json", association, root, cache)
            warm = [whole_process(path, folder / "out.json", association, root, cache)
                    for _ in range(max(1, repeats // 2))]
            rows.append({"cads": name, "association": association,
                         "detections": sum(len(f.detections) for f in ds.frames),
                         "cold": cold, "warm": min(warm, key=lambda r: r["wall_s"])})
    return rows


def scaling(tmp: Path) -> dict:
    """In-process solve time, auto and given, on growing videos; fitted exponents."""
    grid = [(25, 200), (50, 200), (100, 200), (50, 100), (50, 400), (200, 500)]
    rows = []
    for n_obj, n_frames in grid:
        _, ds = make_video(tmp / f"s{n_obj}x{n_frames}", n_obj, n_frames, seed=3)
        given = in_process(ds, 1)
        auto = in_process(ds, 1, association="auto")
        rows.append({"objects": n_obj, "frames": n_frames, "detections": given["detections"],
                     "given_s": given["median_s"], "auto_s": auto["median_s"],
                     "auto_objects": auto["objects"]})
    return {"rows": rows, "exponent_objects": _exponent(rows, "objects", 200),
            "exponent_frames": _exponent(rows, "frames", 50)}


def _exponent(rows: list[dict], key: str, fixed: int) -> dict:
    """Least-squares slope of log time over log ``key`` at the other size fixed."""
    other = "frames" if key == "objects" else "objects"
    sel = [r for r in rows if r[other] == fixed]
    x = [math.log(r[key]) for r in sel]
    return {m: _slope(x, [math.log(r[f"{m}_s"]) for r in sel]) for m in ("given", "auto")}


def _slope(x: list[float], y: list[float]) -> float:
    mx, my = sum(x) / len(x), sum(y) / len(y)
    return sum((a - mx) * (b - my) for a, b in zip(x, y)) / sum((a - mx) ** 2 for a in x)


def machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d")}


def markdown(r: dict) -> str:
    note = f" ({r['note']})" if r.get("note") else ""
    lines = [f"# bench_solve\n\nCommand: `{r['command']}`  ", f"Machine: {r['machine']}{note}\n",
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
    lines += ["", ("40 objects x 160 frames, whole process (`vid2cad-fg solve`), CAD disk cache "
              "cold / warm:"), "", ("| CADs | association | detections | cold | warm | "
              "peak RSS |"), "|---|---|---|---|---|---|"]
    for t in r["target_40x160"]:
        lines.append(f"| {t['cads']} | {t['association']} | {t['detections']} | "
                     f"{t['cold']['wall_s']:.2f} s | {t['warm']['wall_s']:.2f} s | "
                     f"{t['warm']['peak_rss_mb']:.0f} MB |")
    if r.get("scaling"):
        sc = r["scaling"]
        lines += ["", "Scaling, in-process (given vs auto association):", "",
                  "| objects x frames | detections | given | auto | auto / given |",
                  "|---|---|---|---|---|"]
        for s in sc["rows"]:
            lines.append(f"| {s['objects']} x {s['frames']} | {s['detections']} | "
                         f"{s['given_s']:.2f} s | {s['auto_s']:.2f} s | "
                         f"{s['auto_s'] / s['given_s']:.1f} |")
        eo, ef = sc["exponent_objects"], sc["exponent_frames"]
        c = r["crowded_frame"]
        lines += ["", (f"Tracking two frames of {c['detections_per_frame']} detections each: "
                  f"{c['wall_s']:.1f} s, peak RSS {c['peak_rss_mb']:.0f} MB.")]
        lines += ["", (f"Fitted exponent of the time in objects (200 frames): given "
                  f"{eo['given']:.2f}, auto {eo['auto']:.2f}; in frames (50 objects): given "
                  f"{ef['given']:.2f}, auto {ef['auto']:.2f}.")]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
