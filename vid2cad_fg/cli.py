"""``vid2cad-fg``: a thin command line over the library.

Known errors (:class:`~vid2cad_fg.core.errors.Vid2CadError`) become one line on stderr and exit
status 2; outputs are written atomically, so a failed run leaves no partial file.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from . import __version__
from .core.errors import Vid2CadError

if TYPE_CHECKING:
    from .core.types import DetectionSet

EXIT_USAGE = 2
MAX_FPS = 240
CONFIG_HELP = ("YAML file over configs/default.yaml, or the name of a packaged one "
               "(e.g. paper)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every sub-command."""
    parser = argparse.ArgumentParser(prog="vid2cad-fg", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"vid2cad-fg {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_solve(sub)
    _add_eval(sub)
    _add_synth(sub)
    _add_bench(sub)
    _add_detect(sub)
    _add_run(sub)
    _add_overlay(sub)
    _add_export(sub)
    _add_import(sub)
    _add_view(sub)
    _add_batch(sub)
    for p in sub.choices.values():
        _add_verbosity(p)
    return parser


def _add_verbosity(p: argparse.ArgumentParser, nested: bool = False) -> None:
    """``-v`` (more: each dropped group, info messages) and ``-q`` (no summary, no warnings),
    on ``p`` and on its own sub-commands (``import camera-frame ... -q``)."""
    group = p.add_mutually_exclusive_group()
    # a nested parser's defaults would overwrite its parent's flags (import -q camera-frame)
    default = argparse.SUPPRESS if nested else False
    group.add_argument("-v", "--verbose", action="store_true", default=default,
                       help="say more: every dropped group of detections, info messages")
    group.add_argument("-q", "--quiet", action="store_true", default=default,
                       help="no progress bar, summary or warnings (errors only)")
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _add_verbosity(child, nested=True)


class _Formatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"vid2cad-fg: {record.levelname.lower()}: {record.getMessage()}"


def _setup_logging(args: argparse.Namespace):
    """Library log records to stderr: warnings by default, info with -v, errors with -q.

    Returns a function that undoes it (for callers of :func:`main` inside a process)."""
    logger = logging.getLogger("vid2cad_fg")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    level = logger.level
    logger.addHandler(handler)
    quiet, verbose = getattr(args, "quiet", False), getattr(args, "verbose", False)
    logger.setLevel(logging.ERROR if quiet else logging.INFO if verbose else logging.WARNING)

    def undo() -> None:
        logger.removeHandler(handler)
        logger.setLevel(level)
    return undo


def _add_video_input(p) -> None:
    p.add_argument("input", type=Path, help="ScanNet scene folder, image folder or video file")
    p.add_argument("--model", type=Path, help="ONNX detector (default: models/"
                                              "default_detector.onnx)")
    p.add_argument("--poses", type=Path, help="TUM trajectory file or COLMAP text model "
                                              "(not needed for a ScanNet folder)")
    p.add_argument("--intrinsics", help="3x3/4x4 matrix file or 'fx,fy,cx,cy'")
    _add_frame_options(p)
    p.add_argument("--cads", type=Path, help="JSON list of cad_models entries (docs/formats.md; "
                                             "paths relative to it) for CAD retrieval; "
                                             "default: INPUT/cad_models.json if present")
    p.add_argument("--config", type=Path, help=CONFIG_HELP)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable)")


def _add_frame_options(p) -> None:
    p.add_argument("--frames", type=int, help="N frames spread uniformly (default 40)")
    p.add_argument("--every", type=int, help="take every k-th frame instead")
    p.add_argument("--strict-poses", dest="strict_poses", action="store_true",
                   help="a ScanNet frame with a non-finite pose is an error (default: skipped "
                        "with a warning)")
    p.add_argument("--match", choices=["auto", "time", "order"],
                   help="TUM poses by time, or in order (pose k for image k); auto (default): "
                        "by time when the frame times overlap the trajectory's")
    p.add_argument("--time-offset", dest="time_offset", type=float, metavar="SECONDS",
                   help="add this to the frame times before matching TUM times (e.g. the "
                        "first pose's Unix time)")


def _add_detect(sub) -> None:
    p = sub.add_parser("detect", help="run the ONNX detector on a posed video")
    _add_video_input(p)
    p.add_argument("-o", "--output", type=Path, default=Path("detections.json"),
                   help="detections.json to write (default: ./detections.json)")
    p.set_defaults(func=cmd_detect)


def _add_run(sub) -> None:
    p = sub.add_parser("run", help="detect, solve, and evaluate when ground truth is given")
    _add_video_input(p)
    p.add_argument("-o", "--output", type=Path, default=Path("vid2cad_out"),
                   help="output folder (default: ./vid2cad_out)")
    p.add_argument("--gt", type=Path, help="scene.json ground truth: also evaluate")
    p.add_argument("--overlay", action="store_true",
                   help="also draw the result over the frames: OUTDIR/overlay/*.png")
    _add_solver_flags(p)
    _add_cad_root(p)
    p.set_defaults(func=cmd_run)


def _add_drawn_video(p: argparse.ArgumentParser, detections_help: str) -> None:
    """The inputs of the commands that draw a solved video (overlay, view): the video, its
    alignments, poses and intrinsics, frame selection, configuration, meshes, detections."""
    p.add_argument("input", type=Path, help="ScanNet scene folder, image folder or video file")
    p.add_argument("alignments", type=Path, help="alignments.json (docs/formats.md)")
    p.add_argument("--poses", type=Path, help="TUM trajectory file or COLMAP text model")
    p.add_argument("--intrinsics", help="3x3/4x4 matrix file or 'fx,fy,cx,cy'")
    _add_frame_options(p)
    p.add_argument("--config", type=Path, help=CONFIG_HELP)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable)")
    p.add_argument("--cads", type=Path, help="cad_models.json of the CAD meshes (default: the "
                                             "detections' cad_models, else INPUT/cad_models.json)")
    p.add_argument("--detections", type=Path, help=detections_help)


def _add_overlay(sub) -> None:
    p = sub.add_parser("overlay", help="draw aligned CADs over the frames of a posed video")
    _add_drawn_video(p, "detections.json the objects were solved from (default: the one "
                        "beside the alignments, if any)")
    p.add_argument("-o", "--output", type=Path, default=Path("overlay"),
                   help="folder for NNNNNN.png, the frame index zero-padded to 6 digits "
                        "(default: ./overlay)")
    p.add_argument("--boxes", action="store_true", help="also draw the detections' boxes")
    p.add_argument("--gt", type=Path, help="scene.json: also draw the ground truth (white)")
    p.add_argument("--style", choices=["silhouette", "wireframe"], default="silhouette",
                   help="filled half-transparent silhouettes (default) or mesh edges")
    p.add_argument("--video", action="store_true", help="also write DIR/overlay.mp4")
    p.add_argument("--fps", type=float, default=5.0,
                   help=f"frame rate of the MP4 (above 0, at most {MAX_FPS}; default 5)")
    p.set_defaults(func=cmd_overlay)


def _add_view(sub) -> None:
    p = sub.add_parser("view", help="frames, cameras, detections and objects in the rerun "
                                    "viewer (pip install -e \".[viewer]\")")
    _add_drawn_video(p, "detections.json of the boxes (default: the one beside the "
                        "alignments)")
    p.add_argument("--save", type=Path, metavar="OUT.rrd",
                   help="write a rerun recording here instead of opening the viewer")
    p.add_argument("--gt", type=Path, help="scene.json: also show the ground truth (grey)")
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    """Log the video, its detections and the aligned objects to rerun (or an .rrd file)."""
    from .io.video_reader import open_video, video_options
    from .viz.overlay import video_frames
    from .viz.rerun_view import close, log_frames, log_objects, recording, require_rerun

    require_rerun()                        # before any work: the optional dependency
    cfg = _video_config(args)
    if args.save is not None:
        _check_writable(args.save, "--save")
    scene, dets, library, gt, _ = _viz_inputs(args, args.alignments, args.detections, args.gt)
    frames = open_video(args.input, poses=args.poses, intrinsics=args.intrinsics,
                        **video_options(cfg["input"]))
    rec = recording(args.save)
    log_objects(rec, scene.objects, library, gt)
    boxes = {f.index: f.detections for f in dets.frames} if dets else None
    n = log_frames(rec, video_frames(frames), boxes)
    close(rec)
    if args.save is not None and not args.quiet:
        print(f"wrote {n} frames and {len(scene.objects)} objects to {args.save}")
    return 0


def _viz_inputs(args: argparse.Namespace, al_path: Path, det_path: Path | None,
                gt_path: Path | None, say: bool = True):
    """(alignments scene, detections or None, mesh library, ground-truth objects); says where
    the meshes come from unless ``say`` is off (:func:`_say_library` later)."""
    from .io import load_detections, load_scene
    from .viz.meshes import resolve_library

    scene = load_scene(al_path)
    if det_path is None and (al_path.parent / "detections.json").is_file():
        det_path = al_path.parent / "detections.json"
    dets = load_detections(det_path, _viz_cad_roots(args)) if det_path is not None else None
    gt = load_gt(gt_path, getattr(args, "scene", None) or scene.scene).objects if gt_path else ()
    library, where = resolve_library(getattr(args, "cads", None),
                                     dets.cad_models if dets else None,
                                     getattr(args, "input", None))
    if say:
        _say_library(args, where)
    return scene, dets, library, gt, where


def _say_library(args: argparse.Namespace, where: str) -> None:
    if not getattr(args, "quiet", False):
        print(f"{args.command}: {where}", file=sys.stderr)


def _viz_cad_roots(args: argparse.Namespace) -> list[Path]:
    """Folders a drawn video's CAD files may lie under: the folders the command names (the
    input video, the --cads file's folder, --cad-root), as ``run`` takes them."""
    named = [getattr(args, "input", None), getattr(args, "cads", None)]
    roots = [p if p.is_dir() else p.parent for p in named if isinstance(p, Path)]
    return roots + list(getattr(args, "cad_roots", []))


def cmd_overlay(args: argparse.Namespace) -> int:
    """Draw the aligned CADs over the selected frames; PNGs (and an MP4 with --video)."""
    if not 0 < args.fps <= MAX_FPS:                    # NaN fails too
        raise _usage(f"--fps must be above 0 and at most {MAX_FPS}, got {args.fps:g}")
    _check_writable(args.output, "-o", folder=True)
    paths = _overlay(args, _video_config(args), args.alignments, args.detections,
                     args.output, args.boxes, args.gt)
    if not args.quiet:
        print(f"wrote {len(paths)} images to {args.output}"
              + (f" and {args.output / 'overlay.mp4'}" if args.video else ""))
    return 0


def _overlay(args: argparse.Namespace, cfg: dict, al_path: Path, det_path: Path | None,
             out_dir: Path, boxes: bool, gt_path: Path | None) -> list[Path]:
    from .io.video_reader import open_video, video_options
    from .viz.overlay import Style, video_frames, write_overlays, write_video

    scene, dets, library, gt, _ = _viz_inputs(args, al_path, det_path, gt_path)
    frames = open_video(args.input, poses=args.poses, intrinsics=args.intrinsics,
                        **video_options(cfg["input"]))
    by_frame = {f.index: f.detections for f in dets.frames} if dets and boxes else None
    style = Style(getattr(args, "style", "silhouette"))
    paths = write_overlays(video_frames(frames), scene.objects, library, out_dir, style,
                           by_frame, gt)
    if getattr(args, "video", False):
        write_video(paths, out_dir / "overlay.mp4", args.fps)
    return paths


def _video_config(args: argparse.Namespace, base: dict | None = None) -> dict:
    from .core.config import load_config

    overrides = list(args.overrides) + _flag_overrides(args)
    for key, value in (("frames", args.frames), ("every", args.every)):
        if value is not None:
            if not 0 <= value <= 100_000:
                raise _usage(f"--{key} must be in 0-100000, got {value}")
            overrides.append(f"input.{key}={value}")
    if args.strict_poses:
        overrides.append("input.strict_poses=true")
    if args.match:
        overrides.append(f"input.match={args.match}")
    if args.time_offset is not None:
        overrides.append(f"input.time_offset={args.time_offset!r}")
    return load_config(args.config, overrides, base=base)


def _flag_overrides(args: argparse.Namespace) -> list[str]:
    """``--association``, ``--method``, ``--covariance``, ``--refine-cameras`` as config
    overrides (they win over --config and --set)."""
    out = []
    if getattr(args, "association", None):
        out.append(f"association.mode={args.association}")
    if getattr(args, "method", None):
        out.append(f"solver.method={args.method}")
    if getattr(args, "covariance", False):
        out.append("solver.covariance=true")
    if getattr(args, "refine_cameras", False):
        out.append("cameras.refine=true")
    return out


def _add_solver_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--association", choices=["auto", "given"],
                   help="auto (default): track detections and merge fragments in 3D; "
                        "given: group detections by their track_id")
    p.add_argument("--method", choices=["fg", "paper-gd", "single-frame", "single-frame-avg"],
                   help="fg (default): the factor graph; the others are the paper's "
                        "baselines, for comparison")
    p.add_argument("--covariance", action="store_true",
                   help="add the marginal covariance of (R, t, s) to every object")
    p.add_argument("--refine-cameras", action="store_true",
                   help="solve the frames' camera poses with the objects (priors at the "
                        "given poses, odometry between frames: config section cameras, "
                        "docs/refine.md); alignments.json gets the refined 'cameras'")


def _detect(args: argparse.Namespace, cfg: dict, output: Path) -> tuple[DetectionSet, dict]:
    """Detect, write ``output``; the validated detections and the document written."""
    from .detect.video_detector import video_detections

    cads = _cads_file(args)                # its models lie under its folder, named by the user
    return video_detections(args.input, cfg, output,
                            [*([cads.parent] if cads else []), *args.cad_roots],
                            model=args.model, poses=args.poses, intrinsics=args.intrinsics,
                            cad_models=_cad_models(args, output.parent),
                            progress=not args.quiet and sys.stderr.isatty())


def _cad_models(args: argparse.Namespace, out_dir: Path) -> list[dict] | None:
    """``cad_models`` entries from --cads (or INPUT/cad_models.json), paths made right from
    ``out_dir``; None when there is no such file (the model's own table is used)."""
    from .io.detections import relocated_cad_list

    path = _cads_file(args)
    if path is None:
        return None
    out = relocated_cad_list(path, out_dir)
    if not getattr(args, "quiet", False):           # said once the library has been read
        print(f"CAD library: {path} ({len(out)} models)", file=sys.stderr)
    return out


def _cads_file(args: argparse.Namespace) -> Path | None:
    """--cads, else INPUT/cad_models.json when it exists, else None."""
    if args.cads is None and args.input.is_dir() and (args.input / "cad_models.json").is_file():
        return args.input / "cad_models.json"
    return args.cads


def cmd_detect(args: argparse.Namespace) -> int:
    """Detect objects in every selected frame; write detections.json."""
    from .detect.video_detector import detect_video, relocate_images
    from .diagnose import detection_summary
    from .io import write_json_atomic
    from .io.json_io import to_jsonable_tree

    cfg = _video_config(args)
    _check_writable(args.output, "-o")
    doc = detect_video(args.input, cfg, model=args.model, poses=args.poses,
                       intrinsics=args.intrinsics, cad_models=_cad_models(args, args.output.parent),
                       progress=not args.quiet and sys.stderr.isatty())
    relocate_images(doc, args.input, args.output.parent)
    path = write_json_atomic(args.output, doc)
    if not args.quiet:
        doc = to_jsonable_tree(doc)
        if not any(m.get("path") for m in doc.get("cad_models", [])):
            print("vid2cad-fg: warning: CAD library: the detector's built-in code table (ids "
                  "only, no meshes: objects will be solved as boxes; --cads cad_models.json "
                  "gives meshes)", file=sys.stderr)
        for line in detection_summary(doc):
            print(f"  {line}")
        print(f"wrote {path}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """detect -> solve -> (eval): OUTDIR/detections.json, alignments.json, [eval.json]."""
    from .eval import evaluate
    from .io import load_scene, write_json_atomic
    from .pipeline import solve

    cfg = _video_config(args)
    _check_writable(args.output, "-o", folder=True)
    gt = load_gt(args.gt) if args.gt else None          # fail early on a bad ground truth
    det_path = args.output / "detections.json"
    detections, doc = _detect(args, cfg, det_path)         # written, not read back
    if args.verbose:
        from .diagnose import detection_summary

        for line in detection_summary(doc):
            print(f"  {line}")
    if detections.solver_config:           # the detector's recommendation, under the user's
        cfg = _video_config(args, base=_recommended(detections, args.quiet))
    result = solve(detections, cfg, progress=not args.quiet and sys.stderr.isatty())
    al_path = result.save(args.output / "alignments.json")
    if not args.quiet:
        _print_summary(result.objects, al_path, result.seconds)
        _print_diagnostics(result, args.verbose)
    if gt is not None:
        pred = load_scene(al_path)
        ev = evaluate(gt, pred)
        if not args.quiet:
            print(ev.format_table())
            _print_eval_misses(ev, pred)
        write_json_atomic(args.output / "eval.json", ev.to_json())
    if args.overlay:
        paths = _overlay(args, cfg, al_path, det_path, args.output / "overlay", False, args.gt)
        if not args.quiet:
            print(f"wrote {len(paths)} overlay images to {args.output / 'overlay'}")
    return 0


def _add_batch(sub) -> None:
    p = sub.add_parser("batch", help="solve many videos: resumable, on local processes or Ray")
    p.add_argument("input", type=Path, help="folder of videos (sub-folders with a "
                   "detections.json, or scene folders that 'run' accepts) or a text file "
                   "listing them, one path a line")
    p.add_argument("-o", "--output", type=Path, default=Path("vid2cad_batch"),
                   help="output folder: <name>/alignments.json per video, failures.json "
                        "(default: ./vid2cad_batch)")
    p.add_argument("--workers", type=int, help="processes (local) or CPUs of the local Ray "
                                               "(default: one per core)")
    p.add_argument("--engine", choices=["local", "ray"], default="local",
                   help="local (default): processes on this machine; ray: one Ray task per "
                        "video (pip install 'vid2cad-fg[ray]')")
    p.add_argument("--address", help="Ray cluster to use with --engine ray (auto, HOST:PORT "
                                     "or ray://HOST:10001; default: start a local Ray)")
    p.add_argument("--force", action="store_true", help="redo every video, even up-to-date ones")
    p.add_argument("--gt-dir", type=Path, help="ground truth, <name>.json or <name>/scene.json "
                                               "per video: evaluate the batch into eval.json")
    p.add_argument("--model", type=Path, help="ONNX detector for scene folders")
    p.add_argument("--config", type=Path, help=CONFIG_HELP)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable)")
    p.set_defaults(func=cmd_batch)


def cmd_batch(args: argparse.Namespace) -> int:
    """Every video of INPUT into OUT/<name>/; exit 0 all good, 1 some failed, 2 bad arguments."""
    from .batch import BatchSettings, discover, run_batch
    from .core.config import config_path

    workers = (os.cpu_count() or 1) if args.workers is None else args.workers
    if not 1 <= workers <= 1024:
        raise _usage(f"--workers must be in 1-1024, got {workers}")
    if args.address and args.engine != "ray":
        raise _usage("--address goes with --engine ray")
    if args.gt_dir is not None and not args.gt_dir.is_dir():
        raise _usage(f"--gt-dir {args.gt_dir}: no such folder")
    config = config_path(args.config).resolve() if args.config else None  # a file or 'paper'
    _check_writable(args.output, "-o", folder=True)
    plan = discover(args.input)
    if plan.ignored and not args.quiet:
        print(f"vid2cad-fg: warning: skipped {len(plan.ignored)} sub-folders without a video: "
              f"{', '.join(plan.ignored)}", file=sys.stderr)
    settings = BatchSettings(out_dir=args.output.resolve(), overrides=tuple(args.overrides),
                             config=config,
                             model=args.model.resolve() if args.model else None)
    report = run_batch(plan, settings, args.engine, workers, args.address, args.force,
                       progress=not args.quiet and sys.stderr.isatty())
    if not args.quiet:
        _print_batch(report, args.output)
    if args.gt_dir is not None:
        _eval_batch(plan, args)
    return report.exit_status


def _print_batch(report, out: Path) -> None:
    for failure in report.failures:
        print(f"failed: {failure['name']}: {failure['error']}", file=sys.stderr)
    print(f"{len(report.solved)} solved, {len(report.skipped)} up to date, "
          f"{len(report.failures)} failed; outputs in {out}/ ({report.seconds:.1f} s)")


def _eval_batch(plan, args: argparse.Namespace) -> None:
    from .batch.evaluate import evaluate_batch
    from .io import write_json_atomic

    names = sorted([j.name for j in plan.jobs] + [n for n, _ in plan.missing])
    result, doc = evaluate_batch(names, args.output, args.gt_dir, load_gt)
    path = write_json_atomic(args.output / "eval.json", doc)
    if not args.quiet:
        print(result.format_table())
        print(f"wrote {path} ({len(doc['scenes'])} scenes; {len(doc['no_gt'])} without "
              "ground truth)")


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve every object of a detections.json")
    p.add_argument("detections", type=Path, help="detections.json (docs/formats.md)")
    p.add_argument("-o", "--output", type=Path, default=Path("alignments.json"),
                   help="alignments.json to write (default: ./alignments.json)")
    _add_solver_flags(p)
    p.add_argument("--online", action="store_true",
                   help="replay the frames one by one through the online mapper (iSAM2; "
                        "docs/online.md), write its finished result and the per-frame latency")
    p.add_argument("--config", type=Path, help=CONFIG_HELP)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. solver.centre_term=paper (repeatable)")
    _add_cad_root(p)
    p.set_defaults(func=cmd_solve)


def _add_cad_root(p) -> None:
    p.add_argument("--cad-root", dest="cad_roots", action="append", default=[], type=Path,
                   metavar="DIR", help="a folder CAD files named by the detections may lie "
                   "under, besides the detections file's own folder (repeatable)")


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="Scan2CAD accuracy of alignments against ground truth")
    p.add_argument("--gt", type=Path, help="scene.json, a Scan2CAD annotation entry, or a "
                                           "list of entries (full_annotations.json)")
    p.add_argument("--pred", type=Path, help="alignments.json")
    p.add_argument("--gt-dir", type=Path, help="folder of <scene>.json ground truth files "
                                               "(scene.json or Scan2CAD entries)")
    p.add_argument("--pred-dir", type=Path, help="folder of <scene>.json predictions (with "
                                                 "--gt-dir, or with --gt holding a list)")
    p.add_argument("--protocol", choices=["vid2cad-fg", "scan2cad", "vid2cad"],
                   default="vid2cad-fg",
                   help="vid2cad-fg (default): this project's rules; scan2cad: the official "
                        "Scan2CAD benchmark script's; vid2cad: ROCA's Vid2CAD evaluator's "
                        "(docs/evaluation.md)")
    p.add_argument("--scene", help="scene (id_scan) to pick from a list of entries "
                                   "(default: the prediction's 'scene')")
    p.add_argument("--scenes", type=Path,
                   help="with --gt LIST --pred-dir: text file of scene ids that count even "
                        "without a prediction (e.g. ROCA's scannetv2_val.txt)")
    p.add_argument("--cad-appearances", type=Path,
                   help="scannet_cad_appearances.json (protocol scan2cad; default: counted "
                        "from the ground truth)")
    p.add_argument("--json", type=Path, help="also write the result as JSON here")
    p.set_defaults(func=cmd_eval)


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="alignments.json -> a GLB scene, Scan2CAD benchmark / "
                                      "ROCA files")
    p.add_argument("alignments", type=Path, nargs="+", help="alignments.json (one per scene)")
    p.add_argument("--glb", type=Path,
                   help="binary glTF scene to write: one node per object (one alignments.json)")
    p.add_argument("--cads", type=Path, help="--glb: cad_models.json of the CAD meshes "
                                             "(default: the detections' cad_models)")
    p.add_argument("--detections", type=Path,
                   help="--glb: detections.json: its CAD meshes and a camera frustum per frame "
                        "(default: the one beside the alignments, if any, without frustums)")
    p.add_argument("--scan2cad-csv", type=Path, metavar="OUT",
                   help="benchmark submission: OUT.csv for one scene, else a folder of "
                        "<scene>.csv (centre convention of EvaluateBenchmark.py)")
    p.add_argument("--roca-csv", type=Path, metavar="OUT.csv",
                   help="ROCA's raw_results.csv, as its eval_csv reads it")
    p.add_argument("--roca-json", type=Path, metavar="OUT.json",
                   help="ROCA-style per-scene JSON {scene: [{id_cad, catid_cad, t, q, s, "
                        "score}]}")
    p.add_argument("--gt", type=Path, help="scene.json, Scan2CAD entry or list of entries: "
                                           "drawn in grey by --glb; the CADs' bounding-box "
                                           "centres for --scan2cad-csv")
    p.add_argument("--scene", help="scene name of a single alignments.json without 'scene'")
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Write the requested scene and evaluator files; say what was left out.

    Every input is read and checked before the first file is written."""
    tables = args.scan2cad_csv or args.roca_csv or args.roca_json
    if not (args.glb or tables):
        raise _usage("export: give at least one of --glb, --scan2cad-csv, --roca-csv, "
                     "--roca-json")
    if args.scene and len(args.alignments) > 1:
        raise _usage("--scene names a single alignments.json")
    if args.glb and len(args.alignments) > 1:
        raise _usage("--glb takes one alignments.json")
    for option in ("glb", "scan2cad_csv", "roca_csv", "roca_json"):
        if getattr(args, option) is not None:
            _check_writable(getattr(args, option), "--" + option.replace("_", "-"),
                            folder=option == "scan2cad_csv"
                            and args.scan2cad_csv.suffix != ".csv")
    glb = _glb_inputs(args) if args.glb else None
    plan = _table_inputs(args) if tables else None
    if glb is not None:                       # every input read: say where meshes came from
        _say_library(args, glb[-1])
        _write_glb(args, *glb[:-1])
    if plan is not None:
        _write_tables(args, plan)
    return 0


def _glb_inputs(args: argparse.Namespace) -> tuple:
    """(alignments scene, mesh library, ground-truth objects, cameras, where the meshes come
    from) of ``--glb``."""
    scene, dets, library, gt, where = _viz_inputs(args, args.alignments[0], args.detections,
                                                  args.gt, say=False)
    cameras = [f.camera for f in dets.frames] if dets and args.detections else []
    return scene, library, gt, cameras, where


def _write_glb(args: argparse.Namespace, scene, library, gt, cameras) -> None:
    """alignments.json -> a GLB scene (one node per object, optional frustums and GT)."""
    from .viz.glb import export_glb

    path = export_glb(args.glb, scene.objects, library, gt=gt, cameras=cameras)
    if not args.quiet:
        print(f"wrote {len(scene.objects)} objects"
              + (f", {len(gt)} ground-truth objects" if gt else "")
              + (f", {len(cameras)} cameras" if cameras else "") + f" to {path}")


def _table_inputs(args: argparse.Namespace) -> dict:
    """The scenes, CAD centres, warnings and submission paths of the table outputs."""
    from .io.gt_files import load_export_inputs

    scenes, centres, warnings = load_export_inputs(args.alignments, args.gt, args.scene)
    csv_paths = _scan2cad_paths(args.scan2cad_csv, scenes, warnings) if args.scan2cad_csv else {}
    return {"scenes": scenes, "centres": centres, "warnings": warnings, "csv": csv_paths}


def _scan2cad_paths(out: Path, scenes: dict, warnings: list[str]) -> dict[str, Path]:
    """``{scene: csv path}``: OUT.csv for one scene, else OUT/<scene>.csv."""
    if out.suffix != ".csv":
        return {name: out / f"{name}.csv" for name in scenes}
    if len(scenes) != 1:
        raise _usage("--scan2cad-csv OUT.csv takes one scene; give a folder for several")
    (name,) = scenes
    if out.stem != name:
        warnings.append(f"the benchmark script reads the scan id from the file name; "
                        f"{out.name} is not {name}.csv")
    return {name: out}


def _write_tables(args: argparse.Namespace, plan: dict) -> None:
    """--scan2cad-csv / --roca-csv / --roca-json."""
    from .io.export import write_roca_csv, write_roca_json, write_scan2cad_csv

    scenes, warnings = plan["scenes"], list(plan["warnings"])
    reports = [write_scan2cad_csv(path, scenes[n], plan["centres"])
               for n, path in plan["csv"].items()]
    missing = sum(r.no_centre for r in reports)
    if missing:
        warnings.append(f"{missing} object(s) have no CAD centre (no 'center' or 'box_centre' "
                        f"key, not in --gt): written at the CAD origin, which the benchmark "
                        f"script does not compare")
    if args.roca_csv:
        reports.append(write_roca_csv(args.roca_csv, scenes))
    if args.roca_json:
        reports.append(write_roca_json(args.roca_json, scenes))
    if args.quiet:
        return
    for warning in warnings + [w for r in reports for w in r.left_out[:10]]:
        print(f"vid2cad-fg: warning: {warning}", file=sys.stderr)
    for rep in reports:
        print(f"wrote {rep.written} objects to {', '.join(str(p) for p in rep.paths)}")


def _check_writable(path: Path, option: str, folder: bool = False) -> None:
    """Fail now, not after the work, when ``path`` (a file, or a ``folder``) cannot be written.

    Creates nothing that stays: a probe file in the nearest existing folder above ``path`` is
    removed at once.

    Raises:
        OutputError: ``path`` is of the wrong kind or its folder cannot be written.
    """
    import tempfile

    from .core.errors import OutputError

    if path.exists() and path.is_dir() != folder:
        raise OutputError(f"{option} {path}: exists and is "
                          f"{'not a folder' if folder else 'a folder'}")
    above = path if folder else path.parent
    while not above.exists() and above != above.parent:
        above = above.parent
    try:
        fd, probe = tempfile.mkstemp(dir=above, prefix=".vid2cad-fg-probe-")
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot write in {above}: "
                          f"{exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(probe)


def _add_import(sub) -> None:
    p = sub.add_parser("import", help="other networks' outputs -> detections.json")
    kinds = p.add_subparsers(dest="kind", required=True)
    c = kinds.add_parser("camera-frame", help="per-image camera-frame CAD predictions (ROCA, "
                                              "SPARC; docs/own_network.md)")
    c.add_argument("predictions", type=Path, help="JSON or CSV (docs/own_network.md)")
    c.add_argument("--poses", type=Path, help="folder of <image>.txt camera-to-world 4x4 "
                                              "(ScanNet pose/), TUM trajectory or COLMAP model "
                                              "(default: the file's camera_to_world)")
    c.add_argument("--intrinsics", help="3x3/4x4 matrix file or 'fx,fy,cx,cy' (default: the "
                                        "file's K)")
    c.add_argument("--size", help="image size 'WIDTH,HEIGHT' (default: the file's)")
    c.add_argument("--scene", help="scene name to write")
    c.add_argument("-o", "--output", type=Path, default=Path("detections.json"),
                   help="detections.json to write (default: ./detections.json)")
    c.set_defaults(func=cmd_import)


def cmd_import(args: argparse.Namespace) -> int:
    """Camera-frame predictions + cameras -> a validated detections.json."""
    from .io import parse_detections, write_json_atomic
    from .io.camera_frame import attach_cameras, load_camera_frame, to_detections

    size = None
    if args.size:
        try:
            size = tuple(int(v) for v in args.size.split(","))
        except ValueError:
            size = ()
        if len(size) != 2 or min(size) < 1:
            raise _usage(f"--size must be 'WIDTH,HEIGHT' in pixels, got {args.size!r}")
    _check_writable(args.output, "-o")
    preds = load_camera_frame(args.predictions)
    attach_cameras(preds, args.poses, args.intrinsics, size)
    doc = to_detections(preds, args.scene)
    parse_detections(doc, file=str(args.predictions))
    write_json_atomic(args.output, doc)
    if not args.quiet:
        n = sum(len(f["detections"]) for f in doc["frames"])
        print(f"wrote {n} detections in {len(doc['frames'])} frames to {args.output}")
    return 0


def _add_synth(sub) -> None:
    from .kit.synth import cli as synth_cli

    p = sub.add_parser("synth", help="write a simulated video: detections.json + scene.json")
    synth_cli.add_arguments(p)
    p.set_defaults(func=synth_cli.run)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="the paper's Table 2 on seeded simulated videos")
    p.add_argument("--profiles", default="low,medium,high,mask2cad",
                   help="comma-separated noise profiles (default: low,medium,high,mask2cad; "
                        "mask2cad is calibrated to the paper's real per-frame numbers)")
    p.add_argument("--videos", type=int, default=8, help="videos per profile (1-1000)")
    p.add_argument("--frames", type=int, default=40, help="frames per video (the paper's 40)")
    p.add_argument("--objects", type=int, default=8, help="objects per video (default 8)")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--rows", help="comma-separated subset of rows, e.g. F,b5,paper-gd")
    p.add_argument("--layouts",
                   help="comma-separated Scan2CAD annotation entries: real rooms, used in turn "
                        "instead of procedural ones (--objects is then unused)")
    p.add_argument("--cad-index", dest="cad_index", type=Path,
                   help="vid2cad-cad-index JSON: real CAD models (for a layout's model ids)")
    p.add_argument("--variant",
                   help="procedural room variant: standard (default), free-yaw, stacked, "
                        "unaligned (the last three break the scene priors' assumptions; not "
                        "with --layouts)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="configuration override for every row, under the row's own settings "
                        "(repeatable; e.g. --set manhattan.max_cost_increase=0.1)")
    p.add_argument("--out", type=Path, default=Path("benchmarks"),
                   help="folder for bench.json, bench.md and the curve plots")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark, write its report, print the tables."""
    import platform
    import time

    from .kit.bench import ROWS, format_report, run_bench, write_outputs
    from .kit.synth.simulate import PROFILES
    from .kit.synth.variants import VARIANTS

    profiles = [p for p in args.profiles.split(",") if p]
    unknown = [p for p in profiles if p not in PROFILES]
    if unknown or not profiles:
        raise _usage(f"--profiles: unknown {unknown}; choose from {', '.join(PROFILES)}")
    rows = _bench_rows(args.rows, ROWS)
    if not (1 <= args.videos <= 1000 and 1 <= args.frames <= 5000):
        raise _usage("--videos must be in 1-1000 and --frames in 1-5000")
    layouts = tuple(_bench_file(Path(p), "--layouts")
                    for p in (args.layouts or "").split(",") if p)
    cad_index = _bench_file(args.cad_index, "--cad-index") if args.cad_index else None
    plots = not args.no_plots and _have_matplotlib(args.quiet)
    if args.variant is not None and layouts:
        raise _usage("--variant shapes procedural rooms; --layouts uses real ones instead")
    variant = args.variant or "standard"
    if variant not in VARIANTS:
        raise _usage(f"--variant: unknown {variant!r}; choose from {', '.join(VARIANTS)}")
    overrides = _bench_overrides(args.overrides)
    _check_writable(args.out, "--out", folder=True)
    if not args.verbose:        # the simulator's false positives carry no track_id by design:
        logging.getLogger("vid2cad_fg.associate.grouping").setLevel(logging.ERROR)  # -v says so
    start = time.perf_counter()
    report = run_bench(profiles, args.videos, args.seed, args.frames, args.objects, rows,
                       progress=not args.quiet and sys.stderr.isatty(), cad_index=cad_index,
                       layouts=layouts, variant=variant, overrides=overrides)
    report["command"] = "vid2cad-fg " + " ".join(args.argv)
    report["machine"] = (f"{platform.platform()}, {os.cpu_count()} cores, Python "
                         f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}, "
                         f"{time.perf_counter() - start:.0f} s wall")
    paths = write_outputs(report, args.out, plots=plots)
    if not args.quiet:
        print(format_report(report))
        print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def _have_matplotlib(quiet: bool) -> bool:
    """Whether matplotlib imports; if not, say before the bench starts that plots are off."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is not None:
        return True
    if not quiet:
        print("vid2cad-fg: warning: matplotlib is not installed: no curve plots (pip install "
              "-e \".[plot]\"; --no-plots silences this)", file=sys.stderr)
    return False


def _bench_overrides(items: list[str]) -> dict:
    """The ``--set`` items of bench as one partial configuration, checked against the keys of
    configs/default.yaml."""
    from .core.config import check_overrides, parse_override

    out: dict = {}
    for item in items:
        node, new = out, parse_override(item)
        while isinstance(new, dict) and len(new) == 1:
            (key, value), = new.items()
            if not isinstance(value, dict):
                node[key] = value
                break
            node, new = node.setdefault(key, {}), value
    check_overrides(out)
    return out


def _bench_file(path: Path, option: str) -> Path:
    if not path.is_file():
        raise _usage(f"{option}: {path}: no such file")
    return path.resolve()


def _bench_rows(spec: str | None, rows: tuple) -> tuple:
    if not spec:
        return rows
    wanted = [r for r in spec.split(",") if r]
    known = {r.id: r for r in rows}
    bad = [r for r in wanted if r not in known]
    if bad or not wanted:
        raise _usage(f"--rows: unknown {bad}; choose from {', '.join(known)}")
    return tuple(known[r] for r in wanted)


def _recommended(detections, quiet: bool) -> dict:
    """The detections' ``solver_config`` (held to the allow-list of recommendable keys where
    the detections were read), announced unless ``quiet``."""
    if not quiet:
        print(f"applying the detector's solver_config {json.dumps(detections.solver_config)} "
              f"(--config / --set override it)", file=sys.stderr)
    return detections.solver_config


def cmd_solve(args: argparse.Namespace) -> int:
    """Load, solve, write alignments.json atomically, print a summary."""
    from .core.config import load_config
    from .io import load_detections

    overrides = list(args.overrides) + _flag_overrides(args)   # flags win over --config/--set
    cfg = load_config(args.config, overrides)
    _check_writable(args.output, "-o")
    detections = load_detections(args.detections, args.cad_roots)
    if detections.solver_config:           # the detector's recommendation, under the user's
        cfg = load_config(args.config, overrides,
                          base=_recommended(detections, args.quiet))
    if args.online:
        result = _solve_online(args, cfg)
    else:
        from .pipeline import solve  # gtsam is imported only once the input is known good

        result = solve(detections, cfg, progress=not args.quiet and sys.stderr.isatty())
    result.save(args.output)
    if not args.quiet:
        _print_summary(result.objects, args.output, result.seconds)
        if result.cameras is not None:
            print(f"refined {len(result.cameras)} camera poses ('cameras' in {args.output})")
        _print_diagnostics(result, args.verbose)
    return 0


def _solve_online(args: argparse.Namespace, cfg: dict):
    """Replay the detections through the online mapper; its finish() as a SolveResult. Says
    the per-frame latency (median, p95) unless quiet."""
    from .io import read_json
    from .online.replay import replay

    doc = read_json(args.detections)
    mapper, final = replay(doc, cfg, args.detections.parent, args.cad_roots,
                           str(args.detections))
    if not args.quiet:
        st = mapper.stats()
        print(f"online: {st['frames']} frames, per-frame latency median "
              f"{1e3 * st['latency_median_s']:.2f} ms, p95 {1e3 * st['latency_p95_s']:.2f} ms "
              f"(max {1e3 * st['latency_max_s']:.2f} ms)")
    return final


def _print_diagnostics(result, verbose: bool) -> None:
    """A line per class; every dropped group with -v, or when nothing was solved."""
    from .diagnose import class_summary, describe_degenerate, describe_drop

    for line in class_summary(result.objects, result.dropped):
        print(f"  {line}")
    degenerate = [d for d in map(describe_degenerate, result.objects) if d]
    if verbose and degenerate:
        print("degenerate (solved from what is observable):")
        for line in degenerate:
            print(f"  {line}")
    if not result.dropped:
        return
    if verbose or not result.objects:
        print("no object was solved:" if not result.objects else "dropped:")
        for record in result.dropped:
            print(f"  {describe_drop(record, result.config)}")
    else:
        print(f"{len(result.dropped)} groups of detections dropped (-v lists them; "
              "alignments.json 'dropped' keeps them)")


def _print_summary(objects: list[dict], output: Path, seconds: float) -> None:
    print(f"{'id':>3} {'class':<12} {'frames':>6} {'iters':>5} {'cost':>10}  status")
    for o in objects:
        print(f"{o['id']:>3} {o['class']:<12} {o['n_frames']:>6} {o['iterations']:>5} "
              f"{_cost(o['cost']):>10}  {o['status']}")
    print(f"wrote {len(objects)} objects to {output} ({seconds:.3f} s)")


def _cost(cost: float | None) -> str:
    return "-" if cost is None else f"{cost:.3f}"


def cmd_eval(args: argparse.Namespace) -> int:
    """Scan2CAD accuracy of one scene or of many, under one of the three protocols."""
    from .eval.protocols import evaluate_protocol
    from .io import write_json_atomic
    from .io.gt_files import load_cad_appearances, pair_dirs, pair_files, pair_list

    if args.scenes and not (args.gt and args.pred_dir and not args.gt_dir):
        raise _usage("--scenes goes with --gt LIST --pred-dir")
    if args.scene and args.pred_dir:
        raise _usage("--scene picks one entry for --pred; with --pred-dir each file's name does")
    for option, folder in (("--gt-dir", args.gt_dir), ("--pred-dir", args.pred_dir)):
        if folder is not None and not folder.is_dir():
            raise _usage(f"{option} {folder}: no such folder")
    if args.json is not None:
        _check_writable(args.json, "--json")
    if args.pred_dir and args.gt and not args.gt_dir:
        found = pair_list(args.gt, args.pred_dir, args.scenes)
    elif args.gt_dir or args.pred_dir:
        if not (args.gt_dir and args.pred_dir):
            raise _usage("--gt-dir and --pred-dir go together (or --gt LIST --pred-dir)")
        found = pair_dirs(args.gt_dir, args.pred_dir)
    elif args.gt and args.pred:
        found = pair_files(args.gt, args.pred, args.scene)
    else:
        raise _usage("give --gt and --pred, --gt-dir and --pred-dir, or --gt LIST and "
                     "--pred-dir")
    apps = load_cad_appearances(args.cad_appearances) if args.cad_appearances else None
    if apps is not None and args.protocol != "scan2cad":
        found.warnings.append("--cad-appearances is used by --protocol scan2cad only")
    result = evaluate_protocol(found.pairs, args.protocol, apps)
    if not args.quiet:
        for warning in found.warnings:
            print(f"vid2cad-fg: warning: {warning}", file=sys.stderr)
        print(result.format_table(args.protocol))
        _print_eval_misses(result, found.pairs[0][2] if len(found.pairs) == 1 else None)
        for note in result.notes:
            print(f"note: {note}", file=sys.stderr)
    if args.json:
        write_json_atomic(args.json, result.to_json())
    return 0


def _print_eval_misses(result, pred) -> None:
    """The missed ground-truth objects (with the nearest same-class prediction's errors) and,
    for one scene, the predictions that matched nothing."""
    missed = [o for o in result.objects if o.pred_index is None]
    for o in missed:
        where = f"{o.scene} " if o.scene and pred is None else ""
        near = ("no prediction of its class" if o.t_err is None else
                f"nearest prediction off by t {o.t_err:.2f} m, r {o.r_err:.1f} deg, "
                f"s {100 * o.s_err:.0f} % (limits {result.thresholds['t']:.2f} m, "
                f"{result.thresholds['r_deg']:.0f} deg, {100 * result.thresholds['s']:.0f} %)")
        print(f"missed: {where}ground truth {o.gt_index} ({o.cls}): {near}")
    if pred is not None:
        used = {o.pred_index for o in result.objects}
        for j, p in enumerate(pred.objects):
            if j not in used:
                print(f"unmatched prediction {p.id if p.id is not None else j} ({p.cls})")


def load_gt(path: Path, scene: str | None = None):
    """A scene.json, a Scan2CAD entry, a one-entry list, or the ``scene`` entry of a list
    (:func:`io.gt_files.load_gt`)."""
    from .io.gt_files import load_gt as _load

    return _load(path, scene)


def _usage(message: str) -> Vid2CadError:
    return Vid2CadError(message)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    undo_logging = _setup_logging(args)
    try:
        return args.func(args)
    except Vid2CadError as exc:
        print(f"vid2cad-fg: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("vid2cad-fg: interrupted", file=sys.stderr)
        return 130
    finally:
        undo_logging()


if __name__ == "__main__":
    sys.exit(main())
