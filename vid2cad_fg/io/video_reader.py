"""Posed videos -> frames for the detector (the ``input:`` section of the config).

:func:`open_video` reads one of three inputs and returns the selected frames, each with its
intrinsics and camera-to-world pose (OpenCV camera, docs/formats.md):

* a **ScanNet scene folder** (found by its layout): ``color/<n>.jpg``, ``pose/<n>.txt``
  (4x4 camera-to-world) and ``intrinsic/intrinsic_color.txt`` (4x4, top-left 3x3 is K);
* a **folder of images** (``.jpg`` / ``.png``; names that are all numbers are timestamps in
  seconds and sort by value, other names sort naturally: ``img2`` before ``img10``);
* a **video file** that OpenCV reads; frame ``k`` is at ``k / fps`` seconds.

The last two need ``poses=``: a TUM trajectory (camera-to-world; frames take the pose nearest in
time within ``time_tol``; an image folder without timestamp names is matched in order, one pose
per image) or a COLMAP text model folder (images matched by NAME; an image folder only). They
need ``intrinsics=`` (``"fx,fy,cx,cy"`` or a 3x3 / 4x4 matrix file) unless COLMAP supplies K;
a given ``intrinsics=`` always replaces the K of the input.

Frame selection: ``frames`` uniform frames (first and last included; all when there are fewer)
or, when ``every > 0``, every ``every``-th frame from the first. Only the selected frames need a
pose. Images are read lazily by :meth:`VideoFrame.load`; a video's uniform selection is decoded in
one sequential pass on the first load and cached.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..core.config import defaults
from ..core.errors import ConfigError, InputError
from .poses import (
    INTRINSICS_FORMS,
    ColmapModel,
    Trajectory,
    check_rigid,
    intrinsics_matrix,
    intrinsics_problem,
    parse_intrinsics,
    pose_source_kind,
    read_colmap,
    read_matrix,
    read_tum,
)

__all__ = ["TIME_TOL", "VideoFrame", "frames_skeleton", "open_video", "read_rgb",
           "select_frames"]


logger = logging.getLogger(__name__)
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_INPUT = defaults("input")       # the signatures' defaults: configs/default.yaml's
TIME_TOL = _INPUT["time_tol"]
"""Seconds between a frame and the nearest TUM pose, at most (TUM ``associate.py``'s default)."""
INPUT_KINDS = ("a ScanNet scene folder (color/, pose/, intrinsic/), a folder of .jpg/.png "
               "images or a video file")
TIMESTAMP = re.compile(r"\d+(\.\d*)?")
"""A file stem that is a timestamp in seconds (``1305031102.175304``, ``17``)."""
MATCHES = ("auto", "time", "order")
UNIX_TIME = 1.0e8
"""Seconds: trajectory times above this, against frame times below it, are Unix times."""


@dataclass(frozen=True)
class TumMatch:
    """How frames find their TUM poses: ``mode`` (auto, time, order), ``tol`` seconds and
    ``offset`` seconds added to the frame times."""

    mode: str = "auto"
    tol: float = TIME_TOL
    offset: float = 0.0


@dataclass(eq=False)
class VideoFrame:
    """One selected frame of a posed video.

    Attributes
    ----------
    index : the source frame number (ScanNet file number, position in the image folder, or
        frame number of the video).
    image_path : the image file, or None for a frame of a video file.
    time : seconds (image timestamp, TUM time or ``index / fps``), or None when unknown.
    K : (3, 3) intrinsics.
    camera_to_world : (4, 4) rigid pose, OpenCV camera.
    width, height : image size in pixels.
    video : the decoder of a video file's frames (None for image files).
    """

    index: int
    image_path: str | None
    time: float | None
    K: np.ndarray
    camera_to_world: np.ndarray
    width: int
    height: int
    video: _VideoSource | None = field(default=None, repr=False)

    def load(self) -> np.ndarray:
        """The frame as an (H, W, 3) uint8 RGB array.

        Raises
        ------
        InputError
            unreadable image or frame, or an image whose size is not ``width`` x ``height``.
        """
        if self.video is not None:
            rgb, file = self.video.read(self.index), self.video.path
        elif self.image_path is not None:
            rgb, file = read_rgb(self.image_path), self.image_path
        else:
            raise InputError(None, f"frame {self.index}", "an image file or video to read from",
                             "neither")
        if rgb.shape[:2] != (self.height, self.width):
            raise InputError(file, f"frame {self.index}", f"a {self.width}x{self.height} image "
                             "(the size of the video's first frame / camera)",
                             f"{rgb.shape[1]}x{rgb.shape[0]}")
        return rgb


def read_rgb(path: str | Path) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB.

    Raises
    ------
    InputError
        the file is missing or OpenCV cannot decode it.
    """
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputError(path, "$", "an image file OpenCV can read (.jpg, .png)",
                         "missing or undecodable file")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def select_frames(count: int, frames: int = _INPUT["frames"],
                  every: int = _INPUT["every"]) -> list[int]:
    """Positions ``0 .. count-1`` of the frames to use.

    ``every > 0``: ``0, every, 2 every, ...``; else ``frames`` positions spread uniformly with the
    first and the last included (all positions when ``count <= frames``).

    Raises
    ------
    ConfigError
        ``frames < 1`` (with ``every == 0``) or ``every < 0``.
    """
    _check_selection(frames, every)
    if every > 0:
        return list(range(0, count, every))
    if count <= frames:
        return list(range(count))
    if frames == 1:
        return [0]
    step = (count - 1) / (frames - 1)  # >= 1, so floor(i step + 1/2) is strictly increasing
    return [int(np.floor(i * step + 0.5)) for i in range(frames)]


def video_options(section: dict) -> dict:
    """The :func:`open_video` keywords of a config's ``input`` section."""
    keys = ("frames", "every", "strict_poses", "match", "time_offset", "time_tol")
    return {k: section[k] for k in keys if k in section}


def _check_selection(frames: object, every: object) -> None:
    """``input.frames`` a positive integer, ``input.every`` a non-negative one."""
    for name, value, low in (("frames", frames, 1), ("every", every, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            kind = "a positive" if low else "a non-negative"
            raise ConfigError(f"input.{name}: expected {kind} integer, got {value!r}")


def open_video(path: str | Path, poses: str | Path | None = None,
               intrinsics: str | Path | None = None, frames: int = _INPUT["frames"],
               every: int = _INPUT["every"], *, time_tol: float = TIME_TOL,
               strict_poses: bool = _INPUT["strict_poses"], match: str = _INPUT["match"],
               time_offset: float = _INPUT["time_offset"]) -> list[VideoFrame]:
    """Read a posed video and select its frames (see the module docstring for the inputs).

    Parameters
    ----------
    path : a ScanNet scene folder, an image folder or a video file.
    poses : a TUM trajectory file or a COLMAP text model folder (not for ScanNet).
    intrinsics : ``"fx,fy,cx,cy"`` or a 3x3 / 4x4 text matrix file; replaces the input's K.
    frames, every : the selection (``input.frames``, ``input.every``).
    time_tol : seconds between a frame and its TUM pose, at most.
    strict_poses : a ScanNet frame with a non-finite pose (``-inf``, lost tracking) is an
        error; by default such frames are skipped with a warning naming them.
    match : TUM poses by ``time`` (nearest within ``time_tol``), by ``order`` (pose k for
        image k) or ``auto``: by time when the frame times overlap the trajectory's, else in
        order when the counts agree (see :func:`match_mode`).
    time_offset : seconds added to the frame times before matching them to TUM times.

    Returns
    -------
    The selected frames in temporal order, each with (3, 3) K and (4, 4) camera_to_world.

    Raises
    ------
    InputError
        an unknown input kind, a missing pose or intrinsics source, a missing pose of a
        selected frame, image / pose counts that differ, an unreadable image or file, a
        non-finite or non-rigid pose.
    ConfigError
        a bad ``frames`` / ``every``.
    """
    _check_selection(frames, every)
    path = Path(path)
    if not path.exists():
        raise InputError(path, "$", INPUT_KINDS, "no such file or directory")
    if match not in MATCHES:
        raise ConfigError(f"input.match: expected one of {', '.join(MATCHES)}, got {match!r}")
    tum = TumMatch(match, time_tol, float(time_offset))
    if (path / "color").is_dir() and (path / "pose").is_dir():
        out = _open_scannet(path, poses, intrinsics, frames, every, strict_poses)
    elif path.is_dir():
        out = _open_image_folder(path, poses, intrinsics, frames, every, tum)
    elif path.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(path, "$", INPUT_KINDS, "a single image")
    else:
        out = _open_video_file(path, poses, intrinsics, frames, every, tum)
    if out:
        _warn_intrinsics(out[0], path)
    return out


def _warn_intrinsics(frame: VideoFrame, source: Path) -> None:
    """Log a warning when K does not fit the image size (see :func:`intrinsics_problem`)."""
    problem = intrinsics_problem(frame.K, frame.width, frame.height)
    if problem:
        logger.warning("%s: the intrinsics do not fit the %dx%d images: %s", source,
                       frame.width, frame.height, problem)


# --- sources of poses and intrinsics ---------------------------------------------------------

def _require_poses(poses: str | Path | None, source: Path) -> tuple[str, Path]:
    """``pose_source_kind(poses)``; no ``poses=`` raises InputError naming ``source``."""
    if poses is None:
        raise InputError(source, "poses", "a pose source: poses= a TUM trajectory file or a "
                         "COLMAP text model folder", "none given")
    return pose_source_kind(poses)


def _require_K(intrinsics: str | Path | None, source: Path) -> np.ndarray:
    """(3, 3) K from ``intrinsics=``; none given raises InputError naming ``source``."""
    if intrinsics is None:
        raise InputError(source, "intrinsics", f"an intrinsics source: intrinsics= "
                         f"{INTRINSICS_FORMS} (a COLMAP model brings its own)", "none given")
    return parse_intrinsics(intrinsics)


def _pose(traj: Trajectory, row: int) -> np.ndarray:
    """(4, 4) camera-to-world of trajectory row ``row``, checked rigid."""
    return check_rigid(traj.camera_to_world[row], traj.file, f"line {traj.lines[row]}")


# --- ScanNet ---------------------------------------------------------------------------------

def _open_scannet(root: Path, poses: object, intrinsics: str | Path | None, frames: int,
                  every: int, strict: bool = False) -> list[VideoFrame]:
    """Frames of a ScanNet scene folder (``color/``, ``pose/``, ``intrinsic/``)."""
    if poses is not None:
        raise InputError(poses, "poses", "no poses= for a ScanNet scene folder (its pose/*.txt "
                         "are used)", str(poses))
    colors = _numbered(root / "color", IMAGE_SUFFIXES)
    pose_files = _numbered(root / "pose", (".txt",))
    if not colors:
        raise InputError(root / "color", "$", "numbered images (0.jpg, 1.jpg, ...)", "none")
    if len(colors) != len(pose_files):
        raise InputError(root / "pose", "$", f"one pose file per image of color/ "
                         f"({len(colors)} images)", f"{len(pose_files)} pose files")
    K = _scannet_K(root, intrinsics)
    numbers = sorted(colors)
    width, height = _image_size(colors[numbers[0]])
    out, skipped = [], []
    for k in select_frames(len(numbers), frames, every):
        n = numbers[k]
        c2w = _scannet_pose(root, pose_files.get(n), n, colors[n].name, strict)
        if c2w is None:
            skipped.append(pose_files[n].name)
            continue
        out.append(VideoFrame(n, str(colors[n]), None, K, c2w, width, height))
    if skipped:
        logger.warning("%s: skipped %d selected frame%s with a non-finite pose (lost "
                       "tracking; --strict-poses makes it an error): %s", root / "pose",
                       len(skipped), "s" if len(skipped) > 1 else "", ", ".join(skipped))
    if not out:
        raise InputError(root / "pose", "$", "at least one selected frame with a finite pose",
                         f"{len(skipped)} non-finite")
    return out


def _scannet_K(root: Path, intrinsics: str | Path | None) -> np.ndarray:
    """(3, 3) K: ``intrinsics=`` when given, else ``intrinsic/intrinsic_color.txt``."""
    if intrinsics is not None:
        return parse_intrinsics(intrinsics)
    file = root / "intrinsic" / "intrinsic_color.txt"
    if not file.is_file():
        raise InputError(file, "$", f"an intrinsics source: this file (4x4) or intrinsics= "
                         f"{INTRINSICS_FORMS}", "no such file")
    return intrinsics_matrix(read_matrix(file, ((3, 3), (4, 4))), file)


def _scannet_pose(root: Path, file: Path | None, n: int, image: str,
                  strict: bool = True) -> np.ndarray | None:
    """(4, 4) camera-to-world of frame ``n`` from its ``pose/<n>.txt``, checked rigid; None
    for a non-finite pose unless ``strict``."""
    if file is None:
        raise InputError(root / "pose" / f"{n}.txt", "$", f"the camera-to-world pose of "
                         f"color/{image} (a selected frame)", "no such file")
    T = read_matrix(file, ((4, 4),))
    if not strict and not np.all(np.isfinite(T)):
        return None
    return check_rigid(T, file)


def _numbered(folder: Path, suffixes: tuple[str, ...]) -> dict[int, Path]:
    """{frame number: file} of the files of ``folder`` named with a number (first digits)."""
    out: dict[int, Path] = {}
    for p in folder.iterdir():
        digits = re.search(r"\d+", p.name)
        if not (p.is_file() and p.suffix.lower() in suffixes and digits):
            continue
        n = int(digits.group())
        if n in out:
            raise InputError(folder, "$", "one file per frame number", f"{out[n].name} and "
                             f"{p.name}")
        out[n] = p
    return out


# --- image folders ---------------------------------------------------------------------------

def _open_image_folder(folder: Path, poses: str | Path | None, intrinsics: str | Path | None,
                       frames: int, every: int, tum: TumMatch) -> list[VideoFrame]:
    """Frames of a folder of images posed by a TUM trajectory or a COLMAP model."""
    images, times = _list_images(folder)
    if not images:
        raise InputError(folder, "$", INPUT_KINDS, "a folder without .jpg/.png images")
    kind, source = _require_poses(poses, folder)
    chosen = select_frames(len(images), frames, every)
    if kind == "colmap":
        K = parse_intrinsics(intrinsics) if intrinsics is not None else None
        return _colmap_frames(folder, images, times, chosen, read_colmap(source), K)
    K = _require_K(intrinsics, folder)
    return _tum_image_frames(folder, images, times, chosen, read_tum(source), K, tum)


def _list_images(folder: Path) -> tuple[list[Path], list[float] | None]:
    """The images of ``folder`` in temporal order, and their timestamps (None: not numbers)."""
    files = [p for p in folder.iterdir() if p.is_file() and not p.name.startswith(".")
             and p.suffix.lower() in IMAGE_SUFFIXES]
    if files and all(TIMESTAMP.fullmatch(p.stem) for p in files):
        files.sort(key=lambda p: (float(p.stem), p.name))
        return files, [float(p.stem) for p in files]
    files.sort(key=lambda p: [int(c) if c.isdigit() else c.lower()
                              for c in re.split(r"(\d+)", p.name)])
    return files, None


def _tum_image_frames(folder: Path, images: list[Path], times: list[float] | None,
                      chosen: list[int], traj: Trajectory, K: np.ndarray,
                      tum: TumMatch) -> list[VideoFrame]:
    """Frames at ``chosen`` positions; poses by timestamp or in order (:func:`match_mode`)."""
    shifted = None if times is None else [t + tum.offset for t in times]
    mode = match_mode(tum, shifted, traj, len(images), f"the images of {folder}")
    width, height = _image_size(images[0])
    out = []
    for k in chosen:
        if mode == "order":
            row, t = k, float(traj.times[k])
        else:
            row, t = traj.nearest(shifted[k], tum.tol, f"image {images[k].name}"), shifted[k]
        out.append(VideoFrame(k, str(images[k]), t, K, _pose(traj, row), width, height))
    return out


def match_mode(tum: TumMatch, times: list[float] | None, traj: Trajectory, count: int,
               what: str, unit: str = "images") -> str:
    """``time`` or ``order``: how ``count`` frames with (offset) ``times`` (None: unknown)
    take their poses from ``traj``.

    ``auto`` is ``time`` when the frame times overlap the trajectory's span, else ``order``
    when there is one pose per frame. Raises InputError for a match that cannot work:
    ``order`` with other counts, ``time`` without frame times or without overlap (naming
    Unix-time trajectories and the offset that would align them).
    """
    overlap = times is not None and _overlaps(times, traj, tum.tol)
    mode = tum.mode
    if mode == "auto":
        mode = "time" if overlap or (times is not None and len(traj) != count) else "order"
        if mode == "order" and times is not None:
            logger.info("%s: the frame times (%.3f .. %.3f s) miss the trajectory's (%.3f .. "
                        "%.3f s): poses matched in order", traj.file, times[0], times[-1],
                        traj.times[0], traj.times[-1])
    if mode == "order" and len(traj) != count:
        raise InputError(traj.file, "$", f"one pose per frame of {what} ({count} {unit}; "
                         "poses go in order)", f"{len(traj)} poses")
    if mode == "time" and times is None:
        raise InputError(traj.file, "$", f"frame times to match ({what} are not named by "
                         "timestamps): use --match order", "names that are not numbers")
    if mode == "time" and not overlap:
        raise _time_mismatch(traj, times)
    return mode


def _overlaps(times: list[float], traj: Trajectory, tol: float) -> bool:
    """Whether the span of ``times`` meets the trajectory's span (within ``tol``)."""
    return min(times) <= traj.times[-1] + tol and max(times) >= traj.times[0] - tol


def _time_mismatch(traj: Trajectory, times: list[float]) -> InputError:
    """The error of frame times that miss the trajectory, with the likely fix."""
    t0, p0 = min(times), float(traj.times[0])
    fix = f"--time-offset {p0 - t0:.6f}"
    if p0 > UNIX_TIME > max(times):
        fix = f"the trajectory is in Unix time: {fix}, or --match order"
    return InputError(traj.file, "times", f"poses at the frame times {t0:.3f} .. "
                      f"{max(times):.3f} s ({fix})",
                      f"{p0:.3f} .. {float(traj.times[-1]):.3f} s")


def _colmap_frames(folder: Path, images: list[Path], times: list[float] | None,
                   chosen: list[int], model: ColmapModel,
                   K: np.ndarray | None) -> list[VideoFrame]:
    """Frames at ``chosen`` positions posed by the COLMAP images of the same NAME."""
    out = []
    for k in chosen:
        name = images[k].relative_to(folder).as_posix()
        im = model.find(name)
        if im is None:
            raise InputError(model.images_file, f"image {name}", "a registered image of this "
                             "name (a selected frame needs a pose)", "no such image")
        c2w = check_rigid(im.camera_to_world, model.images_file, f"line {im.line}")
        t = times[k] if times is not None else None
        out.append(VideoFrame(k, str(images[k]), t, im.K if K is None else K, c2w, im.width,
                              im.height))
    return out


def _image_size(path: Path) -> tuple[int, int]:
    """(width, height) of the image at ``path`` (decoded once)."""
    h, w = read_rgb(path).shape[:2]
    return w, h


# --- video files -----------------------------------------------------------------------------

def _open_video_file(path: Path, poses: str | Path | None, intrinsics: str | Path | None,
                     frames: int, every: int, tum: TumMatch) -> list[VideoFrame]:
    """Frames of a video file posed by a TUM trajectory (frame k at k / fps seconds)."""
    count, fps, width, height = _probe_video(path)
    kind, source = _require_poses(poses, path)
    if kind != "tum":
        raise InputError(source, "poses", "a TUM trajectory file for a video file (a COLMAP "
                         "model names images: extract the frames into a folder)", "a COLMAP model")
    K = _require_K(intrinsics, path)
    traj = read_tum(source)
    if not fps > 0:
        raise InputError(path, "fps", "a video with a frame rate (frame k is at k / fps s, to "
                         "match the TUM poses)", fps)
    chosen = select_frames(count, frames, every)
    times = [k / fps + tum.offset for k in range(count)]
    mode = match_mode(tum, times, traj, count, f"the video {path.name}", "frames")
    video = _VideoSource(path, chosen if every == 0 else ())
    out = []
    for k in chosen:
        row = k if mode == "order" else traj.nearest(times[k], tum.tol, f"video frame {k}")
        out.append(VideoFrame(k, None, times[k], K, _pose(traj, row), width, height, video))
    return out


def _probe_video(path: Path) -> tuple[int, float, int, int]:
    """(frame count, fps, width, height) of a video file; the size is the first frame's."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(path, "$", INPUT_KINDS, "a file OpenCV cannot open as a video")
        ok, bgr = cap.read()
        if not ok:
            raise InputError(path, "frame 0", "a video with a decodable frame", "none")
        count, fps = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), float(cap.get(cv2.CAP_PROP_FPS))
        if count <= 0:  # some containers do not store it: count by reading through
            count = 1
            while cap.grab():
                count += 1
    finally:
        cap.release()
    return count, fps, bgr.shape[1], bgr.shape[0]


class _VideoSource:
    """Lazy decoder of a video file's frames, shared by the frames of one :func:`open_video`.

    Frames are read with a forward cursor (``grab`` to skip, a seek only to go back). The
    ``prefetch`` frames (a uniform selection) are all decoded in one sequential pass on the
    first read and kept; other frames are decoded on each read.
    """

    def __init__(self, path: Path, prefetch: Sequence[int] = ()):
        self.path = path
        self._pending = sorted(set(prefetch))
        self._cache: dict[int, np.ndarray] = {}
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # frame number the open capture returns next

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) uint8 RGB (a copy).

        Raises
        ------
        InputError
            the frame cannot be decoded.
        """
        if self._pending:
            self._prefetch()
        if index in self._cache:
            return self._cache[index].copy()
        return self._decode(index)

    def _prefetch(self) -> None:
        """Decode and cache the prefetch frames in one pass (stop at the first failure)."""
        pending, self._pending = self._pending, []
        for k in pending:
            try:
                self._cache[k] = self._decode(k)
            except InputError:
                break

    def _decode(self, index: int) -> np.ndarray:
        """Decode frame ``index`` with the cursor."""
        if self._cap is None or index < self._next:
            self._cap = cv2.VideoCapture(str(self.path))
            self._next = 0
            if index > 0:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, index)
                self._next = index
        ok = True
        while ok and self._next < index:
            ok, self._next = self._cap.grab(), self._next + 1
        if ok:
            ok, bgr = self._cap.read()
            self._next += 1
        if not ok:
            self._cap = None
            raise InputError(self.path, f"frame {index}", "a decodable video frame",
                             "the video ends or the frame is corrupt")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# --- detections.json skeleton ----------------------------------------------------------------

def frames_skeleton(frames: list[VideoFrame], base_dir: str | Path) -> list[dict]:
    """The ``frames`` entries of a detections.json for ``frames``, with no detections yet.

    Parameters
    ----------
    frames : the frames of :func:`open_video`.
    base_dir : the folder of the detections.json; images under it are written relative to it
        (``/``-separated), others as absolute paths.

    Returns
    -------
    One dict per frame: index, time (when known), image (for image files), width, height,
    K (3x3 nested lists), camera_to_world (4x4 nested lists), detections ``[]``.
    """
    base = Path(base_dir).resolve()
    return [_skeleton(f, base) for f in frames]


def _skeleton(frame: VideoFrame, base: Path) -> dict:
    """One ``frames[i]`` entry (JSON-ready Python types)."""
    entry: dict = {"index": int(frame.index)}
    if frame.time is not None:
        entry["time"] = float(frame.time)
    if frame.image_path is not None:
        image = Path(frame.image_path).resolve()
        entry["image"] = (image.relative_to(base).as_posix() if image.is_relative_to(base)
                          else image.as_posix())
    entry.update(width=int(frame.width), height=int(frame.height),
                 K=np.asarray(frame.K, dtype=float).tolist(),
                 camera_to_world=np.asarray(frame.camera_to_world, dtype=float).tolist(),
                 detections=[])
    return entry
