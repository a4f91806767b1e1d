"""Benchmark the default detector on held-out rendered scenes.

    python tools/bench_detect.py [--model models/default_detector.onnx] [--scenes 100] \\
        [--frames 40] [--objects 8] [--seed 1000] [--workers 0] [-o benchmarks/bench_detect]

(a) frames/s of the model through :class:`vid2cad_fg.detect.runner.Detector` on 640 x 480
    images (preprocessing included), (b) detection quality against the noise-free amodal
    ground truth of every frame: box AP@0.5 (class-aware, VOC all-point, mean over classes;
    predictions on visible-but-undetectable objects are ignored), and over the true positives
    the median rotation error (symmetry-aware, degrees), scale error |mean(s / s_gt) - 1| and
    centre error (pixels of the 640 x 480 image), (c) the full pipeline driven by the model's
    detections (``vid2cad_fg.solve``, default configuration plus the model's recommended
    ``solver_config``, as ``vid2cad-fg run`` solves: automatic association, fg) vs the
    single-frame baseline on the same detections, Scan2CAD accuracy (class / global average).
Held-out seeds start at ``--seed`` (training uses seeds >= 100000). Writes ``<out>.json`` and
``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from datetime import date
from pathlib import Path

import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vid2cad_fg.core.geometry import (
    project_points,
    quat_to_matrix,
    symmetric_rotation_error,
)
from vid2cad_fg.detect.runner import Detector, detections_frames

IOU = 0.5
MIN_DEPTH = 0.3


def held_out_video(folder: Path, seed: int, n_frames: int, n_objects: int):
    """A held-out synthetic video (VGA camera, clean ground truth) and its rendered frames."""
    from vid2cad_fg.kit.synth.render import render_frames
    from vid2cad_fg.kit.synth.simulate import generate

    video = generate(folder, seed=seed, n_objects=n_objects, n_frames=n_frames,
                     profile="clean", intrinsics="vga")
    return video, render_frames(video)


def frame_records(video, images: list[np.ndarray]) -> list[dict]:
    """Frame records for :func:`detections_frames`."""
    return [{"index": int(f["index"]), "time": f["time"], "image": im, "K": f["K"],
             "camera_to_world": f["camera_to_world"], "width": f["width"],
             "height": f["height"]} for f, im in zip(video.detections["frames"], images)]


def with_cad_ids(frames: list[dict], cad_models: list[dict]) -> list[dict]:
    """Give every detection the ``cad_id`` of the nearest model of its class by shape code
    (the class's first model when it has no code)."""
    for frame in frames:
        for d in frame["detections"]:
            pool = [m for m in cad_models if m["class"] == d["class"]]
            if not pool:
                continue
            if "shape_code" in d and all("code" in m for m in pool):
                dist = [np.linalg.norm(np.subtract(m["code"], d["shape_code"])) for m in pool]
                d["cad_id"] = pool[int(np.argmin(dist))]["id"]
            else:
                d["cad_id"] = pool[0]["id"]
    return frames


def detections_doc(detector: Detector, video, images: list[np.ndarray]) -> dict:
    """The detections.json document of the model's detections on a video."""
    cad_models = video.detections["cad_models"]
    frames = with_cad_ids(detections_frames(detector, frame_records(video, images)),
                          cad_models)
    return {"format": "vid2cad-detections", "version": 1, "scene": video.scene["scene"],
            "boxes": detector.box_kind, "cad_models": cad_models, "frames": frames,
            "solver_config": detector.info.solver_config}


# --- (a) speed -------------------------------------------------------------------------------

def speed(detector: Detector, images: list[np.ndarray], repeats: int = 2) -> dict:
    """Frames per second of ``detector.detect`` over ``images`` (best of ``repeats``)."""
    detector.detect(images[:4])                       # warm up
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        detector.detect(images)
        best = min(best, time.perf_counter() - start)
    return {"frames": len(images), "seconds": best, "fps": len(images) / best,
            "batch_size": detector.batch_size, "input_hw": list(detector.info.input_hw)}


# --- (b) detection quality -------------------------------------------------------------------

def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) IoU of (n, 4) and (m, 4) xyxy boxes."""
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    return inter / np.maximum(area_a[:, None] + area_b[None] - inter, 1e-9)


def ignore_boxes(video, k: int, detected: set[int]) -> list[tuple[str, np.ndarray]]:
    """(class, amodal box) of the objects in front of frame ``k`` that are not in its
    ground truth (too occluded, truncated or small to count)."""
    T_cw = np.linalg.inv(video.poses[k])
    out = []
    for i, o in enumerate(video.objects):
        X = o.world_vertices()
        if i in detected or (X @ T_cw[2, :3] + T_cw[2, 3]).min() < MIN_DEPTH:
            continue
        if video.visibility[k].visible[i] <= 0:
            continue
        uv = project_points(video.camera.K, T_cw, X)
        out.append((o.cls, np.concatenate([uv.min(0), uv.max(0)])))
    return out


def match_frame(video, k: int, preds: list[dict]) -> tuple[list[tuple], list[dict]]:
    """Greedy matching of one frame's predictions (descending score) to its ground truth.

    Returns (per prediction: (class, score, is_tp) for the AP, unless ignored) and the
    error records of the true positives.
    """
    gts = video.detections["frames"][k]["detections"]
    ignore = ignore_boxes(video, k, {g["track_id"] for g in gts})
    used, scored, errors = set(), [], []
    for p in sorted(preds, key=lambda d: -d["score"]):
        j, iou = _best(p, gts, used)
        if iou >= IOU:
            used.add(j)
            scored.append((p["class"], p["score"], True))
            errors.append(_errors(p, gts[j], video.objects[gts[j]["track_id"]].symmetry))
        elif not _ignored(p, ignore):
            scored.append((p["class"], p["score"], False))
    return scored, errors


def _best(p: dict, gts: list[dict], used: set[int]) -> tuple[int, float]:
    cand = [j for j, g in enumerate(gts) if g["class"] == p["class"] and j not in used]
    if not cand:
        return -1, 0.0
    ious = box_iou(np.array([p["box"]]), np.array([gts[j]["box"] for j in cand]))[0]
    return cand[int(np.argmax(ious))], float(ious.max())


def _ignored(p: dict, ignore: list[tuple[str, np.ndarray]]) -> bool:
    boxes = [b for c, b in ignore if c == p["class"]]
    return bool(boxes) and float(box_iou(np.array([p["box"]]), np.array(boxes)).max()) >= IOU


def _errors(p: dict, g: dict, symmetry: str) -> dict:
    R, R_gt = quat_to_matrix(np.array(p["rotation"])), quat_to_matrix(np.array(g["rotation"]))
    rot = np.degrees(symmetric_rotation_error(R, R_gt, symmetry))
    scale = abs(float(np.mean(np.divide(p["scale"], g["scale"]))) - 1.0)
    centre = float(np.linalg.norm(np.subtract(p["center"], g["center"])))
    return {"rot_deg": float(rot), "scale": scale, "centre_px": centre,
            "flip": bool(rot > 45.0)}


def average_precision(scored: list[tuple], n_gt: dict[str, int]) -> dict[str, float]:
    """VOC all-point AP per class with ground truth."""
    out = {}
    for cls, n in n_gt.items():
        items = sorted([s for s in scored if s[0] == cls], key=lambda s: -s[1])
        tp = np.cumsum([s[2] for s in items]) if items else np.zeros(0)
        fp = np.cumsum([not s[2] for s in items]) if items else np.zeros(0)
        recall = tp / n if len(items) else np.zeros(0)
        precision = tp / np.maximum(tp + fp, 1e-9) if len(items) else np.zeros(0)
        r = np.concatenate([[0.0], recall, [1.0]])
        p = np.concatenate([[0.0], precision, [0.0]])
        p = np.maximum.accumulate(p[::-1])[::-1]
        out[cls] = float(np.sum((r[1:] - r[:-1]) * p[1:]))
    return out


def quality(scored: list[tuple], errors: list[dict], n_gt: dict[str, int]) -> dict:
    """AP@0.5 (mean over classes and per class) and median errors of the true positives."""
    ap = average_precision(scored, n_gt)
    med = {k: float(np.median([e[k] for e in errors])) if errors else None
           for k in ("rot_deg", "scale", "centre_px")}
    return {"ap50_mean": float(np.mean(list(ap.values()))), "ap50_per_class": ap,
            "n_gt": n_gt, "n_tp": len(errors),
            "median_rot_deg": med["rot_deg"], "median_scale_err": med["scale"],
            "median_centre_px": med["centre_px"],
            "rot_within_20deg": float(np.mean([e["rot_deg"] <= 20 for e in errors]))
            if errors else None,
            "flip_rate": float(np.mean([e["flip"] for e in errors])) if errors else None}


# --- (c) pipeline --------------------------------------------------------------------------

PIPELINES = {"fg (default: auto association)": {},
             "single-frame": {"solver": {"method": "single-frame"}}}


def pipeline_results(doc: dict, base: Path, gt_doc: dict) -> dict:
    """Scan2CAD EvalResult of every pipeline on one video's detections."""
    from vid2cad_fg import solve
    from vid2cad_fg.eval.scan2cad import evaluate
    from vid2cad_fg.io import parse_detections, parse_scene

    dets = parse_detections(doc, file="detections", base_dir=base)
    gt = parse_scene(gt_doc, file="scene")
    out = {}
    for name, cfg in PIPELINES.items():
        cfg = json.loads(json.dumps(cfg))
        cfg.setdefault("solver", {})["workers"] = 1
        result = solve(dets, cfg)
        out[name] = evaluate(gt, parse_scene(result.to_json(), file=name))
    return out


def summary(results: list) -> dict:
    from vid2cad_fg.eval.scan2cad import aggregate

    agg = aggregate(results)
    return {"class_average": agg.class_average(), "global_average": agg.global_average(),
            "per_class": agg.per_class(), "n_gt": sum(agg.n_gt.values())}


# --- a ScanNet-layout folder (examples/rendered_room) -----------------------------------------

def run_folder(detector: Detector, folder: Path) -> dict:
    """Run the pieces of ``vid2cad-fg run`` on a ScanNet-layout folder with a scene.json:
    open_video -> Detector -> detections.json -> solve (fg and single-frame) -> Scan2CAD
    accuracy, once with the folder's cad_models.json (CAD files with paths) and once with
    the model's own code table (``Detector.cad_models()``: no files, canonical boxes)."""
    from vid2cad_fg.io.video_reader import open_video

    frames = open_video(folder)
    records = [{"index": f.index, "image": f.load(), "K": f.K,
                "camera_to_world": f.camera_to_world, "width": f.width, "height": f.height,
                "image_name": str(Path(f.image_path).relative_to(folder))} for f in frames]
    detected = detections_frames(detector, records)
    gt = json.loads((folder / "scene.json").read_text())
    models_file = folder / "cad_models.json"
    tables = {"code table only": detector.cad_models()}
    if models_file.is_file():
        tables = {"cad_models.json": json.loads(models_file.read_text()), **tables}
    out = {"folder": _relative(folder), "frames": len(frames),
           "detections": sum(len(f["detections"]) for f in detected), "pipeline": {}}
    for label, cad_models in tables.items():
        doc = {"format": "vid2cad-detections", "version": 1, "scene": folder.name,
               "boxes": detector.box_kind, "cad_models": cad_models,
               "solver_config": detector.info.solver_config,
               "frames": with_cad_ids(json.loads(json.dumps(detected)), cad_models)}
        for k, v in pipeline_results(doc, folder, gt).items():
            out["pipeline"][f"{k}, {label}"] = summary([v])
    return out


def _relative(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path)


# --- driver ----------------------------------------------------------------------------------

def scene_results(job: tuple[Path, int, int, int]) -> tuple[list, list, dict, dict]:
    """One held-out scene: (AP records, true-positive errors, GT counts per class, Scan2CAD
    EvalResult per pipeline)."""
    model, seed, n_frames, n_objects = job
    detector = Detector(model)
    scored, errors, n_gt = [], [], {}
    with tempfile.TemporaryDirectory() as tmp:
        video, images = held_out_video(Path(tmp), seed, n_frames, n_objects)
        doc = detections_doc(detector, video, images)
        for k, frame in enumerate(doc["frames"]):
            s, e = match_frame(video, k, frame["detections"])
            scored += s
            errors += e
            for g in video.detections["frames"][k]["detections"]:
                n_gt[g["class"]] = n_gt.get(g["class"], 0) + 1
        return scored, errors, n_gt, pipeline_results(doc, Path(tmp), video.scene)


def run(model: Path, n_scenes: int, n_frames: int, n_objects: int, seed: int,
        workers: int = 0) -> dict:
    """Everything the report needs (scenes in ``workers`` processes; 0 = one per core)."""
    import multiprocessing as mp
    import os

    with tempfile.TemporaryDirectory() as tmp:       # speed: on the first scene, alone
        _, images = held_out_video(Path(tmp), seed, n_frames, n_objects)
        fps = speed(Detector(model), images)
    scored, errors, n_gt = [], [], {}
    per_pipe: dict[str, list] = {k: [] for k in PIPELINES}
    jobs = [(model, seed + i, n_frames, n_objects) for i in range(n_scenes)]
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(max(1, min(workers or os.cpu_count() or 1, n_scenes))) as pool:
        for s, e, n, pipes in tqdm(pool.imap(scene_results, jobs), total=len(jobs),
                                   desc="scenes", unit="scene", leave=False):
            scored += s
            errors += e
            for cls, count in n.items():
                n_gt[cls] = n_gt.get(cls, 0) + count
            for name, res in pipes.items():
                per_pipe[name].append(res)
    return {"speed": fps, "quality": quality(scored, errors, n_gt),
            "pipeline": {k: summary(v) for k, v in per_pipe.items()},
            "settings": {"model": _relative(model), "scenes": n_scenes, "frames": n_frames,
                         "objects": n_objects, "seeds": [seed, seed + n_scenes - 1],
                         "image": "640x480 (VGA preset), rendered by vid2cad_fg.kit.synth.render"}}


def machine() -> dict:
    import os

    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpus": os.cpu_count(), "processor": platform.processor(),
            "date": date.today().isoformat()}


def _f(value: float | None, mult: float = 1.0, digits: int = 1) -> str:
    """A number for the table, '-' when undefined."""
    if value is None or not np.isfinite(value):
        return "-"
    return f"{mult * value:.{digits}f}"


def markdown(report: dict, command: str) -> str:
    """The .md report."""
    s, q = report["speed"], report["quality"]
    speed_line = (f"{s['fps']:.1f} frames/s ({s['frames']} frames of 640x480 in "
                  f"{s['seconds']:.2f} s, input {s['input_hw'][0]}x{s['input_hw'][1]}, batch "
                  f"{s['batch_size']}, preprocessing included)")
    header = ("| box AP@0.5 (mean over classes) | median rotation error | median scale error "
              "| median centre error | rot <= 20 deg | flips (> 45 deg) | TP |")
    row = (f"| {_f(q['ap50_mean'], 100)} | {_f(q['median_rot_deg'])} deg | "
           f"{_f(q['median_scale_err'], 100)} % | {_f(q['median_centre_px'])} px | "
           f"{_f(q['rot_within_20deg'], 100, 0)} % | {_f(q['flip_rate'], 100, 0)} % | "
           f"{q['n_tp']} |")
    per_class = ", ".join(f"{c} {100 * v:.0f} ({q['n_gt'][c]} GT)"
                          for c, v in q["ap50_per_class"].items())
    lines = ["# bench_detect", "", f"Command: `{command}`  ", f"Machine: {report['machine']}",
             "", f"Settings: {report['settings']}", "", "## (a) speed", "", speed_line, "",
             "## (b) detection quality (held-out scenes)", "", header,
             "|---|---|---|---|---|---|---|", row, "", f"AP@0.5 per class: {per_class}", "",
             "## (c) pipeline on the model's detections (Scan2CAD accuracy)", "",
             "| method | class avg. | global avg. | #GT |", "|---|---|---|---|"]
    for name, r in report["pipeline"].items():
        lines.append(f"| {name} | {_f(r['class_average'], 100)} | "
                     f"{_f(r['global_average'], 100)} | {r['n_gt']} |")
    if "example" in report:
        ex = report["example"]
        title = f"## {ex['folder']} ({ex['frames']} frames, {ex['detections']} detections)"
        lines += ["", title, "", "| method | class avg. | global avg. | #GT |",
                  "|---|---|---|---|"]
        lines += [f"| {k} | {_f(r['class_average'], 100)} | {_f(r['global_average'], 100)} "
                  f"| {r['n_gt']} |" for k, r in ex["pipeline"].items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, default=ROOT / "models/default_detector.onnx")
    p.add_argument("--scenes", type=int, default=100)
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--objects", type=int, default=8)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--workers", type=int, default=0, help="processes (0: one per core)")
    p.add_argument("--example", type=Path, default=ROOT / "examples/rendered_room",
                   help="also run this ScanNet-layout folder with its scene.json")
    p.add_argument("-o", "--output", type=Path, default=ROOT / "benchmarks/bench_detect")
    a = p.parse_args(argv)
    start = time.perf_counter()
    report = run(a.model, a.scenes, a.frames, a.objects, a.seed, a.workers)
    if a.example is not None and (a.example / "scene.json").is_file():
        report["example"] = run_folder(Detector(a.model), a.example)
    report["machine"] = machine()
    report["seconds"] = time.perf_counter() - start
    command = "python tools/bench_detect.py " + " ".join(argv if argv is not None
                                                         else sys.argv[1:])
    report["command"] = command.strip()
    a.output.parent.mkdir(parents=True, exist_ok=True)
    a.output.with_suffix(".json").write_text(json.dumps(report, indent=1, default=float))
    a.output.with_suffix(".md").write_text(markdown(report, report["command"]))
    print(markdown(report, report["command"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
