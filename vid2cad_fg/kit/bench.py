"""``vid2cad-fg bench``: the paper's Table 2 on seeded simulated videos.

Every row runs on the same videos: F (fully automatic), the given-association ablations
a1-a4, the single-frame baselines b2 / b4 / b5, and the paper's own optimiser (paper-gd) with
the tracker's and with the given association. Reported per row: Scan2CAD class and global
accuracy, per-class accuracy, solve time, ODAM 3D-box P/R/F1; plus accuracy-vs-threshold
curves (Fig. 5).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..cad.mesh import load_cad
from ..core.config import default_config, merge
from ..core.types import DetectionSet, ObjectPose, Scene
from ..eval.odam import UNIT_BOX, aggregate_odam, odam_metrics
from ..eval.scan2cad import aggregate, evaluate
from ..io import parse_detections, parse_scene
from .bootstrap import paired_interval, video_counts
from .curves import accuracy_curves

GIVEN = {"association": {"mode": "given"}}
AUTO = {"association": {"mode": "auto"}}


@dataclass(frozen=True)
class Row:
    """One line of the table: an id, what it is, and its configuration override."""

    id: str
    label: str
    config: dict
    oracle: bool = False     # b1: single frame with ground-truth depth and scale


PAPER = {"solver": {"centre_term": "ray", "yaw_hypothesis_support": 0.0},  # configs/paper.yaml
         "weights": {"t": 20.0, "kappa": 3.0, "R": 0.1, "sb": 3.0},
         "floor": {"enabled": False}, "manhattan": {"enabled": False}}

ROWS = (
    Row("F", "full automatic: tracker, mv + pred scale, symmetry", AUTO),
    Row("F-nopriors", "F without the floor and layout priors",
        {**AUTO, "floor": {"enabled": False}, "manhattan": {"enabled": False}}),
    Row("F-paper", "F with the paper's weights (configs/paper.yaml)", {**AUTO, **PAPER}),
    Row("a1", "given assoc., box term only for scale",
        {**GIVEN, "solver": {"use_scale_prior": False, "use_symmetry": False}}),
    Row("a2", "given assoc., scale prior only",
        {**GIVEN, "solver": {"use_box_term": False, "use_symmetry": False}}),
    Row("a3", "given assoc., both", {**GIVEN, "solver": {"use_symmetry": False}}),
    Row("a4", "given assoc., both + symmetry", GIVEN),
    Row("a4-nopriors", "a4 without the floor and layout priors",
        {**GIVEN, "floor": {"enabled": False}, "manhattan": {"enabled": False}}),
    Row("a4-paper", "a4 with the paper's weights (configs/paper.yaml)", {**GIVEN, **PAPER}),
    Row("b1", "single frame, ground-truth depth and scale, given assoc. (oracle)",
        {**GIVEN, "solver": {"method": "single-frame"}}, oracle=True),
    Row("b2", "single frame, class-average depth and scale, given assoc.",
        {**GIVEN, "solver": {"method": "single-frame-avg"}}),
    Row("b4", "single frame, pred. scale, depth from box, given assoc.",
        {**GIVEN, "solver": {"method": "single-frame"}}),
    Row("b5", "single frame, pred. scale, depth from box, score 0.2",
        {**AUTO, "solver": {"method": "single-frame"}}),
    Row("paper-gd", "paper objective by gradient descent, tracker assoc.",
        {**AUTO, "solver": {"method": "paper-gd"}}),
    Row("paper-gd-given", "paper objective by gradient descent, given assoc.",
        {**GIVEN, "solver": {"method": "paper-gd"}}),
)


@dataclass
class VideoRun:
    """Everything one row produced on one video."""

    row: str
    gt: Scene
    pred: Scene
    seconds: float
    odam: dict


def run_video(profile: str, seed: int, rows: tuple[Row, ...], n_frames: int,
              n_objects: int | None, cad_index: Path | None = None,
              layout: Path | None = None, variant: str = "standard",
              overrides: dict | None = None) -> list[VideoRun]:
    """Simulate one video and run every row on it.

    ``cad_index`` and ``layout`` are passed to :func:`~vid2cad_fg.kit.synth.simulate.synth_video`:
    real CAD models and a Scan2CAD annotation as the room (then ``n_objects`` is unused);
    ``variant`` names a procedural room variant (:data:`~vid2cad_fg.kit.synth.room.VARIANTS`);
    ``overrides`` (a partial configuration) go over the defaults, under each row's own.
    """
    from ..pipeline import solve
    from .synth.simulate import synth_video

    with tempfile.TemporaryDirectory() as tmp:
        kwargs = {"n_objects": n_objects} if n_objects else {}
        det_doc, scene_doc = synth_video(Path(tmp), seed=seed, n_frames=n_frames,
                                         profile=profile, cad_index=cad_index, layout=layout,
                                         variant=variant, **kwargs)
        roots = [cad_index.parent] if cad_index is not None else []
        detections = parse_detections(det_doc, file=f"{profile}-{seed}", base_dir=Path(tmp),
                                      cad_roots=roots)
        gt = parse_scene(scene_doc, file=f"{profile}-{seed}-gt")
        box_of = cad_boxes(detections)
        runs = []
        for row in rows:
            cfg = merge(merge(default_config(), overrides or {}), row.config)
            cfg["solver"]["workers"] = 1
            start = time.perf_counter()
            result = oracle_solve(detections, cfg, gt) if row.oracle else solve(detections, cfg)
            seconds = time.perf_counter() - start
            pred = parse_scene(result.to_json(), file=row.id)
            runs.append(VideoRun(row.id, gt, pred, seconds, odam_metrics(gt, pred, box_of)))
    return runs


def oracle_solve(detections: DetectionSet, cfg: dict, gt: Scene):
    """b1: the single-frame baseline given each detection's ground-truth depth and scale
    (the detection's ``track_id`` is the ground-truth object's ``id``)."""
    from ..baselines.single_frame import single_frame_objects
    from ..core.geometry import quat_to_matrix
    from ..pipeline import SolveResult

    box_of = cad_boxes(detections)
    truth = {}
    for obj in gt.objects:
        lo, hi = box_of(obj)
        s = np.asarray(obj.s, dtype=float)
        centre = np.asarray(obj.t, float) + quat_to_matrix(obj.q) @ (s * (lo + hi) / 2)
        truth[obj.id] = (centre, s)
    objects = single_frame_objects(detections, cfg, "truth", truth)
    return SolveResult(objects=objects, config=cfg, scene=detections.scene)


def cad_boxes(detections: DetectionSet):
    """``box_of(obj) -> (lo, hi)``: the canonical box of an object's CAD (unit box if none)."""
    boxes = {m.id: load_cad(m.path) for m in detections.cad_models if m.path is not None}

    def box_of(obj: ObjectPose):
        model = boxes.get(obj.cad_id)
        return (model.box_min, model.box_max) if model is not None else UNIT_BOX

    return box_of


def run_bench(profiles: list[str], n_videos: int, seed: int = 0, n_frames: int = 40,
              n_objects: int | None = None, rows: tuple[Row, ...] = ROWS,
              workers: int = 0, progress: bool = False, cad_index: Path | None = None,
              layouts: tuple[Path, ...] = (), variant: str = "standard",
              overrides: dict | None = None) -> dict:
    """Run every row on ``n_videos`` seeded videos per profile; returns the report dict.

    With ``layouts`` (Scan2CAD annotation entries), video ``k`` is laid out as
    ``layouts[k % len(layouts)]`` instead of a procedural room; ``cad_index`` supplies the
    CAD models (a vid2cad-cad-index JSON, required by a layout's real model ids);
    ``variant`` the procedural rooms' variant; ``overrides`` a partial configuration applied
    under every row's own (what a tuning run changes).
    """
    jobs = [(p, seed + k, rows, n_frames, n_objects, cad_index,
             layouts[k % len(layouts)] if layouts else None, variant, overrides)
            for p in profiles for k in range(n_videos)]
    workers = workers or os.cpu_count() or 1
    bar = tqdm(total=len(jobs), desc="bench", unit="video", disable=not progress, leave=False)
    runs: dict[str, list[VideoRun]] = {p: [] for p in profiles}
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(min(workers, len(jobs))) as pool:
        for job, out in zip(jobs, pool.imap(_run_job, jobs)):
            runs[job[0]].extend(out)
            bar.update()
    bar.close()
    return {"profiles": {p: summarise(runs[p], rows) for p in profiles},
            "settings": {"videos_per_profile": n_videos, "seed": seed, "frames": n_frames,
                         "objects": None if layouts else n_objects, "rows": [r.id for r in rows],
                         "cad_index": None if cad_index is None else str(cad_index),
                         "layouts": [str(p) for p in layouts],
                         "variant": None if layouts else variant,
                         "overrides": overrides or {}}}


def _run_job(job: tuple) -> list[VideoRun]:
    return run_video(*job)


def summarise(runs: list[VideoRun], rows: tuple[Row, ...]) -> dict:
    """Aggregate accuracy, time, ODAM and curves of each row over the videos."""
    out = {}
    for row in rows:
        mine = [r for r in runs if r.row == row.id]
        per_video = [evaluate(r.gt, r.pred) for r in mine]
        acc = aggregate(per_video)
        out[row.id] = {
            "label": row.label,
            "class_average": acc.class_average(), "global_average": acc.global_average(),
            "per_class": {c: v for c, v in acc.per_class().items()},
            "n_gt": sum(acc.n_gt.values()),
            "n_pred": sum(len(r.pred.objects) for r in mine),
            "seconds": sum(r.seconds for r in mine),
            "odam": aggregate_odam([r.odam for r in mine]),
            "curves": accuracy_curves([(r.gt, r.pred) for r in mine]),
            "video_counts": video_counts(per_video),
            "protocols": protocol_summary(mine),
        }
    return out


def protocol_summary(runs: list[VideoRun]) -> dict:
    """The same videos under the official scripts' rules (docs/evaluation.md): Scan2CAD's
    class / global averages and ROCA's Vid2CAD numbers (percent, rounded as ROCA does)."""
    from ..eval.protocols import evaluate_protocol

    pairs = [(f"video{k}", r.gt, r.pred) for k, r in enumerate(runs)]
    s2c = evaluate_protocol(pairs, "scan2cad")
    return {"scan2cad": {"class_average": s2c.class_average(),
                         "global_average": s2c.global_average()},
            "vid2cad": evaluate_protocol(pairs, "vid2cad").metrics}


TABLE_CLASSES = ("bathtub", "bookshelf", "cabinet", "chair", "display", "sofa", "table",
                 "trashbin", "other")


def format_profile(name: str, summary: dict) -> str:
    """Markdown table of one profile in the layout of the paper's Table 2."""
    head = ["id", "class avg.", "global avg."] + [c for c in TABLE_CLASSES] + [
        "F1@0.25", "F1@0.5", "time (s)"]
    lines = [f"### profile `{name}`", "", "| " + " | ".join(head) + " |",
             "|" + "---|" * len(head)]
    for rid, r in summary.items():
        cells = [rid, _pct(r["class_average"]), _pct(r["global_average"])]
        cells += [_pct(r["per_class"].get(c)) for c in TABLE_CLASSES]
        cells += [f"{r['odam']['0.25']['f1']:.2f}" if r["odam"] else "-",
                  f"{r['odam']['0.5']['f1']:.2f}" if r["odam"] else "-",
                  f"{r['seconds']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *[f"- {line}" for line in target_checks(summary)], ""]
    lines += protocol_table(summary)
    return "\n".join(lines)


def protocol_table(summary: dict) -> list[str]:
    """Markdown lines: each row's accuracy under the three protocols (docs/evaluation.md)."""
    rows = [(rid, r["protocols"]) for rid, r in summary.items() if r.get("protocols")]
    if not rows:
        return []
    lines = [("| id | vid2cad-fg class / global | scan2cad class / global | "
             "vid2cad (ROCA) category / benchmark / instance |"), "|---|---|---|---|"]
    for rid, p in rows:
        r, s, v = summary[rid], p["scan2cad"], p["vid2cad"]
        roca = " / ".join("-" if x is None or math.isnan(x) else f"{x:.1f}" for x in (
            v["category"], v["benchmark"], v["instance (all)"]))
        lines.append(f"| {rid} | {_pct(r['class_average'])} / {_pct(r['global_average'])} | "
                     f"{_pct(s['class_average'])} / {_pct(s['global_average'])} | {roca} |")
    return [*lines, ""]


def _pct(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.1f}"


# (what, row a, row b, kind): "ratio" a / b class average, "gap" a - b points, "speed" b / a
TARGETS = (
    ("F / b5 class average (target >= 3x; the paper 2.6x)", "F", "b5", "ratio"),
    ("F - paper-gd, same tracker (target >= +5 points)", "F", "paper-gd", "gap"),
    ("a4 - F, given vs automatic association (target <= 5 points; the paper 6.9)",
     "a4", "F", "gap"),
    ("a4 - paper-gd-given, same input (the core issue: >= 0)", "a4", "paper-gd-given", "gap"),
    ("F-paper - paper-gd, the same weights (>= 0 wanted)", "F-paper", "paper-gd", "gap"),
    ("F - F-nopriors, what the scene priors add (target >= 0)", "F", "F-nopriors", "gap"),
    ("a4 - a4-nopriors, the same with given association (>= 0 wanted)", "a4", "a4-nopriors",
     "gap"),
    ("paper-gd time / F time (target >= 20x)", "F", "paper-gd", "speed"),
)


PAPER_CLASS_AVERAGE = {"b1": 33.7, "b5": 11.6, "paper-gd": 30.7}
"""Class averages the paper measured on real Scan2CAD videos (METHOD.md) for the rows the
``mask2cad`` noise profile is calibrated to."""


def calibration_check(summary: dict) -> str | None:
    """One line: the calibration rows on this profile against the paper's real numbers."""
    ids = [r for r in PAPER_CLASS_AVERAGE if r in summary]
    if not ids:
        return None
    ours = " / ".join(f"{100 * summary[r]['class_average']:.1f}" for r in ids)
    paper = " / ".join(f"{PAPER_CLASS_AVERAGE[r]:.1f}" for r in ids)
    return (f"{' / '.join(ids)} against the paper's real videos (how realistic the profile "
            f"is): {ours} (paper {paper})")


def target_checks(summary: dict) -> list[str]:
    """The issue's targets, measured on this profile (only for rows that ran), after the
    calibration line."""
    line = calibration_check(summary)
    out = [line] if line else []
    for what, a, b, kind in TARGETS:
        if a not in summary or b not in summary:
            continue
        ra, rb = summary[a], summary[b]
        if kind == "ratio":
            value = f"{ra['class_average'] / max(rb['class_average'], 1e-9):.2f}x"
        elif kind == "gap":
            value = f"{100 * (ra['class_average'] - rb['class_average']):+.1f} points"
        else:
            value = f"{rb['seconds'] / max(ra['seconds'], 1e-9):.1f}x"
        out.append(f"{what}: {value}{_interval(ra, rb, kind)}")
    return out


def _interval(ra: dict, rb: dict, kind: str) -> str:
    """`` (90 % interval over videos LO to HI)`` for a ratio or gap, else ''."""
    if kind not in ("ratio", "gap") or not ra.get("video_counts") or not rb.get(
            "video_counts") or len(ra["video_counts"]) != len(rb["video_counts"]):
        return ""
    lo, hi = paired_interval(ra["video_counts"], rb["video_counts"], kind)
    span = f"{lo:.2f}x to {hi:.2f}x" if kind == "ratio" else (
        f"{100 * lo:+.1f} to {100 * hi:+.1f}")
    return f" (90 % interval over videos {span})"


def format_report(report: dict) -> str:
    """The whole report as markdown."""
    s = report["settings"]
    lines = ["# vid2cad-fg bench", "",
             f"Command: `{report.get('command', '')}`  ",
             f"Machine: {report.get('machine', '')}  ",
             (f"{s['videos_per_profile']} simulated videos per profile, {s['frames']} frames "
             f"each, seeds from {s['seed']}; accuracy in % (Scan2CAD 20 cm / 20 deg / 20 %), "
             "ODAM F1 at 3D IoU 0.25 / 0.5, total solve time over the videos."), *_rooms(s),
             ""]
    rows = next(iter(report["profiles"].values()), {})
    lines += [f"- **{rid}**: {r['label']}" for rid, r in rows.items()] + [""]
    for name, summary in report["profiles"].items():
        lines.append(format_profile(name, summary))
    return "\n".join(lines)


def _rooms(settings: dict) -> list[str]:
    """Report lines naming the real layouts and CAD index, if the videos used them."""
    layouts = settings.get("layouts") or []
    lines = []
    if layouts:
        names = ", ".join(f"`{_layout_name(Path(p))}`" for p in layouts)
        lines.append(f"Rooms: the Scan2CAD layouts {names}, in turn (video k uses layout "
                     f"k mod {len(layouts)}).  ")
    if settings.get("overrides"):
        lines.append(f"Configuration over the defaults: `{settings['overrides']}`.  ")
    if settings.get("variant") not in (None, "standard"):
        lines.append(f"Room variant: `{settings['variant']}` (breaks the scene priors' "
                     "assumptions; vid2cad_fg/kit/synth/room.py VARIANTS).  ")
    if settings.get("cad_index"):
        lines.append(f"CAD models: `{Path(settings['cad_index']).name}` "
                     f"({settings['cad_index']}).  ")
    return lines


def _layout_name(path: Path) -> str:
    """``scene0470_00`` for ``.../scene0470_00/full_annotations_entry.json``, else the name."""
    return path.parent.name if path.name == "full_annotations_entry.json" else path.name


def write_outputs(report: dict, out_dir: Path, plots: bool = True) -> list[Path]:
    """Write bench.json, bench.md and (with matplotlib) one curve PNG per profile."""
    from ..io import write_json_atomic
    from ..io.json_io import write_text_atomic

    out_dir = Path(out_dir)
    written = [write_json_atomic(out_dir / "bench.json", _no_nan(report)),
               write_text_atomic(out_dir / "bench.md", format_report(report))]
    if plots:
        from .plots import plot_accuracy_curves

        for name, summary in report["profiles"].items():
            curves = {rid: r["curves"] for rid, r in summary.items()
                      if rid in ("F", "a4", "b5", "paper-gd")}
            written.append(plot_accuracy_curves(curves, out_dir / f"curves_{name}.png",
                                                f"accuracy vs threshold, profile {name}"))
    return written


def _no_nan(value):
    """Copy of a JSON-like tree with NaN floats replaced by None and infinities by "inf" /
    "-inf" (strict JSON has neither)."""
    if isinstance(value, dict):
        return {k: _no_nan(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_no_nan(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, float) and math.isinf(value):
        return str(value)
    return value
