"""The videos of a batch input, and the input files each one depends on.

A batch input is a folder whose sub-folders are videos, or a text file that lists videos (one
path per line, relative to the list file; blank lines and ``#`` comments ignored). A video is

* a folder with a ``detections.json`` (solved as ``vid2cad-fg solve`` does), or a
  detections file itself (any ``*.json`` path in a list file);
* a ScanNet scene folder (``color/``, ``pose/``, ``intrinsic/``; optional ``cad_models.json``)
  that ``vid2cad-fg run`` accepts: detected with the ONNX model, then solved.

A video's name (its folder name, or the stem of a detections file not called
``detections.json``) names its output folder, so names must be unique within a batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..core.errors import InputError
from ..io import read_json

DETECTIONS = "detections"
SCENE = "scene"
DETECTIONS_FILE = "detections.json"
CAD_LIST_FILE = "cad_models.json"


@dataclass(frozen=True)
class Job:
    """One video of a batch.

    Attributes:
        name: the output folder's name.
        kind: ``detections`` (a detections.json to solve) or ``scene`` (a scene folder).
        path: the detections.json file or the scene folder, absolute.
    """

    name: str
    kind: str
    path: Path


@dataclass
class Plan:
    """The videos of a batch input and what was left out.

    Attributes:
        jobs: the videos, sorted by name.
        missing: ``(name, error line)`` of the listed paths that are no video.
        ignored: sub-folders of an input folder that hold no video (not logged: the caller
            tells the user, once).
    """

    jobs: list[Job]
    missing: list[tuple[str, str]]
    ignored: list[str]


def discover(source: str | Path) -> Plan:
    """The videos of ``source``: a folder of videos or a text file listing them.

    Raises:
        InputError: ``source`` does not exist, holds no video, or two videos share a name.
    """
    source = Path(source)
    if source.is_dir():
        plan = _from_folder(source)
    elif source.is_file():
        plan = _from_list(source)
    else:
        raise InputError(source, "$", "a folder of videos or a text file listing them",
                         "no such file or directory")
    if not plan.jobs and not plan.missing:
        raise InputError(source, "$", "at least one video (a folder with detections.json, "
                         "or a ScanNet scene folder)", "none found")
    _check_unique(source, [j.name for j in plan.jobs] + [n for n, _ in plan.missing])
    plan.jobs.sort(key=lambda j: j.name)
    return plan


def video_kind(path: Path) -> str | None:
    """``detections``, ``scene`` or None (no video) for a folder or file."""
    if path.is_file():
        return DETECTIONS if path.suffix.lower() == ".json" else None
    if (path / DETECTIONS_FILE).is_file():
        return DETECTIONS
    if (path / "color").is_dir() and (path / "pose").is_dir():
        return SCENE
    return None


def job_for(path: Path) -> Job | None:
    """The job of one video path (folder or detections file), or None when it is no video."""
    path = path.resolve()
    kind = video_kind(path)
    if kind is None:
        return None
    if kind == SCENE:
        return Job(path.name, SCENE, path)
    if path.is_dir():
        return Job(path.name, DETECTIONS, path / DETECTIONS_FILE)
    name = path.parent.name if path.name == DETECTIONS_FILE else path.stem
    return Job(name, DETECTIONS, path)


def _from_folder(folder: Path) -> Plan:
    jobs, ignored = [], []
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        job = job_for(sub)
        if job is None:
            ignored.append(sub.name)
        else:
            jobs.append(job)
    return Plan(jobs, [], ignored)


def _from_list(file: Path) -> Plan:
    jobs, missing = [], []
    for line in _list_lines(file):
        path = (file.parent / line).resolve()
        job = job_for(path) if path.exists() else None
        if job is not None:
            jobs.append(job)
            continue
        why = "no such file or directory" if not path.exists() else "no video"
        error = (f"{path}: expected a folder with {DETECTIONS_FILE}, a detections file or a "
                 f"ScanNet scene folder, got {why}")
        missing.append((path.stem if path.suffix == ".json" else path.name, error))
    return Plan(jobs, missing, [])


def _list_lines(file: Path) -> list[str]:
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(file, "$", "a text file listing videos, one path a line",
                         f"unreadable file ({exc})") from None
    return [s for s in (line.split("#", 1)[0].strip() for line in text.splitlines()) if s]


def _check_unique(source: Path, names: list[str]) -> None:
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise InputError(source, "$", "videos with unique names (each names its output "
                             "folder)", f"'{name}' twice")
        seen.add(name)


def detection_cad_files(path: Path) -> list[tuple[str, Path]]:
    """``(path as written, file)`` of the CAD models a detections.json references.

    Only what can be read is returned: an unreadable document or a bad entry is the solver's
    to report (with its JSON path), not the hashing's.
    """
    try:
        doc = read_json(path)
    except InputError:
        return []
    entries = doc.get("cad_models") if isinstance(doc, dict) else None
    return _cad_entries(entries, path.parent)


def scene_cad_files(folder: Path) -> list[tuple[str, Path]]:
    """``(path as written, file)`` of the CAD models of a scene folder's cad_models.json."""
    file = folder / CAD_LIST_FILE
    if not file.is_file():
        return []
    try:
        entries = read_json(file)
    except InputError:
        return []
    return _cad_entries(entries, folder)


def _cad_entries(entries: object, base: Path) -> list[tuple[str, Path]]:
    if not isinstance(entries, list):
        return []
    out = []
    for entry in entries:
        rel = entry.get("path") if isinstance(entry, dict) else None
        if isinstance(rel, str) and rel and (base / rel).is_file():
            out.append((rel, (base / rel).resolve()))
    return out
