"""Pose and intrinsics files: TUM trajectories, COLMAP text models, text matrices."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from tests.io.helpers import raises_naming
from tests.tolerances import ROUNDING
from vid2cad_fg.core.geometry import matrix_to_quat, quat_to_matrix
from vid2cad_fg.io.poses import (
    check_rigid,
    parse_intrinsics,
    pose_source_kind,
    read_colmap,
    read_matrix,
    read_tum,
)


def rigid(q_wxyz: list[float], t: list[float]) -> np.ndarray:
    """(4, 4) transform of a [w, x, y, z] quaternion and a translation."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.asarray(q_wxyz, dtype=float))
    T[:3, 3] = t
    return T


# --- TUM -------------------------------------------------------------------------------------

def test_tum_is_camera_to_world_with_xyzw_quaternions(tmp_path):
    s = np.sqrt(0.5)
    f = tmp_path / "traj.txt"
    f.write_text("# timestamp tx ty tz qx qy qz qw\n\n"
                 f"2.0 1 2 3 0 0 {s} {s}\n"
                 "1.0 0 0 0 0 0 0 1\n")
    traj = read_tum(f)
    assert len(traj) == 2
    np.testing.assert_allclose(traj.times, [1.0, 2.0])           # sorted by time
    np.testing.assert_array_equal(traj.lines, [4, 3])
    np.testing.assert_allclose(traj.camera_to_world[0], np.eye(4))
    T = traj.camera_to_world[1]                                   # 90 degrees about z
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=ROUNDING)
    np.testing.assert_allclose(T[:3, 3], [1, 2, 3])


@pytest.mark.parametrize("line, words", [
    ("1.0 0 0 0 0 0 1", ["line 2", "8 numbers"]),
    ("1.0 0 0 zero 0 0 0 1", ["line 2", "8 numbers"]),
    ("1.0 0 nan 0 0 0 0 1", ["line 2", "finite"]),
    ("1.0 0 0 0 0 0 0 2", ["line 2", "unit quaternion"]),
])
def test_tum_bad_line(tmp_path, line, words):
    f = tmp_path / "traj.txt"
    f.write_text(f"0.0 0 0 0 0 0 0 1\n{line}\n")
    with raises_naming(f, *words):
        read_tum(f)


def test_tum_without_poses(tmp_path):
    f = tmp_path / "traj.txt"
    f.write_text("# nothing here\n")
    with raises_naming(f, "no pose lines"):
        read_tum(f)


def test_tum_nearest_within_tolerance(tmp_path):
    f = tmp_path / "traj.txt"
    f.write_text("".join(f"{t} 0 0 0 0 0 0 1\n" for t in (0.0, 0.1, 0.2)))
    traj = read_tum(f)
    assert traj.nearest(0.11, 0.02, "x") == 1
    assert traj.nearest(0.2, 0.02, "x") == 2
    with raises_naming(f, "image a.png", "time 0.300000", "line 3"):
        traj.nearest(0.3, 0.02, "image a.png")


# --- COLMAP ----------------------------------------------------------------------------------

def write_colmap(folder: Path, cameras: str, images: str) -> Path:
    """A COLMAP text model in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "cameras.txt").write_text("# Camera list\n" + cameras)
    (folder / "images.txt").write_text("# Image list\n# IMAGE_ID QW ...\n" + images)
    return folder


def test_colmap_world_to_camera_is_inverted(tmp_path):
    c2w = rigid([0.8, 0.2, -0.5, 0.26], [1.0, -2.0, 0.5])
    R, C = c2w[:3, :3], c2w[:3, 3]
    q, t = matrix_to_quat(R.T), -R.T @ C                          # what COLMAP stores
    image = " ".join(str(v) for v in [7, *q, *t, 3]) + " sub/a.png"
    model = read_colmap(write_colmap(
        tmp_path / "m", "3 PINHOLE 64 48 50 51 32 24\n",
        f"{image}\n1.0 2.0 -1 3.0 4.0 5\n8 1 0 0 0 0 0 0 3 b.png\n\n"))
    assert set(model.images) == {"sub/a.png", "b.png"}
    a = model.images["sub/a.png"]
    np.testing.assert_allclose(a.camera_to_world, c2w, atol=ROUNDING)
    np.testing.assert_allclose(a.K, [[50, 0, 32], [0, 51, 24], [0, 0, 1]])
    assert (a.width, a.height, a.line) == (64, 48, 3)
    X = np.array([0.3, 0.1, 4.0])                                  # world point, projected
    x_colmap = quat_to_matrix(q) @ X + t
    x_ours = np.linalg.inv(a.camera_to_world) @ np.append(X, 1.0)
    np.testing.assert_allclose(x_ours[:3], x_colmap, atol=ROUNDING)
    assert model.find("a.png") is a and model.find("c.png") is None


@pytest.mark.parametrize("camera, K, warns", [
    ("1 PINHOLE 64 48 50 51 32 24", [50, 51, 32, 24], False),
    ("1 SIMPLE_PINHOLE 64 48 50 32 24", [50, 50, 32, 24], False),
    ("1 SIMPLE_RADIAL 64 48 50 32 24 0.1", [50, 50, 32, 24], True),
    ("1 OPENCV 64 48 50 51 32 24 0.1 0.01 0 0", [50, 51, 32, 24], True),
    ("1 OPENCV 64 48 50 51 32 24 0 0 0 0", [50, 51, 32, 24], False),
])
def test_colmap_camera_models(tmp_path, caplog, camera, K, warns):
    folder = write_colmap(tmp_path / "m", camera + "\n", "1 1 0 0 0 0 0 0 1 a.png\n\n")
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg.io.poses"):
        image = read_colmap(folder).images["a.png"]
    fx, fy, cx, cy = K
    np.testing.assert_allclose(image.K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    assert ("ignoring distortion" in caplog.text) == warns


@pytest.mark.parametrize("camera, image, file, words", [
    ("1 THIN_PRISM_FISHEYE 64 48 1 2 3 4", "1 1 0 0 0 0 0 0 1 a.png", "cameras.txt",
     ["line 2", "THIN_PRISM_FISHEYE"]),
    ("1 PINHOLE 64 48 50 51 32", "1 1 0 0 0 0 0 0 1 a.png", "cameras.txt",
     ["line 2", "4 parameters"]),
    ("1 PINHOLE 64 48 50 51 32 24", "1 1 0 0 0 0 0 0 2 a.png", "images.txt",
     ["line 3", "CAMERA_ID"]),
    ("1 PINHOLE 64 48 50 51 32 24", "1 1 0 0 0 0 0 0 1", "images.txt",
     ["line 3", "NAME"]),
    ("1 PINHOLE 64 48 50 51 32 24", "1 nan 0 0 0 0 0 0 1 a.png", "images.txt",
     ["line 3", "finite"]),
])
def test_colmap_bad_lines(tmp_path, camera, image, file, words):
    folder = write_colmap(tmp_path / "m", camera + "\n", image + "\n\n")
    with raises_naming(folder / file, *words):
        read_colmap(folder)


def test_colmap_missing_file(tmp_path):
    folder = write_colmap(tmp_path / "m", "1 PINHOLE 64 48 50 51 32 24\n", "")
    (folder / "cameras.txt").unlink()
    with raises_naming(folder / "cameras.txt", "unreadable"):
        read_colmap(folder)


# --- which pose source -----------------------------------------------------------------------

def test_pose_source_kind(tmp_path):
    tum = tmp_path / "traj.txt"
    tum.write_text("0 0 0 0 0 0 0 1\n")
    model = write_colmap(tmp_path / "m", "", "")
    assert pose_source_kind(tum) == ("tum", tum)
    assert pose_source_kind(model) == ("colmap", model)
    assert pose_source_kind(model / "images.txt") == ("colmap", model)
    binary = tmp_path / "bin"
    binary.mkdir()
    (binary / "images.bin").write_bytes(b"\0")
    with raises_naming(binary, "model_converter"):
        pose_source_kind(binary)
    with raises_naming(tmp_path / "nope.txt", "no such file"):
        pose_source_kind(tmp_path / "nope.txt")


# --- intrinsics and matrices -----------------------------------------------------------------

def test_intrinsics_from_string_and_files(tmp_path):
    K = np.array([[500.0, 0, 320], [0, 510, 240], [0, 0, 1]])
    np.testing.assert_allclose(parse_intrinsics("500, 510,320,240"), K)
    f3 = tmp_path / "K3.txt"
    np.savetxt(f3, K)
    np.testing.assert_allclose(parse_intrinsics(f3), K)
    K4 = np.eye(4)
    K4[:3, :3] = K
    f4 = tmp_path / "K4.txt"
    np.savetxt(f4, K4)
    np.testing.assert_allclose(parse_intrinsics(str(f4)), K)


@pytest.mark.parametrize("text, words", [
    ("1 2 3\n4 5 6\n", ["3x3 or 4x4", "2x3"]),
    ("1 0 2\n0 1 2\n0 0 2\n", ["last row [0, 0, 1]"]),
    ("-1 0 2\n0 1 2\n0 0 1\n", ["positive focal"]),
    ("1 0 2\n0 1 x\n0 0 1\n", ["numbers"]),
    ("", ["empty file"]),
])
def test_intrinsics_file_errors(tmp_path, text, words):
    f = tmp_path / "K.txt"
    f.write_text(text)
    with raises_naming(f, *words):
        parse_intrinsics(f)


def test_intrinsics_string_errors(tmp_path):
    with raises_naming("intrinsics", "fx,fy,cx,cy"):
        parse_intrinsics("500,510,320")
    with raises_naming(tmp_path / "none.txt", "no such file"):
        parse_intrinsics(tmp_path / "none.txt")


def test_read_matrix_keeps_inf_for_the_caller(tmp_path):
    f = tmp_path / "pose.txt"
    f.write_text("-inf -inf -inf -inf\n" * 4)                    # ScanNet's "no pose"
    M = read_matrix(f, ((4, 4),))
    assert M.shape == (4, 4) and np.all(np.isinf(M))
    with raises_naming(f, "rigid"):
        check_rigid(M, f)


@pytest.mark.parametrize("scale, nan", [(1.1, False), (1.0, True)])
def test_check_rigid_rejects(scale, nan):
    T = rigid([0.8, 0.2, -0.5, 0.26], [1, 2, 3])
    T[:3, :3] *= scale
    if nan:
        T[0, 3] = np.nan
    with raises_naming("poses.txt", "line 4", "rigid"):
        check_rigid(T, "poses.txt", "line 4")


def test_check_rigid_accepts_a_rotation():
    T = rigid([0.8, 0.2, -0.5, 0.26], [1, 2, 3])
    np.testing.assert_allclose(check_rigid(T, "x"), T)
