"""Content hashes of a video's inputs and configuration, and the record kept beside its output.

``OUT/<name>/batch.json`` is written after the video's outputs (each atomically). It holds the
SHA-256 of the inputs (the detections.json bytes and the CAD files it references; for a scene
folder the selected images, every pose and intrinsics file, cad_models.json, its CAD files and
the ONNX model), of the resolved configuration (without the model's path) and of every output
file. A later run skips the
video when all of them still match; a run killed before the record is written redoes the video.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
from pathlib import Path

from .. import __version__
from ..core.errors import InputError
from ..io import read_json, write_json_atomic
from .jobs import DETECTIONS, Job, detection_cad_files, scene_cad_files

RECORD_FILE = "batch.json"
RECORD_FORMAT = "vid2cad-batch-record"
CHUNK = 1 << 20
TMP_NAME = re.compile(r"^\..+\.(\d+)\.[0-9a-f]{12}\.tmp(?:\.[A-Za-z0-9]+)?$")
"""The temporary files of :func:`vid2cad_fg.io.json_io.staging_path` (pid in the name)."""


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def input_files(job: Job, cfg: dict, model: Path | None) -> list[tuple[str, Path]]:
    """``(role, file)`` of everything the video's result depends on, in a fixed order.

    Raises:
        InputError: a scene folder whose frames cannot be selected (``open_video``'s errors).
    """
    if job.kind == DETECTIONS:
        return [("detections.json", job.path)] + [
            (f"cad:{rel}", f) for rel, f in detection_cad_files(job.path)]
    return _scene_files(job.path, cfg, model)


def _scene_files(folder: Path, cfg: dict, model: Path | None) -> list[tuple[str, Path]]:
    """The files of a scene folder: the frames detection will read, as it opens them."""
    frames = selected_frames(folder, cfg)
    files = [(f"image:{Path(f.image_path).relative_to(folder)}", Path(f.image_path))
             for f in frames if f.image_path is not None]
    for sub in ("pose", "intrinsic"):
        files += [(f"{sub}:{p.name}", p) for p in sorted((folder / sub).glob("*"))
                  if p.is_file()]
    if (folder / "cad_models.json").is_file():
        files.append(("cad_models.json", folder / "cad_models.json"))
    files += [(f"cad:{rel}", f) for rel, f in scene_cad_files(folder)]
    if model is not None:
        files.append(("model", model))
    return files


def selected_frames(folder: Path, cfg: dict) -> list:
    """The frames of a scene folder that detection reads: ``open_video`` with the same
    options (``video_options(cfg["input"])``: selection, strict_poses, matching), its
    warnings held back (the worker that detects the video logs them, once).

    Raises:
        InputError: as ``open_video`` (a non-finite pose with ``input.strict_poses``...).
    """
    from ..io.video_reader import logger, open_video, video_options

    quiet = _DropWarnings()
    logger.addFilter(quiet)
    try:
        return open_video(folder, **video_options(cfg["input"]))
    finally:
        logger.removeFilter(quiet)


class _DropWarnings(logging.Filter):
    """Drops warning (and lower) records."""

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno > logging.WARNING


def input_digest(files: list[tuple[str, Path]]) -> str:
    """Hex SHA-256 over the roles and contents of ``files``.

    Raises:
        InputError: a file cannot be read.
    """
    h = hashlib.sha256()
    for role, path in files:
        try:
            digest = file_sha256(path)
        except OSError as exc:
            raise InputError(path, "$", "a readable input file",
                             f"unreadable file ({exc.strerror or exc})") from None
        h.update(f"{role}\0{digest}\n".encode())
    return h.hexdigest()


def config_digest(cfg: dict) -> str:
    """Hex SHA-256 of the resolved configuration and the package version.

    The detector model (``--model``, ``detect.model``) is left out: only scene folders use
    one, and their input digest holds its bytes (:func:`input_files`), so changing it redoes
    the scene folders and never the detections.json videos.
    """
    if isinstance(cfg.get("detect"), dict):
        cfg = {**cfg, "detect": {**cfg["detect"], "model": None}}
    text = json.dumps({"config": cfg, "vid2cad_fg": __version__}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def is_up_to_date(folder: Path, input_sha: str, config_sha: str) -> bool:
    """True when ``folder/batch.json`` records these hashes and every output it lists is
    present with the recorded content."""
    record = _read_record(folder / RECORD_FILE)
    if record is None or record.get("input_sha256") != input_sha \
            or record.get("config_sha256") != config_sha:
        return False
    outputs = record.get("outputs")
    if not isinstance(outputs, dict) or "alignments.json" not in outputs:
        return False
    return all(_matches(folder / name, sha) for name, sha in outputs.items())


def _read_record(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        record = read_json(path)
    except InputError:
        return None
    ok = isinstance(record, dict) and record.get("format") == RECORD_FORMAT
    return record if ok else None


def _matches(path: Path, sha: object) -> bool:
    try:
        return path.is_file() and file_sha256(path) == sha
    except OSError:
        return False


def write_outputs(folder: Path, docs: dict[str, dict], record: dict) -> list[Path]:
    """Write each document of ``docs`` (file name -> JSON) into ``folder`` atomically, then
    the record of their hashes; returns the paths written (record last)."""
    paths = [write_json_atomic(folder / name, doc) for name, doc in docs.items()]
    full = {"format": RECORD_FORMAT, "version": 1, **record,
            "outputs": {p.name: file_sha256(p) for p in paths}}
    paths.append(write_json_atomic(folder / RECORD_FILE, full))
    return paths


def clear_outputs(folder: Path, names: list[str]) -> None:
    """Remove the record first, then the named outputs of a video that is no longer good."""
    for name in [RECORD_FILE, *names]:
        try:
            (folder / name).unlink()
        except FileNotFoundError:
            pass


def remove_stale_tmp(folder: Path) -> list[Path]:
    """Remove the atomic-write temporary files in ``folder`` left by a process that is gone
    (killed mid-write); returns them."""
    removed = []
    if not folder.is_dir():
        return removed
    for path in folder.iterdir():
        m = TMP_NAME.match(path.name)
        if m and path.is_file() and not _alive(int(m.group(1))):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
