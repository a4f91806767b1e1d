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
    _add_cad_root(p)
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

    path = _cads_file(args)
    if path is None:
        return None
    entries = read_json(path)
    if not isinstance(entries, list):
        raise InputError(path, "$", "a list of cad_models entries")
    out = []
    for i, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise InputError(path, f"[{i}]", "a cad_models entry object", entry)
        entry = dict(entry)
        if isinstance(entry.get("path"), str):
            entry["path"] = os.path.relpath(path.parent.resolve() / entry["path"],
                                            out_dir.resolve())
        out.append(entry)
    return out


def _cads_file(args: argparse.Namespace) -> Path | None:
    """--cads, else INPUT/cad_models.json when it exists, else None."""
    if args.cads is None and args.input.is_dir() and (args.input / "cad_models.json").is_file():
        return args.input / "cad_models.json"
    return args.cads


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
    cads = _cads_file(args)                # its models lie under its folder, named by the user
    detections = load_detections(det_path, [*([cads.parent] if cads else []), *args.cad_roots])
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
    _add_cad_root(p)
    p.add_argument("--covariance", action="store_true",
                   help="add the marginal covariance of (R, t, s) to every object")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    p.set_defaults(func=cmd_solve)


def _add_cad_root(p) -> None:
    p.add_argument("--cad-root", dest="cad_roots", action="append", default=[], type=Path,
                   metavar="DIR", help="a folder CAD files named by the detections may lie "
                   "under, besides the detections file's own folder (repeatable)")


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="Scan2CAD accuracy of alignments against ground truth")
    p.add_argument("--gt", type=Path, help="scene.json (or a Scan2CAD annotation entry)")
    p.add_argument("--pred", type=Path, help="alignments.json")
    p.add_argument("--gt-dir", type=Path, help="folder of <scene>.json ground truth files")
    p.add_argument("--pred-dir", type=Path, help="folder of <scene>.json predictions")
    p.add_argument("--json", type=Path, help="also write the result as JSON here")
    p.set_defaults(func=cmd_eval)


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
    """The detections' ``solver_config``, checked against the configuration's schema and the
    allow-list of recommendable keys."""
    from .config import check_recommendation
    from .errors import ConfigError, InputError

    try:
        check_recommendation(detections.solver_config)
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
    detections = load_detections(args.detections, args.cad_roots)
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
              f"{_cost(o['cost']):>10}  {o['status']}")
    print(f"wrote {len(objects)} objects to {output} ({seconds:.3f} s)")


def _cost(cost: float | None) -> str:
    return "-" if cost is None else f"{cost:.3f}"


def cmd_eval(args: argparse.Namespace) -> int:
    """Scan2CAD accuracy of one scene or of two folders of scenes."""
    from .eval import evaluate, evaluate_dirs
    from .io import load_scene, write_json_atomic

    if args.gt_dir or args.pred_dir:
        if not (args.gt_dir and args.pred_dir):
            raise _usage("--gt-dir and --pred-dir go together")
        result = evaluate_dirs(args.gt_dir, args.pred_dir, load_scene)
    elif args.gt and args.pred:
        result = evaluate(load_gt(args.gt), load_scene(args.pred))
    else:
        raise _usage("give --gt and --pred, or --gt-dir and --pred-dir")
    print(result.format_table())
    if args.json:
        write_json_atomic(args.json, result.to_json())
    return 0


def load_gt(path: Path):
    """A scene.json, or a Scan2CAD ``full_annotations.json`` entry (told apart by its keys)."""
    from .io import load_scene, read_json
    from .io.scan2cad import load_scan2cad_entry

    doc = read_json(path)
    if isinstance(doc, dict) and "aligned_models" in doc:
        return load_scan2cad_entry(path)
    return load_scene(path)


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
