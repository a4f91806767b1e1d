"""Posed-video readers: ScanNet folders, image folders and video files with TUM / COLMAP poses."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.io.helpers import raises_naming
from tests.real_data import DATA
from tests.tolerances import NUMERIC
from vid2cad_fg.core.errors import ConfigError
from vid2cad_fg.core.geometry import is_rotation, matrix_to_quat, quat_to_matrix
from vid2cad_fg.io import parse_detections
from vid2cad_fg.io.video_reader import VideoFrame, frames_skeleton, open_video, select_frames

SCENE = DATA / "scannet" / "scene0707_00"
W, H = 32, 24
K_TEXT = "50,51,16,12"
K = np.array([[50.0, 0, 16], [0, 51, 12], [0, 0, 1]])


def pose(k: int) -> np.ndarray:
    """(4, 4) camera-to-world of frame k: a slow turn and a walk along x."""
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix(np.array([1.0, 0.1 * k, 0.05, -0.02 * k]))
    T[:3, 3] = [0.1 * k, -0.5, 1.0 + 0.01 * k]
    return T


def image(k: int) -> np.ndarray:
    """(H, W, 3) uint8 BGR image of frame k: a flat colour that encodes k."""
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (10 + 20 * k, 100, 200 - 10 * k)
    return img


def tum_line(t: float, T: np.ndarray) -> str:
    """One TUM line of pose T at time t."""
    w, x, y, z = matrix_to_quat(T[:3, :3])
    return " ".join(f"{v:.9f}" for v in (t, *T[:3, 3], x, y, z, w)) + "\n"


def write_tum(path: Path, times: list[float], poses: list[np.ndarray]) -> Path:
    path.write_text("# timestamp tx ty tz qx qy qz qw\n"
                    + "".join(tum_line(t, T) for t, T in zip(times, poses)))
    return path


def image_folder(root: Path, names: list[str]) -> Path:
    """A folder with image k named names[k]."""
    root.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(names):
        assert cv2.imwrite(str(root / name), image(k))
    return root


def scannet_folder(root: Path, n: int, poses: dict[int, np.ndarray] | None = None) -> Path:
    """A ScanNet-like scene folder with n frames (pose files from ``poses``, default all)."""
    image_folder(root / "color", [f"{k}.jpg" for k in range(n)])
    (root / "pose").mkdir()
    (root / "intrinsic").mkdir()
    for k, T in (poses if poses is not None else {k: pose(k) for k in range(n)}).items():
        np.savetxt(root / "pose" / f"{k}.txt", T, fmt="%.9f")
    K4 = np.eye(4)
    K4[:3, :3] = K
    np.savetxt(root / "intrinsic" / "intrinsic_color.txt", K4)
    return root


def assert_pixels(frame: VideoFrame, k: int, tol: float = 0.0) -> None:
    rgb = frame.load()
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8
    expected = image(k)[..., ::-1].astype(float)
    assert np.abs(rgb.astype(float) - expected).mean() <= tol + 1.0


# --- the real ScanNet sample -----------------------------------------------------------------

@pytest.mark.skipif(not SCENE.is_dir(), reason=f"real ScanNet sample absent ({SCENE})")
def test_real_scannet_scene():
    frames = open_video(SCENE)
    assert [f.index for f in frames] == [0, 1, 2]
    K_file = np.loadtxt(SCENE / "intrinsic" / "intrinsic_color.txt")[:3, :3]
    for f in frames:
        np.testing.assert_array_equal(f.K, K_file)
        assert f.time is None and (f.width, f.height) == (1296, 968)
        np.testing.assert_allclose(f.camera_to_world,
                                   np.loadtxt(SCENE / "pose" / f"{f.index}.txt"))
        assert is_rotation(f.camera_to_world[:3, :3], 1e-4)
        rgb = f.load()
        assert rgb.shape == (968, 1296, 3) and rgb.dtype == np.uint8
    skeleton = frames_skeleton(frames, SCENE)
    assert [s["image"] for s in skeleton] == ["color/0.jpg", "color/1.jpg", "color/2.jpg"]
    doc = {"format": "vid2cad-detections", "version": 1, "frames": skeleton}
    assert len(parse_detections(doc).frames) == 3


@pytest.mark.skipif(not SCENE.is_dir(), reason=f"real ScanNet sample absent ({SCENE})")
def test_real_scannet_depth_intrinsics_on_colour_images_warn(caplog):
    with caplog.at_level("WARNING", logger="vid2cad_fg"):
        open_video(SCENE)
    assert "intrinsics" not in caplog.text
    with caplog.at_level("WARNING", logger="vid2cad_fg"):
        open_video(SCENE, intrinsics=SCENE / "intrinsic" / "intrinsic_depth.txt")
    assert "do not fit the 1296x968 images" in caplog.text and "intrinsic_depth" in caplog.text


# --- frame selection -------------------------------------------------------------------------

@pytest.mark.parametrize("count, n", [(100, 40), (41, 40), (1000, 40), (10, 3), (5, 2)])
def test_uniform_selection(count, n):
    chosen = select_frames(count, n)
    assert len(chosen) == n and chosen[0] == 0 and chosen[-1] == count - 1
    assert np.all(np.diff(chosen) > 0)
    gaps = np.diff(chosen)
    assert gaps.max() - gaps.min() <= 1


def test_selection_all_every_and_bad_values():
    assert select_frames(7, 40) == list(range(7))
    assert select_frames(7, 1) == [0]
    assert select_frames(10, 40, every=3) == [0, 3, 6, 9]
    assert select_frames(10, 2, every=4) == [0, 4, 8]             # every wins over frames
    for frames, every in ((0, 0), (-1, 0), (2.5, 0), (True, 0), (40, -1)):
        with pytest.raises(ConfigError, match="input."):
            select_frames(10, frames, every)


def test_selection_applies_to_an_image_folder(tmp_path):
    folder = image_folder(tmp_path / "img", [f"frame{k}.png" for k in range(10)])
    traj = write_tum(tmp_path / "traj.txt", [0.1 * k for k in range(10)],
                     [pose(k) for k in range(10)])
    frames = open_video(folder, traj, K_TEXT, frames=3)
    assert [f.index for f in frames] == [0, 5, 9]                 # 4.5 rounds up
    frames = open_video(folder, traj, K_TEXT, every=4)
    assert [f.index for f in frames] == [0, 4, 8]


# --- synthetic ScanNet folders ---------------------------------------------------------------

def test_scannet_folder(tmp_path):
    root = scannet_folder(tmp_path / "scene", 12)
    frames = open_video(root, frames=4)
    assert [f.index for f in frames] == [0, 4, 7, 11]
    for f in frames:
        np.testing.assert_allclose(f.K, K)
        np.testing.assert_allclose(f.camera_to_world, pose(f.index), atol=1e-8)
        assert_pixels(f, f.index, tol=3.0)                        # JPEG
    K2 = open_video(root, intrinsics="60,61,15,11", frames=1)[0].K
    np.testing.assert_allclose(K2, [[60, 0, 15], [0, 61, 11], [0, 0, 1]])


def test_scannet_mismatched_counts(tmp_path):
    root = scannet_folder(tmp_path / "scene", 4, {k: pose(k) for k in range(3)})
    with raises_naming(root / "pose", "4 images", "3 pose files"):
        open_video(root)


def test_scannet_missing_pose_of_a_selected_frame(tmp_path):
    root = scannet_folder(tmp_path / "scene", 4, {k: pose(k) for k in (0, 1, 2, 5)})
    with raises_naming(root / "pose" / "3.txt", "color/3.jpg", "selected frame"):
        open_video(root)
    assert [f.index for f in open_video(root, every=2)] == [0, 2]  # 3 not selected: fine


@pytest.mark.parametrize("bad", ["scaled", "inf"])
def test_scannet_bad_pose(tmp_path, bad):
    T = pose(1)
    if bad == "scaled":
        T[:3, :3] *= 1.2
    else:
        T[:] = -np.inf                                            # ScanNet's lost tracking
    root = scannet_folder(tmp_path / "scene", 3, {0: pose(0), 1: T, 2: pose(2)})
    with raises_naming(root / "pose" / "1.txt", "rigid"):
        open_video(root, strict_poses=True)
    assert [f.index for f in open_video(root, every=2)] == [0, 2]  # unselected: no error
    if bad == "scaled":                                           # corrupt: always an error
        with raises_naming(root / "pose" / "1.txt", "rigid"):
            open_video(root)


def test_scannet_non_finite_pose_is_skipped_with_a_warning(tmp_path, caplog):
    T = np.full((4, 4), -np.inf)                                  # ScanNet's lost tracking
    root = scannet_folder(tmp_path / "scene", 4, {0: pose(0), 1: T, 2: T, 3: pose(3)})
    with caplog.at_level("WARNING", logger="vid2cad_fg"):
        frames = open_video(root)
    assert [f.index for f in frames] == [0, 3]
    assert "skipped 2 selected frames with a non-finite pose" in caplog.text
    assert "1.txt, 2.txt" in caplog.text
    only_bad = scannet_folder(tmp_path / "bad", 2, {0: T, 1: T})
    with raises_naming(only_bad / "pose", "finite pose", "2 non-finite"):
        open_video(only_bad)


def test_intrinsics_of_another_image_size_are_warned_about(tmp_path, caplog):
    root = scannet_folder(tmp_path / "scene", 2)
    with caplog.at_level("WARNING", logger="vid2cad_fg"):
        open_video(root)
    assert "intrinsics" not in caplog.text                        # K fits 32x24
    with caplog.at_level("WARNING", logger="vid2cad_fg"):
        open_video(root, intrinsics="50,50,4,12")                 # cx far left
    assert "principal point (4.0, 12.0)" in caplog.text and "32x24" in caplog.text


def test_scannet_missing_intrinsics_and_extra_poses(tmp_path):
    root = scannet_folder(tmp_path / "scene", 2)
    with raises_naming(tmp_path / "traj.txt", "ScanNet"):
        open_video(root, poses=tmp_path / "traj.txt")
    (root / "intrinsic" / "intrinsic_color.txt").unlink()
    with raises_naming(root / "intrinsic" / "intrinsic_color.txt", "intrinsics source"):
        open_video(root)


# --- image folders with TUM poses ------------------------------------------------------------

def test_image_folder_with_timestamp_names_and_tum(tmp_path):
    times = [100.0 + 0.1 * k for k in range(6)]
    folder = image_folder(tmp_path / "rgb", [f"{t:.6f}.png" for t in times])
    traj = write_tum(tmp_path / "traj.txt", [t + 0.005 for t in times],
                     [pose(k) for k in range(6)])
    frames = open_video(folder, traj, K_TEXT)
    assert [f.index for f in frames] == list(range(6))
    for k, f in enumerate(frames):
        assert f.time == pytest.approx(times[k])
        np.testing.assert_allclose(f.K, K)
        np.testing.assert_allclose(f.camera_to_world, pose(k), atol=1e-8)
        assert (f.width, f.height) == (W, H)
        assert_pixels(f, k)                                       # PNG: exact


def test_image_folder_tum_missing_timestamp(tmp_path):
    times = [100.0 + 0.1 * k for k in range(6)]
    folder = image_folder(tmp_path / "rgb", [f"{t:.6f}.png" for t in times])
    keep = [0, 1, 2, 4, 5]                                         # no pose near image 3
    traj = write_tum(tmp_path / "traj.txt", [times[k] for k in keep], [pose(k) for k in keep])
    with raises_naming(traj, "100.300000.png", "within 0.02 s"):
        open_video(folder, traj, K_TEXT)
    assert len(open_video(folder, traj, K_TEXT, every=2)) == 3      # frames 0, 2, 4 are fine


def test_image_folder_in_order_natural_sort_and_count_mismatch(tmp_path):
    names = [f"img{k}.jpg" for k in range(12)]                   # img2 before img10
    folder = image_folder(tmp_path / "rgb", names)
    traj = write_tum(tmp_path / "traj.txt", [0.5 * k for k in range(12)],
                     [pose(k) for k in range(12)])
    frames = open_video(folder, traj, K_TEXT, frames=12)
    assert [Path(f.image_path).name for f in frames] == names
    assert [f.time for f in frames] == [0.5 * k for k in range(12)]
    np.testing.assert_allclose(frames[10].camera_to_world, pose(10), atol=1e-8)
    short = write_tum(tmp_path / "short.txt", [0.5 * k for k in range(11)],
                      [pose(k) for k in range(11)])
    with raises_naming(short, "12 images", "11 poses"):
        open_video(folder, short, K_TEXT)


def test_frame_numbers_with_a_unix_time_trajectory(tmp_path):
    """Images 0.png .. 5.png and a TUM file in Unix time: auto matches in order; time
    matching names the Unix time and the offset; --time-offset makes it work."""
    folder = image_folder(tmp_path / "rgb", [f"{k}.png" for k in range(6)])
    t0 = 1305031102.175304
    traj = write_tum(tmp_path / "traj.txt", [t0 + k for k in range(6)],
                     [pose(k) for k in range(6)])
    frames = open_video(folder, traj, K_TEXT)
    np.testing.assert_allclose(frames[4].camera_to_world, pose(4), atol=1e-8)
    with raises_naming(traj, "Unix time", "--time-offset 1305031102.175304",
                       "--match order"):
        open_video(folder, traj, K_TEXT, match="time")
    shifted = open_video(folder, traj, K_TEXT, match="time", time_offset=t0)
    assert shifted[2].time == pytest.approx(t0 + 2)
    np.testing.assert_allclose(shifted[2].camera_to_world, pose(2), atol=1e-8)
    with raises_naming(traj, "one pose per frame", "5 images", "6 poses"):
        open_video(image_folder(tmp_path / "seven", [f"{k}.png" for k in range(5)]), traj,
                   K_TEXT, match="order")


def test_match_order_overrides_timestamps(tmp_path):
    times = [100.0 + 0.1 * k for k in range(4)]
    folder = image_folder(tmp_path / "rgb", [f"{t:.6f}.png" for t in times])
    traj = write_tum(tmp_path / "traj.txt", [5.0 * k for k in range(4)],
                     [pose(k) for k in range(4)])
    frames = open_video(folder, traj, K_TEXT, match="order")
    np.testing.assert_allclose(frames[3].camera_to_world, pose(3), atol=1e-8)
    names = image_folder(tmp_path / "named", [f"img{k}.png" for k in range(4)])
    with raises_naming(traj, "not named by timestamps", "--match order"):
        open_video(names, traj, K_TEXT, match="time")
    with pytest.raises(ConfigError, match="input.match"):
        open_video(names, traj, K_TEXT, match="nearest")


def test_image_folder_unreadable_images(tmp_path):
    folder = image_folder(tmp_path / "rgb", [f"{k}.png" for k in range(3)])
    traj = write_tum(tmp_path / "traj.txt", [0.0, 1.0, 2.0], [pose(k) for k in range(3)])
    (folder / "2.png").write_bytes(b"not a png")
    frames = open_video(folder, traj, K_TEXT)
    with raises_naming(folder / "2.png", "image file"):
        frames[2].load()
    cv2.imwrite(str(folder / "2.png"), np.zeros((H + 2, W, 3), np.uint8))
    with raises_naming(folder / "2.png", f"{W}x{H}", f"{W}x{H + 2}"):
        frames[2].load()
    (folder / "0.png").write_bytes(b"")
    with raises_naming(folder / "0.png", "image file"):
        open_video(folder, traj, K_TEXT)


def test_missing_pose_and_intrinsics_sources(tmp_path):
    folder = image_folder(tmp_path / "rgb", ["0.png", "1.png"])
    traj = write_tum(tmp_path / "traj.txt", [0.0, 1.0], [pose(0), pose(1)])
    with raises_naming(folder, "poses", "TUM", "COLMAP"):
        open_video(folder, intrinsics=K_TEXT)
    with raises_naming(folder, "intrinsics", "fx,fy,cx,cy"):
        open_video(folder, traj)
    with raises_naming(tmp_path / "none.txt", "intrinsics"):
        open_video(folder, traj, tmp_path / "none.txt")


@pytest.mark.parametrize("what", ["missing", "empty dir", "text file", "single image"])
def test_unknown_input_kind(tmp_path, what):
    path = tmp_path / {"missing": "nope", "empty dir": "empty", "text file": "notes.txt",
                       "single image": "a.png"}[what]
    if what == "empty dir":
        path.mkdir()
    elif what == "text file":
        path.write_text("hello\n")
    elif what == "single image":
        cv2.imwrite(str(path), image(0))
    with raises_naming(path, "ScanNet scene folder"):
        open_video(path, tmp_path / "traj.txt", K_TEXT)


# --- COLMAP ----------------------------------------------------------------------------------

def colmap_model(folder: Path, names: list[str], poses: list[np.ndarray]) -> Path:
    """A COLMAP text model (one OPENCV camera) of images ``names`` with camera-to-world poses."""
    folder.mkdir(parents=True)
    (folder / "cameras.txt").write_text("# cams\n1 OPENCV 32 24 50 51 16 12 0.01 0 0 0\n")
    lines = ["# images"]
    for i, (name, T) in enumerate(zip(names, poses), 1):
        R, C = T[:3, :3], T[:3, 3]
        values = [i, *matrix_to_quat(R.T), *(-R.T @ C), 1]
        lines += [" ".join(f"{v:.12g}" for v in values) + f" {name}", "1.0 2.0 -1"]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    return folder


def test_image_folder_with_colmap(tmp_path):
    names = [f"f{k:03d}.png" for k in range(5)]
    folder = image_folder(tmp_path / "images", names)
    model = colmap_model(tmp_path / "sparse", names[::-1], [pose(k) for k in range(5)][::-1])
    frames = open_video(folder, model)
    assert [f.index for f in frames] == list(range(5))
    for k, f in enumerate(frames):
        np.testing.assert_allclose(f.K, K)
        np.testing.assert_allclose(f.camera_to_world, pose(k), atol=NUMERIC)
        assert (f.width, f.height, f.time) == (W, H, None)
        assert_pixels(f, k)
    K2 = open_video(folder, model, "60,61,15,11", frames=1)[0].K
    assert K2[0, 0] == 60


def test_colmap_missing_registration(tmp_path):
    names = [f"f{k:03d}.png" for k in range(5)]
    folder = image_folder(tmp_path / "images", names)
    model = colmap_model(tmp_path / "sparse", names[:4], [pose(k) for k in range(4)])
    with raises_naming(model / "images.txt", "f004.png"):
        open_video(folder, model)
    assert [f.index for f in open_video(folder, model, every=3)] == [0, 3]


# --- video files -----------------------------------------------------------------------------

FPS = 10.0


def write_video(path: Path, n: int) -> Path:
    """An MJPG .avi of n frames; skips the test when no writer works offline."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (W, H))
    if not writer.isOpened():
        pytest.skip("OpenCV has no working MJPG .avi writer here")
    for k in range(n):
        writer.write(image(k))
    writer.release()
    cap = cv2.VideoCapture(str(path))
    ok = cap.isOpened() and cap.read()[0]
    cap.release()
    if not ok:
        pytest.skip("OpenCV cannot read back the MJPG .avi it wrote")
    return path


def test_video_with_tum(tmp_path):
    video = write_video(tmp_path / "clip.avi", 9)
    traj = write_tum(tmp_path / "traj.txt", [k / FPS for k in range(9)],
                     [pose(k) for k in range(9)])
    frames = open_video(video, traj, K_TEXT, frames=3)
    assert [f.index for f in frames] == [0, 4, 8]
    assert [f.time for f in frames] == pytest.approx([0.0, 0.4, 0.8])
    for f in reversed(frames):                                   # any order, from the cache
        assert f.image_path is None and (f.width, f.height) == (W, H)
        np.testing.assert_allclose(f.camera_to_world, pose(f.index), atol=1e-8)
        assert_pixels(f, f.index, tol=4.0)
    assert_pixels(frames[1], 4, tol=4.0)                          # loads twice
    every = open_video(video, traj, K_TEXT, every=2)
    assert [f.index for f in every] == [0, 2, 4, 6, 8]
    for f in [*every, every[1]]:                                  # forward cursor, then seek
        assert_pixels(f, f.index, tol=4.0)
    skeleton = frames_skeleton(frames, tmp_path)
    assert "image" not in skeleton[0] and skeleton[1]["time"] == pytest.approx(0.4)


def test_video_errors(tmp_path):
    video = write_video(tmp_path / "clip.avi", 9)
    traj = write_tum(tmp_path / "traj.txt", [k / FPS for k in range(8)],
                     [pose(k) for k in range(8)])
    with raises_naming(traj, "video frame 8"):
        open_video(video, traj, K_TEXT)
    model = colmap_model(tmp_path / "sparse", ["a.png"], [pose(0)])
    with raises_naming(model, "TUM trajectory file for a video"):
        open_video(video, model, K_TEXT)
    with raises_naming(video, "intrinsics"):
        open_video(video, traj)


# --- detections.json skeleton ----------------------------------------------------------------

def test_frames_skeleton_is_valid_detections_json(tmp_path):
    times = [3.0, 3.5]
    folder = image_folder(tmp_path / "run" / "rgb", [f"{t}.png" for t in times])
    traj = write_tum(tmp_path / "traj.txt", times, [pose(0), pose(1)])
    frames = open_video(folder, traj, K_TEXT)
    skeleton = frames_skeleton(frames, tmp_path / "run")
    assert skeleton[1] == {
        "index": 1, "time": 3.5, "image": "rgb/3.5.png", "width": W, "height": H,
        "K": K.tolist(), "camera_to_world": frames[1].camera_to_world.tolist(),
        "detections": []}
    outside = frames_skeleton(frames, tmp_path / "elsewhere")
    assert outside[0]["image"] == (folder / "3.0.png").resolve().as_posix()
    doc = {"format": "vid2cad-detections", "version": 1, "frames": skeleton}
    parsed = parse_detections(doc, base_dir=tmp_path / "run")
    np.testing.assert_allclose(parsed.frames[1].camera.camera_to_world, pose(1), atol=1e-8)
