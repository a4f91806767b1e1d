"""Camera pose and intrinsics files of a user's posed video.

* TUM trajectories: ``timestamp tx ty tz qx qy qz qw`` per line, camera-to-world, ``#`` comments.
* COLMAP text models: ``cameras.txt`` (PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV,
  FULL_OPENCV; distortion is ignored with a warning) and ``images.txt`` (``IMAGE_ID QW QX QY QZ
  TX TY TZ CAMERA_ID NAME``, **world-to-camera**, each followed by a POINTS2D line).
* Text matrices (ScanNet ``pose/*.txt``, ``intrinsic_color.txt``) and ``"fx,fy,cx,cy"`` strings.

Every camera is in the OpenCV convention (docs/formats.md). Bad input raises :class:`InputError`
naming the file, the place in it (``line 12``) and what was expected.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.geometry import quat_to_matrix, rigid_inverse
from .detections import _rigid
from .json_io import QUAT_NORM_TOL, Checker

__all__ = [
    "ColmapImage",
    "ColmapModel",
    "Trajectory",
    "check_rigid",
    "intrinsics_matrix",
    "intrinsics_problem",
    "parse_intrinsics",
    "pose_source_kind",
    "read_colmap",
    "read_matrix",
    "read_tum",
]

logger = logging.getLogger(__name__)

TUM_FIELDS = "8 numbers: timestamp tx ty tz qx qy qz qw"
COLMAP_IMAGE_FIELDS = "IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME"
COLMAP_CAMERA_FIELDS = "CAMERA_ID MODEL WIDTH HEIGHT PARAMS..."
INTRINSICS_FORMS = "'fx,fy,cx,cy' (4 numbers) or a 3x3 / 4x4 matrix text file"
PRINCIPAL_TOL = 0.15
"""Largest distance of the principal point from the image centre, as a fraction of the image
size, before the intrinsics are warned about (ScanNet's depth K on its colour images: 0.25)."""
COLMAP_MODELS = {  # model -> (focal parameters: 1 = f, 2 = fx fy; number of parameters)
    "SIMPLE_PINHOLE": (1, 3),
    "PINHOLE": (2, 4),
    "SIMPLE_RADIAL": (1, 4),
    "RADIAL": (1, 5),
    "OPENCV": (2, 8),
    "FULL_OPENCV": (2, 12),
}


# --- generic helpers -------------------------------------------------------------------------

def check_rigid(T: np.ndarray, file: str | Path, path: str = "$") -> np.ndarray:
    """Validate a camera pose with the rigidity rule of detections.json.

    Parameters
    ----------
    T : (4, 4) array, a candidate rigid transform.
    file, path : the file and the place in it named by the error.

    Returns
    -------
    (4, 4) float64 copy of ``T`` with its last row exactly ``[0, 0, 0, 1]``.

    Raises
    ------
    InputError
        non-finite values, a rotation block that is not proper, or a bad last row.
    """
    return _rigid(Checker(file), np.asarray(T, dtype=float).tolist(), path)


def read_text(path: Path, what: str) -> str:
    """The UTF-8 text of ``path``; an unreadable file raises InputError expecting ``what``."""
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "$", what, f"unreadable file ({exc})") from None


def read_matrix(path: str | Path, shapes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """Read a whitespace-separated text matrix whose shape is one of ``shapes``.

    Returns
    -------
    (R, C) float64 array (non-finite entries are kept; callers check them).
    """
    path = Path(path)
    names = " or ".join(f"{r}x{c}" for r, c in shapes)
    text = read_text(path, f"a {names} text matrix")
    if not text.strip():
        raise InputError(path, "$", f"a {names} text matrix", "an empty file")
    try:
        M = np.loadtxt(text.splitlines(), ndmin=2, dtype=float)
    except ValueError as exc:
        raise InputError(path, "$", f"a {names} text matrix of numbers", str(exc)) from None
    if M.shape not in shapes:
        raise InputError(path, "$", f"a {names} text matrix",
                         f"a {M.shape[0]}x{M.shape[1]} matrix")
    return M


def intrinsics_matrix(M: np.ndarray, file: str | Path | None, path: str = "$") -> np.ndarray:
    """(3, 3) finite K, the top-left block of a (3, 3) or (4, 4) ``M``, checked.

    Raises
    ------
    InputError
        non-finite values, last row not ``[0, 0, 1]`` or non-positive focal lengths.
    """
    K = np.asarray(M, dtype=float)[:3, :3].copy()
    ok = bool(np.all(np.isfinite(K))) and np.array_equal(K[2], [0.0, 0.0, 1.0])
    if not (ok and K[0, 0] > 0 and K[1, 1] > 0):
        raise InputError(file, path, "an intrinsics matrix with finite values, positive focal "
                         "lengths and last row [0, 0, 1]", K.tolist())
    return K


def intrinsics_problem(K: np.ndarray, width: int, height: int,
                       tol: float = PRINCIPAL_TOL) -> str | None:
    """Why (3, 3) ``K`` looks wrong for ``width`` x ``height`` images, or None.

    A principal point further than ``tol`` of the image size from the image centre (the
    usual sign of intrinsics of another image size, e.g. ScanNet's depth intrinsics on its
    colour images), or a field of view wider than 160 or narrower than 5 degrees.
    """
    cx, cy, fx = float(K[0, 2]), float(K[1, 2]), float(K[0, 0])
    dx, dy = abs(cx - width / 2) / width, abs(cy - height / 2) / height
    if max(dx, dy) > tol:
        return (f"principal point ({cx:.1f}, {cy:.1f}) is {100 * max(dx, dy):.0f} % of the "
                f"image size from its centre ({width / 2:.1f}, {height / 2:.1f}); intrinsics "
                "of another image size (e.g. ScanNet's intrinsic_depth.txt)?")
    fov = float(np.degrees(2 * np.arctan(width / (2 * fx))))
    if not 5.0 <= fov <= 160.0:
        return f"horizontal field of view {fov:.1f} deg (fx {fx:.1f} px)"
    return None


def parse_intrinsics(spec: str | Path) -> np.ndarray:
    """K from ``"fx,fy,cx,cy"`` or from a 3x3 / 4x4 text matrix file (top-left 3x3).

    Returns
    -------
    (3, 3) float64 intrinsics.

    Raises
    ------
    InputError
        neither form, an unreadable file or a bad matrix.
    """
    text = str(spec).strip()
    if isinstance(spec, str) and "," in text and not Path(text).is_file():
        try:
            fx, fy, cx, cy = (float(v) for v in text.split(","))
        except ValueError:
            raise InputError(None, "intrinsics", INTRINSICS_FORMS, spec) from None
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return intrinsics_matrix(K, None, "intrinsics")
    path = Path(spec)
    if not path.is_file():
        raise InputError(path, "intrinsics", INTRINSICS_FORMS, "no such file")
    return intrinsics_matrix(read_matrix(path, ((3, 3), (4, 4))), path)


def _numbers(tokens: list[str], file: Path, where: str, expected: str) -> np.ndarray:
    """(N,) finite floats parsed from ``tokens``; anything else raises InputError."""
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise InputError(file, where, expected, " ".join(tokens)) from None
    if not np.all(np.isfinite(values)):
        raise InputError(file, where, f"{expected} (finite)", " ".join(tokens))
    return values


def _unit_quat(q: np.ndarray, file: Path, where: str) -> np.ndarray:
    """(4,) ``[w, x, y, z]`` of norm 1 within QUAT_NORM_TOL, renormalised."""
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUAT_NORM_TOL:
        raise InputError(file, where, f"a unit quaternion (norm 1 within {QUAT_NORM_TOL:g})",
                         f"norm {norm:.6g}")
    return q / norm


# --- TUM -------------------------------------------------------------------------------------

@dataclass
class Trajectory:
    """A TUM trajectory, sorted by time.

    Attributes
    ----------
    file : the trajectory file.
    times : (N,) timestamps in seconds, non-decreasing.
    camera_to_world : (N, 4, 4) rigid poses.
    lines : (N,) line number of each pose in ``file`` (1-based).
    """

    file: Path
    times: np.ndarray
    camera_to_world: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.times)

    def nearest(self, t: float, tol: float, what: str) -> int:
        """Row of the pose nearest in time to ``t``; InputError when none is within ``tol``.

        ``what`` names the frame in the message (``image 17.25.png``, ``video frame 12``).
        """
        i = int(np.searchsorted(self.times, t))
        rows = [j for j in (i - 1, i) if 0 <= j < len(self.times)]
        best = min(rows, key=lambda j: abs(self.times[j] - t))
        if abs(self.times[best] - t) > tol:
            raise InputError(self.file, f"time {t:.6f}", f"a pose within {tol:g} s of {what}",
                             f"the nearest pose is at {self.times[best]:.6f} s (line "
                             f"{self.lines[best]}); poses span {self.times[0]:.6f} .. "
                             f"{self.times[-1]:.6f} s")
        return best


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file (camera-to-world; quaternions ``qx qy qz qw``).

    Blank lines and ``#`` comments are skipped; commas count as spaces.

    Raises
    ------
    InputError
        unreadable file, a line without 8 finite numbers, a non-unit quaternion, no poses.
    """
    path = Path(path)
    rows, lines = [], []
    for n, line in enumerate(read_text(path, "a TUM trajectory text file").splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        tokens = line.replace(",", " ").split()
        if len(tokens) != 8:
            raise InputError(path, f"line {n}", TUM_FIELDS, line)
        rows.append(_numbers(tokens, path, f"line {n}", TUM_FIELDS))
        lines.append(n)
    if not rows:
        raise InputError(path, "$", f"a TUM trajectory: lines of {TUM_FIELDS}", "no pose lines")
    data, lines = np.array(rows), np.array(lines)
    order = np.argsort(data[:, 0], kind="stable")
    poses = np.stack([_tum_pose(r, path, f"line {n}") for r, n in zip(data, lines)])
    return Trajectory(path, data[order, 0], poses[order], lines[order])


def _tum_pose(row: np.ndarray, file: Path, where: str) -> np.ndarray:
    """(4, 4) camera-to-world of one TUM row ``t tx ty tz qx qy qz qw``."""
    qx, qy, qz, qw = row[4:8]
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(_unit_quat(np.array([qw, qx, qy, qz]), file, where))
    T[:3, 3] = row[1:4]
    return T


# --- COLMAP ----------------------------------------------------------------------------------

@dataclass
class ColmapImage:
    """One registered image of a COLMAP model.

    Attributes
    ----------
    name : the NAME column (path relative to COLMAP's image folder, ``/``-separated).
    camera_to_world : (4, 4) rigid pose (COLMAP stores its inverse).
    K : (3, 3) intrinsics of its camera (distortion dropped).
    width, height : the camera's image size in pixels.
    line : line number in images.txt (1-based).
    """

    name: str
    camera_to_world: np.ndarray
    K: np.ndarray
    width: int
    height: int
    line: int


@dataclass
class ColmapModel:
    """A COLMAP text model: ``images`` by NAME, and the ``images.txt`` they came from."""

    images_file: Path
    images: dict[str, ColmapImage]

    def find(self, name: str) -> ColmapImage | None:
        """The image whose NAME is ``name``, else the only one with that base name, else None."""
        if name in self.images:
            return self.images[name]
        base = name.rsplit("/", 1)[-1]
        hits = [im for n, im in self.images.items() if n.rsplit("/", 1)[-1] == base]
        return hits[0] if len(hits) == 1 else None


def read_colmap(folder: str | Path) -> ColmapModel:
    """Read ``cameras.txt`` and ``images.txt`` of a COLMAP text model folder.

    Raises
    ------
    InputError
        a missing or unreadable file, a bad line, an unknown camera model or camera id.
    """
    folder = Path(folder)
    cameras = _read_cameras(folder / "cameras.txt")
    images_file = folder / "images.txt"
    text = read_text(images_file, f"a COLMAP images.txt ({COLMAP_IMAGE_FIELDS})")
    lines, images, i = text.splitlines(), {}, 0
    while i < len(lines):
        line, i = lines[i].strip(), i + 1
        if not line or line.startswith("#"):
            continue
        image = _colmap_image(line.split(), i, images_file, cameras)
        images[image.name] = image
        i += 1  # the POINTS2D line that follows every image line (possibly empty)
    if not images:
        raise InputError(images_file, "$", "at least one registered image", "none")
    return ColmapModel(images_file, images)


def _colmap_image(tokens: list[str], n: int, file: Path,
                  cameras: dict[int, tuple[np.ndarray, int, int]]) -> ColmapImage:
    """One images.txt image line (line number ``n``) -> ColmapImage."""
    where = f"line {n}"
    if len(tokens) < 10:
        raise InputError(file, where, COLMAP_IMAGE_FIELDS, " ".join(tokens))
    values = _numbers(tokens[:9], file, where, COLMAP_IMAGE_FIELDS)
    cam_id = int(values[8])
    if cam_id not in cameras:
        raise InputError(file, where, f"a CAMERA_ID defined in cameras.txt ({sorted(cameras)})",
                         tokens[8])
    w2c = np.eye(4)
    w2c[:3, :3] = quat_to_matrix(_unit_quat(values[1:5], file, where))
    w2c[:3, 3] = values[5:8]
    K, width, height = cameras[cam_id]
    return ColmapImage(" ".join(tokens[9:]), rigid_inverse(w2c), K, width, height, n)


def _read_cameras(file: Path) -> dict[int, tuple[np.ndarray, int, int]]:
    """cameras.txt -> {CAMERA_ID: ((3, 3) K, width, height)}."""
    cameras = {}
    text = read_text(file, f"a COLMAP cameras.txt ({COLMAP_CAMERA_FIELDS})")
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if line and not line.startswith("#"):
            cam_id, cam = _colmap_camera(line.split(), file, f"line {n}")
            cameras[cam_id] = cam
    if not cameras:
        raise InputError(file, "$", "at least one camera", "none")
    return cameras


def _colmap_camera(tokens: list[str], file: Path,
                   where: str) -> tuple[int, tuple[np.ndarray, int, int]]:
    """One cameras.txt line -> (CAMERA_ID, (K, width, height))."""
    if len(tokens) < 4 or tokens[1] not in COLMAP_MODELS:
        got = tokens[1] if len(tokens) > 1 else " ".join(tokens)
        raise InputError(file, where, f"{COLMAP_CAMERA_FIELDS} with MODEL one of "
                         f"{', '.join(COLMAP_MODELS)}", got)
    n_focal, n_params = COLMAP_MODELS[tokens[1]]
    expected = f"{COLMAP_CAMERA_FIELDS} with {n_params} parameters for {tokens[1]}"
    if len(tokens) != 4 + n_params:
        raise InputError(file, where, expected, " ".join(tokens))
    values = _numbers([tokens[0], *tokens[2:]], file, where, expected)
    p = values[3:]
    fx, fy = (p[0], p[0]) if n_focal == 1 else (p[0], p[1])
    cx, cy = p[n_focal:n_focal + 2]
    if np.any(p[n_focal + 2:] != 0):
        logger.warning("%s: %s camera %d: ignoring distortion %s (images are used as if "
                       "undistorted)", file, tokens[1], int(values[0]), p[n_focal + 2:].tolist())
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return int(values[0]), (intrinsics_matrix(K, file, where), int(values[1]), int(values[2]))


# --- which pose source -----------------------------------------------------------------------

def pose_source_kind(poses: str | Path) -> tuple[str, Path]:
    """Classify ``poses=``: ``("tum", file)`` or ``("colmap", model folder)``.

    A folder with ``cameras.txt`` and ``images.txt`` (or one of those files) is a COLMAP
    model; any other file is read as a TUM trajectory.

    Raises
    ------
    InputError
        a missing path, or a folder that is no COLMAP text model.
    """
    path = Path(poses)
    if path.is_file() and path.name in ("images.txt", "cameras.txt"):
        path = path.parent
    if path.is_dir():
        if (path / "images.txt").is_file() and (path / "cameras.txt").is_file():
            return "colmap", path
        hint = ("a binary model; convert it with `colmap model_converter --output_type TXT`"
                if (path / "images.bin").is_file() else "a folder without images.txt and "
                "cameras.txt")
        raise InputError(path, "poses", "a COLMAP text model folder (cameras.txt, images.txt) "
                         "or a TUM trajectory file", hint)
    if not path.is_file():
        raise InputError(path, "poses", "an existing TUM trajectory file or COLMAP text model "
                         "folder", "no such file or directory")
    return "tum", path

