#!/usr/bin/env python
"""Latency and accuracy of the online mapper (vid2cad_fg/online) beside the batch solve.

Measured in one run, on seeded simulated videos:

1. Latency: ``OnlineMapper.add_frame`` wall time per frame: on a room whose 20 objects stay
   in view (the camera backs off until every object is in the image and sweeps 1.2 m
   sideways; :func:`in_view_video`, 60 and 240 frames), over the frames with 20 live
   objects, and on the 20-object handheld ``medium`` videos (40 and 100 frames, where objects
   leave the view and fewer are live), with the live-object counts; median, p95 and max, and
   the share of a frame's time in its parts (validation, tracker step, start solves,
   re-linearisations, iSAM2 update). Targets (issue 16): median <= 5 ms, p95 <= 30 ms with
   20 live objects.
2. Accuracy: Scan2CAD class and global average (vid2cad_fg/eval) of ``finish()`` against the
   batch ``solve`` on the same videos, per bench profile (low, medium, high, mask2cad).
   Target: within 1 point.
3. ``result()`` halfway through each video: its objects, the ground-truth objects detected in
   the first half, and the Scan2CAD accuracy of the halfway result on those.

Writes ``benchmarks/online/bench_online.json`` and ``.md`` (with the command and the machine).

    python tools/bench_online.py                 # 3 videos per profile (some minutes)
    python tools/bench_online.py --videos 1      # quicker
    python tools/bench_online.py --baseline DIR  # also the latency of another checkout's
                                                 # mapper (e.g. the previous commit), same run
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.environ.get("VID2CAD_BENCH_ROOT", str(ROOT)))   # --baseline's checkout
sys.path += [p for p in os.environ.get("VID2CAD_BENCH_SITE", "").split(os.pathsep) if p]

import numpy as np

from vid2cad_fg.core.types import Scene
from vid2cad_fg.eval.scan2cad import aggregate, evaluate
from vid2cad_fg.io import parse_detections, parse_scene, write_json_atomic
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.online import OnlineMapper
from vid2cad_fg.pipeline import solve

OUT = ROOT / "benchmarks" / "online"
PROFILES = ("low", "medium", "high", "mask2cad")
ONE = {"solver": {"workers": 1}}
MANY_LIVE = 20
PARTS = {"validate": "_validated", "track": "_assoc", "start solves": "_create_waiting",
         "re-linearise": "_relinearise_due", "isam2 update": "_commit"}
"""A frame's parts: the OnlineMapper methods (``_assoc``: its association's ``step``) timed."""


def in_view_video(folder: Path, seed: int, n_objects: int, n_frames: int,
                  profile: str = "medium") -> dict:
    """A detections document of a procedural room (the simulator's) seen from outside: the
    camera looks at the room's middle from behind a top corner, backed off until every
    object's vertices are in the image at both ends of a 1.2 m sideways sweep, 6 frames a
    second, so that every object stays in view (and live) the whole video."""
    from vid2cad_fg.core.geometry import project_points
    from vid2cad_fg.kit.synth import simulate as sim
    from vid2cad_fg.kit.synth.camera import camera_poses

    noise, cam = sim.get_profile(profile), sim.get_intrinsics("scannet", None, None)
    library, _ = sim._libraries(folder, None, None, False)
    rng = {k: np.random.default_rng([seed, v]) for k, v in sim.STREAMS.items()}
    room, objects = sim.place_objects(rng["layout"], library, n_objects, None,
                                      sim._variant("standard"))
    aim = np.array([*room.centre, room.floor + 0.5])
    back = np.array([*room.origin[:2], room.floor + room.size[2]]) - aim
    back /= np.linalg.norm(back)
    side = np.cross(back, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    points = np.concatenate([o.world_vertices() for o in objects])
    for dist in np.arange(1.0, 40.0, 0.25):
        eyes = aim + dist * back + np.linspace(-0.6, 0.6, n_frames)[:, None] * side
        g = aim - eyes
        poses = camera_poses(eyes, np.arctan2(g[:, 1], g[:, 0]),
                             np.arctan2(-g[:, 2], np.linalg.norm(g[:, :2], axis=1)),
                             np.zeros(n_frames))
        if all(_inside(project_points(cam.K, np.linalg.inv(T), points), cam)
               for T in poses[[0, -1]]):
            break
    det = sim._Detector(noise, cam, "amodal", library, objects, rng["detector"],
                        rng["false_positives"])
    frames = [det.frame(k, k / 6.0, poses[k])[0] for k in range(n_frames)]
    return {"format": "vid2cad-detections", "version": 1, "scene": f"in_view_{seed:04d}",
            "boxes": "amodal", "cad_models": library.entries, "frames": frames}


def _inside(uv: np.ndarray, cam, margin: float = 20.0) -> bool:
    return bool(np.all((uv > margin) & (uv < np.array([cam.width, cam.height]) - margin)))


class _Parts:
    """Wall time of the PARTS of each add_frame of one mapper (instance attributes wrapped)."""

    def __init__(self, mapper: OnlineMapper):
        self.seconds = {name: 0.0 for name in PARTS}
        for name, attr in PARTS.items():
            if attr != "_assoc" and not hasattr(mapper, attr):     # an older mapper
                continue
            if attr == "_assoc":
                mapper._assoc.step = self._timed(name, mapper._assoc.step)
            else:
                setattr(mapper, attr, self._timed(name, getattr(mapper, attr)))

    def _timed(self, name: str, fn):
        def run(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += time.perf_counter() - t0
        return run


def feed(folder: Path, doc: dict, parts: dict | None = None
         ) -> tuple[OnlineMapper, list[float], list[int], dict]:
    """A mapper fed every frame: per-frame seconds, live objects after each frame, and the
    result() document after the first half; ``parts``: filled with the seconds of each of
    PARTS over the whole video."""
    mapper = OnlineMapper({k: v for k, v in doc.items() if k != "frames"}, ONE,
                          base_dir=folder)
    timer = _Parts(mapper) if parts is not None else None
    seconds, live, half = [], [], None
    for k, frame in enumerate(doc["frames"]):
        seconds.append(mapper.add_frame(frame).seconds)
        live.append(mapper.stats()["live"])
        if k == len(doc["frames"]) // 2 - 1:
            half = mapper.result()
    if timer is not None:
        parts.update(timer.seconds)
    return mapper, seconds, live, half


def latency_run(n_frames: int, seed: int, video: str) -> dict:
    """add_frame latency on one 20-object medium video: ``in-view`` (:func:`in_view_video`)
    or ``handheld`` (the simulator's walk through the room)."""
    parts: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        if video == "in-view":
            doc = in_view_video(Path(tmp), seed, 20, n_frames)
        else:
            doc, _ = synth_video(Path(tmp), seed=seed, n_objects=20, n_frames=n_frames,
                                 profile="medium")
        _, seconds, live, _ = feed(Path(tmp), doc, parts)
    ms = np.array(seconds) * 1e3
    many = ms[np.array(live) >= MANY_LIVE]
    total = float(np.sum(seconds))
    return {"video": video, "frames": n_frames, "seed": seed, "objects": 20,
            "all": _stats(ms), f"live>={MANY_LIVE}": _stats(many),
            "live_max": int(max(live)), "live_median": float(np.median(live)),
            "parts_ms_per_frame": {k: round(1e3 * v / n_frames, 2) for k, v in parts.items()},
            "parts_share": {k: round(v / total, 3) for k, v in parts.items()}}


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
             (f"| video | frames | live max | live median | all: median / p95 / max ms | "
             f"live >= {MANY_LIVE}: n, median / p95 / max ms | ms per frame: "
             + ", ".join(PARTS) + " |"), "|---|---|---|---|---|---|---|"]
    for r in report["latency"]:
        a, m = r["all"], r[f"live>={MANY_LIVE}"]
        many = (f"{m['n']}, {m['median_ms']} / {m['p95_ms']} / {m['max_ms']}" if m["n"]
                else "0")
        parts = " / ".join(str(r["parts_ms_per_frame"][k]) for k in PARTS)
        lines.append(f"| {r['video']} | {r['frames']} | {r['live_max']} | {r['live_median']} "
                     f"| {a['median_ms']} / {a['p95_ms']} / {a['max_ms']} | {many} | "
                     f"{parts} |")
    if "baseline" in report:
        lines += ["", (f"Before (the mapper of `{report['baseline']['checkout']}`, measured in "
                  "the same run, just before):"), "",
                  (f"| video | frames | live max | all: median / p95 / max ms | live >= "
                  f"{MANY_LIVE}: n, median / p95 / max ms |"), "|---|---|---|---|---|"]
        for r in report["baseline"]["latency"]:
            a, m = r["all"], r[f"live>={MANY_LIVE}"]
            many = (f"{m['n']}, {m['median_ms']} / {m['p95_ms']} / {m['max_ms']}" if m["n"]
                    else "0")
            lines.append(f"| {r['video']} | {r['frames']} | {r['live_max']} | "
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


def latencies(seed: int, long: bool = True) -> list[dict]:
    """The latency runs: the in-view room (60 frames, and 240 with ``long``), the handheld
    videos (40 and 100 frames)."""
    return [latency_run(60, seed, "in-view")] + \
        ([latency_run(240, seed, "in-view")] if long else []) + \
        [latency_run(40, seed, "handheld"), latency_run(100, seed, "handheld")]


def baseline(checkout: Path, seed: int) -> list[dict]:
    """The latency runs but the 240-frame one (an older mapper's frames may cost seconds
    there) with ``checkout``'s package (this file's videos and timing)."""
    import site
    import subprocess

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "latency.json"
        # python -S: no .pth files, so an editable install of this checkout cannot shadow
        # the other one; the site-packages are put on the path by hand
        env = {**os.environ, "VID2CAD_BENCH_ROOT": str(Path(checkout).resolve()),
               "VID2CAD_BENCH_SITE": os.pathsep.join(site.getsitepackages())}
        subprocess.run([sys.executable, "-S", __file__, "--latency-only", str(out), "--seed",
                        str(seed)], env=env, check=True)
        return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=3, help="videos per profile")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--baseline", type=Path, help="a checkout whose mapper's latency is "
                    "measured too, in a subprocess of this run (before / after)")
    ap.add_argument("--latency-only", type=Path, help=argparse.SUPPRESS)  # --baseline's child
    args = ap.parse_args(argv)
    start = time.perf_counter()
    if args.latency_only:
        write_json_atomic(args.latency_only, latencies(args.seed, long=False))
        return 0
    if args.baseline and not (args.baseline / "vid2cad_fg" / "online").is_dir():
        ap.error(f"--baseline {args.baseline}: no vid2cad_fg/online there")
    before = baseline(args.baseline, args.seed) if args.baseline else None
    latency = latencies(args.seed)
    runs = [accuracy_run(p, args.seed + k) for p in PROFILES for k in range(args.videos)]
    report = {"command": "python tools/bench_online.py " + shlex.join(argv or sys.argv[1:]),
              "machine": machine(), "latency": latency, "accuracy": summarise(runs),
              "seconds": round(time.perf_counter() - start, 1)}
    if before is not None:
        report["baseline"] = {"checkout": str(args.baseline), "latency": before}
    args.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out / "bench_online.json", report)
    (args.out / "bench_online.md").write_text(markdown(report))
    print(markdown(report))
    print(json.dumps({"seconds": report["seconds"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
