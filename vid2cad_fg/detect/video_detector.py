"""Run the ONNX detector over a posed video: the ``detect`` half of ``vid2cad-fg run``.

:func:`detect_video` makes the detections.json document; :func:`video_detections` also writes
it and hands on its validated :class:`~vid2cad_fg.core.types.DetectionSet`, built in memory.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from tqdm import tqdm

from ..core.errors import ConfigError
from ..core.types import DetectionSet
from ..io.detections import detections_at
from ..io.json_io import to_jsonable_tree, write_json_atomic
from ..io.video_reader import VideoFrame, open_video, video_options
from .runner import Detector, detections_frames

DEFAULT_MODEL = "default_detector.onnx"
CHUNK = 8   # frames decoded and detected at a time (bounded memory, steady progress)


def default_model_path() -> Path:
    """``models/default_detector.onnx``: the source tree's, else the installed copy."""
    source = Path(__file__).resolve().parents[2] / "models" / DEFAULT_MODEL
    if source.is_file():
        return source
    installed = Path(str(resources.files("vid2cad_fg.models").joinpath(DEFAULT_MODEL)))
    if installed.is_file():
        return installed
    raise ConfigError(f"no default detector found ({source}); pass --model FILE")


def detect_video(source: str | Path, cfg: dict, model: str | Path | None = None,
                 poses: str | Path | None = None, intrinsics: str | None = None,
                 cad_models: list[dict] | None = None, progress: bool = False) -> dict:
    """A detections.json document for the frames of ``source`` selected by ``cfg["input"]``.

    Args:
        source: a ScanNet scene folder, an image folder or a video file (see
            :func:`vid2cad_fg.io.video_reader.open_video`).
        model: an ONNX model following docs/onnx_contract.md (default: the shipped one).
        cad_models: ``cad_models`` entries to embed (default: the model's CAD code table).

    The model's recommended configuration (metadata ``vid2cad.solver_config``) is passed on
    as the document's optional ``solver_config`` key, which ``vid2cad-fg solve`` applies.
    """
    model = model or cfg["detect"]["model"] or default_model_path()
    detector = Detector.from_config(cfg["detect"], model_path=model)
    frames = open_video(source, poses=poses, intrinsics=intrinsics,
                        **video_options(cfg["input"]))
    out = []
    bar = tqdm(total=len(frames), desc="detect", unit="frame", disable=not progress,
               leave=False)
    for start in range(0, len(frames), CHUNK):
        chunk = frames[start:start + CHUNK]
        out += detections_frames(detector, [_record(f, Path(source)) for f in chunk])
        bar.update(len(chunk))
    bar.close()
    doc = {"format": "vid2cad-detections", "version": 1, "scene": Path(source).stem,
           "boxes": detector.box_kind, "frames": out}
    models = detector.cad_models() if cad_models is None else cad_models
    if models:
        doc["cad_models"] = models
    if detector.info.solver_config:
        doc["solver_config"] = detector.info.solver_config
    return doc


def video_detections(source: str | Path, cfg: dict, path: str | Path,
                     cad_roots: Sequence[str | Path] = (), **options) -> tuple[DetectionSet, dict]:
    """Detect (:func:`detect_video`, ``options`` its keywords), write the document at ``path``
    atomically (image names made relative to its folder) and return the video's
    DetectionSet, validated in memory as :func:`~vid2cad_fg.io.load_detections` would read the
    file (CAD paths under its folder or ``cad_roots``), with the document (plain JSON types).

    Raises:
        InputError: a bad input video or CAD entry. OutputError: ``path`` cannot be written.
    """
    path = Path(path)
    doc = detect_video(source, cfg, **options)
    relocate_images(doc, Path(source), path.parent)
    write_json_atomic(path, doc)
    doc = to_jsonable_tree(doc)
    return detections_at(doc, path, cad_roots), doc


def relocate_images(doc: dict, source: Path, out_dir: Path) -> None:
    """Image names are relative to the input folder; make them right from ``out_dir``."""
    if not source.is_dir():
        return
    for frame in doc["frames"]:
        if "image" in frame and not Path(frame["image"]).is_absolute():
            frame["image"] = os.path.relpath(source / frame["image"], out_dir.resolve())


def _record(frame: VideoFrame, root: Path) -> dict:
    rec = {"index": frame.index, "image": frame.load(), "K": frame.K,
           "camera_to_world": frame.camera_to_world, "time": frame.time}
    if frame.image_path is not None:
        path = Path(frame.image_path)
        rec["image_name"] = str(path.relative_to(root)) if root.is_dir() and \
            path.is_relative_to(root) else str(path)
    return rec
