"""``vid2cad-fg synth``: write a synthetic video (detections.json, scene.json, CAD files).

Every option is checked here and a bad one raises :class:`~vid2cad_fg.core.errors.Vid2CadError`
with a one-line message (the command line prints it), so values are read as strings rather
than through argparse types.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core.errors import OutputError, Vid2CadError
from .noise import PROFILES
from .variants import VARIANTS

BOX_KINDS = ("amodal", "modal")
INTRINSICS = ("scannet", "vga")      # the presets of vid2cad_fg.kit.synth.camera.INTRINSICS

DEFAULT_PROFILE = "medium"
LIMITS = {"seed": (0, 2**32 - 1), "objects": (1, 50), "frames": (1, 2000)}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``synth`` to ``parser``."""
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", default="0", help="random seed (0 - 4294967295; default 0)")
    parser.add_argument("--profile", default=DEFAULT_PROFILE,
                        help=f"detector noise: {', '.join(PROFILES)} (default {DEFAULT_PROFILE})")
    parser.add_argument("--objects", default="8",
                        help="objects in a procedural room (1-50; default 8; ignored with "
                             "--layout)")
    parser.add_argument("--frames", default="40", help="frames of the video (1-2000; default 40)")
    parser.add_argument("--intrinsics", default="scannet",
                        help=f"camera: {' or '.join(INTRINSICS)} (default scannet)")
    parser.add_argument("--boxes", default="amodal",
                        help="box kind: amodal (whole object) or modal (visible part)")
    parser.add_argument("--cad-index", dest="cad_index", type=Path,
                        help="vid2cad-cad-index JSON: use its models (by absolute path)")
    parser.add_argument("--layout", type=Path,
                        help="Scan2CAD annotation entry: its objects and poses as the room")
    parser.add_argument("--variant",
                        help=f"procedural room: {', '.join(VARIANTS)} (default standard; the "
                             "others break the scene priors' assumptions: wall-class furniture "
                             "at any yaw, displays and bins on furniture; not with --layout)")


def _int(args: argparse.Namespace, name: str) -> int:
    lo, hi = LIMITS[name]
    text = str(getattr(args, name))
    try:
        value = int(text)
    except ValueError:
        raise Vid2CadError(f"--{name} must be an integer in {lo}-{hi}, got {text!r}") from None
    if not lo <= value <= hi:
        raise Vid2CadError(f"--{name} must be in {lo}-{hi}, got {value}")
    return value


def _choice(args: argparse.Namespace, name: str, options) -> str:
    value = getattr(args, name)
    if value not in options:
        raise Vid2CadError(f"--{name} must be one of {', '.join(options)}, got {value!r}")
    return value


def _file(path: Path | None, option: str) -> Path | None:
    if path is not None and not Path(path).is_file():
        raise Vid2CadError(f"{option} {path}: no such file")
    return path


def options(args: argparse.Namespace) -> dict:
    """The checked keyword arguments of :func:`vid2cad_fg.kit.synth.simulate.generate`."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise Vid2CadError(f"--out {out}: exists and is not a folder")
    return {"out_dir": out, "seed": _int(args, "seed"), "n_objects": _int(args, "objects"),
            "n_frames": _int(args, "frames"), "profile": _choice(args, "profile", PROFILES),
            "intrinsics": _choice(args, "intrinsics", INTRINSICS),
            "box_kind": _choice(args, "boxes", BOX_KINDS),
            "cad_index": _file(args.cad_index, "--cad-index"),
            "layout": _file(args.layout, "--layout"),
            "variant": _variant(args)}


def _variant(args: argparse.Namespace) -> str:
    """--variant, checked; "standard" when not given; an error together with --layout."""
    if args.variant is None:
        return "standard"
    if args.layout is not None:
        raise Vid2CadError("--variant shapes a procedural room; --layout uses a real one instead")
    return _choice(args, "variant", VARIANTS)


def run(args: argparse.Namespace) -> int:
    """Generate the video, write ``scene.json`` and ``detections.json`` atomically as a group into
    ``--out`` (the CAD models into ``--out/cads``), print one line; returns 0."""
    from ...io.json_io import write_json_group_atomic
    from .simulate import generate

    kwargs = options(args)
    out = kwargs["out_dir"]
    try:
        video = generate(**kwargs)
    except OSError as exc:
        raise OutputError(f"{out}: cannot write: {exc.strerror or exc}") from None
    # detections.json last (and removed first): never beside a scene.json of another seed
    scene, det = write_json_group_atomic([(out / "scene.json", video.scene),
                                          (out / "detections.json", video.detections)])
    if getattr(args, "quiet", False):
        return 0
    n_det = sum(len(f["detections"]) for f in video.detections["frames"])
    print(f"wrote {det} ({len(video.detections['frames'])} frames, {n_det} detections, "
          f"profile {kwargs['profile']}) and {scene} ({len(video.objects)} objects)")
    return 0
