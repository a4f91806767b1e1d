"""``vid2cad-fg``: a thin command line over the library.

Known errors (:class:`~vid2cad_fg.errors.Vid2CadError`) become one line on stderr and exit
status 2; outputs are written atomically, so a failed run leaves no partial file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from . import __version__
from .errors import Vid2CadError

EXIT_USAGE = 2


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
    _add_export(sub)
    _add_import(sub)
    return parser


def _add_video_input(p) -> None:
    p.add_argument("input", type=Path, help="ScanNet scene folder, image folder or video file")
    p.add_argument("--model", type=Path, help="ONNX detector (default: models/"
                                              "default_detector.onnx)")
    p.add_argument("--poses", type=Path, help="TUM trajectory file or COLMAP text model "
                                              "(not needed for a ScanNet folder)")
    p.add_argument("--intrinsics", help="3x3/4x4 matrix file or 'fx,fy,cx,cy'")
    p.add_argument("--frames", type=int, help="N frames spread uniformly (default 40)")
    p.add_argument("--every", type=int, help="take every k-th frame instead")
    p.add_argument("--cads", type=Path, help="JSON list of cad_models entries (FORMATS.md; "
                                             "paths relative to it) for CAD retrieval; "
                                             "default: INPUT/cad_models.json if present")
    p.add_argument("--config", type=Path, help="YAML file over configs/default.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key (repeatable)")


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
    p.set_defaults(func=cmd_run)


def _video_config(args: argparse.Namespace, base: dict | None = None) -> dict:
    from .config import load_config

    overrides = list(args.overrides)
    for key, value in (("frames", args.frames), ("every", args.every)):
        if value is not None:
            if not 0 <= value <= 100_000:
                raise _usage(f"--{key} must be in 0-100000, got {value}")
            overrides.append(f"input.{key}={value}")
    return load_config(args.config, overrides, base=base)


def _detect(args: argparse.Namespace, cfg: dict, output: Path) -> Path:
    from .detect.video import detect_video
    from .io import write_json_atomic

    doc = detect_video(args.input, cfg, model=args.model, poses=args.poses,
                       intrinsics=args.intrinsics, cad_models=_cad_models(args, output.parent),
                       progress=sys.stderr.isatty())
    _relocate_images(doc, args.input, output.parent)
    return write_json_atomic(output, doc)


def _cad_models(args: argparse.Namespace, out_dir: Path) -> list[dict] | None:
    """``cad_models`` entries from --cads (or INPUT/cad_models.json), paths made right from
    ``out_dir``; None when there is no such file (the model's own table is used)."""
    from .errors import InputError
    from .io import read_json

    path = args.cads
    if path is None and args.input.is_dir() and (args.input / "cad_models.json").is_file():
        path = args.input / "cad_models.json"
    if path is None:
        return None
    entries = read_json(path)
    if not isinstance(entries, list):
        raise InputError(path, "$", "a list of cad_models entries")
    out = []
    for entry in entries:
        entry = dict(entry)
        if isinstance(entry.get("path"), str):
            entry["path"] = os.path.relpath(path.parent.resolve() / entry["path"],
                                            out_dir.resolve())
        out.append(entry)
    return out


def _relocate_images(doc: dict, source: Path, out_dir: Path) -> None:
    """Image names are relative to the input folder; make them right from ``out_dir``."""
    if not source.is_dir():
        return
    for frame in doc["frames"]:
        if "image" in frame and not Path(frame["image"]).is_absolute():
            frame["image"] = os.path.relpath(source / frame["image"], out_dir.resolve())


def cmd_detect(args: argparse.Namespace) -> int:
    """Detect objects in every selected frame; write detections.json."""
    path = _detect(args, _video_config(args), args.output)
    print(f"wrote {path}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    """detect -> solve -> (eval): OUTDIR/detections.json, alignments.json, [eval.json]."""
    from .eval import evaluate
    from .io import load_detections, load_scene, write_json_atomic
    from .pipeline import solve

    cfg = _video_config(args)
    gt = load_gt(args.gt) if args.gt else None          # fail early on a bad ground truth
    det_path = _detect(args, cfg, args.output / "detections.json")
    detections = load_detections(det_path)
    if detections.solver_config:           # the detector's recommendation, under the user's
        cfg = _video_config(args, base=_recommended(detections, det_path, False))
    result = solve(detections, cfg, progress=sys.stderr.isatty())
    al_path = write_json_atomic(args.output / "alignments.json", result.to_json())
    _print_summary(result.objects, al_path, result.seconds)
    if gt is not None:
        ev = evaluate(gt, load_scene(al_path))
        print(ev.format_table())
        write_json_atomic(args.output / "eval.json", ev.to_json())
    return 0


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="solve every object of a detections.json")
    p.add_argument("detections", type=Path, help="detections.json (FORMATS.md)")
    p.add_argument("-o", "--output", type=Path, default=Path("alignments.json"),
                   help="alignments.json to write (default: ./alignments.json)")
    p.add_argument("--association", choices=["auto", "given"],
                   help="auto (default): track detections and merge fragments in 3D; "
                        "given: group detections by their track_id")
    p.add_argument("--method", choices=["fg", "paper-gd", "single-frame", "single-frame-avg"],
                   help="fg (default): the factor graph; the others are the paper's "
                        "baselines, for comparison")
    p.add_argument("--config", type=Path, help="YAML file over configs/default.yaml")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. solver.centre_term=paper (repeatable)")
    p.add_argument("--covariance", action="store_true",
                   help="add the marginal covariance of (R, t, s) to every object")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    p.set_defaults(func=cmd_solve)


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
    p = sub.add_parser("export", help="alignments.json -> Scan2CAD benchmark / ROCA files")
    p.add_argument("alignments", type=Path, nargs="+", help="alignments.json (one per scene)")
    p.add_argument("--scan2cad-csv", type=Path, metavar="OUT",
                   help="benchmark submission: OUT.csv for one scene, else a folder of "
                        "<scene>.csv (centre convention of EvaluateBenchmark.py)")
    p.add_argument("--roca-csv", type=Path, metavar="OUT.csv",
                   help="ROCA's raw_results.csv, as its eval_csv reads it")
    p.add_argument("--roca-json", type=Path, metavar="OUT.json",
                   help="ROCA-style per-scene JSON {scene: [{id_cad, catid_cad, t, q, s, "
                        "score}]}")
    p.add_argument("--gt", type=Path, help="Scan2CAD entry or list of entries: the CADs' "
                                           "bounding-box centres (for --scan2cad-csv)")
    p.add_argument("--scene", help="scene name of a single alignments.json without 'scene'")
    p.set_defaults(func=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    """Write the requested evaluator files; say what was left out."""
    from .io.export import write_roca_csv, write_roca_json
    from .io.gt_files import load_export_inputs

    if not (args.scan2cad_csv or args.roca_csv or args.roca_json):
        raise _usage("export: give at least one of --scan2cad-csv, --roca-csv, --roca-json")
    if args.scene and len(args.alignments) > 1:
        raise _usage("--scene names a single alignments.json")
    scenes, centres, warnings = load_export_inputs(args.alignments, args.gt, args.scene)
    reports = []
    if args.scan2cad_csv:
        reports += _export_scan2cad(args.scan2cad_csv, scenes, centres)
    if args.roca_csv:
        reports.append(write_roca_csv(args.roca_csv, scenes))
    if args.roca_json:
        reports.append(write_roca_json(args.roca_json, scenes))
    for warning in warnings + [w for r in reports for w in r.left_out[:10]]:
        print(f"vid2cad-fg: warning: {warning}", file=sys.stderr)
    for rep in reports:
        print(f"wrote {rep.written} objects to {', '.join(str(p) for p in rep.paths)}")
    return 0


def _export_scan2cad(out: Path, scenes: dict, centres: dict) -> list:
    from .io.export import write_scan2cad_csv

    if out.suffix == ".csv":
        if len(scenes) != 1:
            raise _usage("--scan2cad-csv OUT.csv takes one scene; give a folder for several")
        (name,) = scenes
        if out.stem != name:
            print(f"vid2cad-fg: warning: the benchmark script reads the scan id from the file "
                  f"name; {out.name} is not {name}.csv", file=sys.stderr)
        paths = {name: out}
    else:
        paths = {name: out / f"{name}.csv" for name in scenes}
    reports = [write_scan2cad_csv(paths[n], s, centres) for n, s in scenes.items()]
    missing = sum(r.no_centre for r in reports)
    if missing:
        print(f"vid2cad-fg: warning: {missing} object(s) have no CAD centre (no 'center' or "
              f"'box_centre' key, not in --gt): written at the CAD origin, which the benchmark "
              f"script does not compare", file=sys.stderr)
    return reports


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
    preds = load_camera_frame(args.predictions)
    attach_cameras(preds, args.poses, args.intrinsics, size)
    doc = to_detections(preds, args.scene)
    parse_detections(doc, file=str(args.predictions))
    write_json_atomic(args.output, doc)
    n = sum(len(f["detections"]) for f in doc["frames"])
    print(f"wrote {n} detections in {len(doc['frames'])} frames to {args.output}")
    return 0


def _add_synth(sub) -> None:
    from .synth import cli as synth_cli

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
    p.add_argument("--out", type=Path, default=Path("benchmarks"),
                   help="folder for bench.json, bench.md and the curve plots")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args: argparse.Namespace) -> int:
    """Run the benchmark, write its report, print the tables."""
    import platform
    import time

    from .eval.bench import ROWS, format_report, run_bench, write_outputs
    from .synth.video import PROFILES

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
    start = time.perf_counter()
    report = run_bench(profiles, args.videos, args.seed, args.frames, args.objects, rows,
                       progress=sys.stderr.isatty(), cad_index=cad_index, layouts=layouts)
    report["command"] = "vid2cad-fg " + " ".join(args.argv)
    report["machine"] = (f"{platform.platform()}, {os.cpu_count()} cores, Python "
                         f"{platform.python_version()}, {time.strftime('%Y-%m-%d')}, "
                         f"{time.perf_counter() - start:.0f} s wall")
    paths = write_outputs(report, args.out, plots=not args.no_plots)
    print(format_report(report))
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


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


def _recommended(detections, file: Path, quiet: bool) -> dict:
    """The detections' ``solver_config``, checked against the configuration's keys."""
    from .config import check_overrides
    from .errors import ConfigError, InputError

    try:
        check_overrides(detections.solver_config)
    except ConfigError as exc:
        raise InputError(file, "solver_config", "configuration overrides",
                         str(exc)) from None
    if not quiet:
        print(f"applying the detector's solver_config {json.dumps(detections.solver_config)} "
              f"(--config / --set override it)", file=sys.stderr)
    return detections.solver_config


def cmd_solve(args: argparse.Namespace) -> int:
    """Load, solve, write alignments.json atomically, print a summary."""
    from .config import load_config
    from .io import load_detections, write_json_atomic

    overrides = list(args.overrides)       # flags given explicitly win over --config/--set
    if args.association:
        overrides.append(f"association.mode={args.association}")
    if args.method:
        overrides.append(f"solver.method={args.method}")
    if args.covariance:
        overrides.append("solver.covariance=true")
    cfg = load_config(args.config, overrides)
    detections = load_detections(args.detections)
    if detections.solver_config:           # the detector's recommendation, under the user's
        cfg = load_config(args.config, overrides,
                          base=_recommended(detections, args.detections, args.quiet))
    from .pipeline import solve  # gtsam is imported only once the input is known to be good

    result = solve(detections, cfg, progress=not args.quiet and sys.stderr.isatty())
    write_json_atomic(args.output, result.to_json())
    if not args.quiet:
        _print_summary(result.objects, args.output, result.seconds)
    return 0


def _print_summary(objects: list[dict], output: Path, seconds: float) -> None:
    print(f"{'id':>3} {'class':<12} {'frames':>6} {'iters':>5} {'cost':>10}  status")
    for o in objects:
        print(f"{o['id']:>3} {o['class']:<12} {o['n_frames']:>6} {o['iterations']:>5} "
              f"{o['cost']:>10.3f}  {o['status']}")
    print(f"wrote {len(objects)} objects to {output} ({seconds:.3f} s)")


def cmd_eval(args: argparse.Namespace) -> int:
    """Scan2CAD accuracy of one scene or of many, under one of the three protocols."""
    from .eval.protocols import evaluate_protocol
    from .io import write_json_atomic
    from .io.gt_files import load_cad_appearances, pair_dirs, pair_files, pair_list

    if args.scenes and not (args.gt and args.pred_dir and not args.gt_dir):
        raise _usage("--scenes goes with --gt LIST --pred-dir")
    if args.scene and args.pred_dir:
        raise _usage("--scene picks one entry for --pred; with --pred-dir each file's name does")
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
    for warning in found.warnings:
        print(f"vid2cad-fg: warning: {warning}", file=sys.stderr)
    result = evaluate_protocol(found.pairs, args.protocol, apps)
    print(result.format_table(args.protocol))
    for note in result.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        write_json_atomic(args.json, result.to_json())
    return 0


def load_gt(path: Path):
    """A scene.json, a Scan2CAD entry or a one-entry list (:func:`io.gt_files.load_gt`)."""
    from .io.gt_files import load_gt as _load

    return _load(path)


def _usage(message: str) -> Vid2CadError:
    return Vid2CadError(message)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    try:
        return args.func(args)
    except Vid2CadError as exc:
        print(f"vid2cad-fg: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("vid2cad-fg: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
