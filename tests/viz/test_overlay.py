"""Overlays: pixels of a projected object change, and no others."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.viz.scenes import H, W, box_object, camera, footprint
from vid2cad_fg.core.errors import OutputError
from vid2cad_fg.core.types import Detection
from vid2cad_fg.viz.meshes import MeshLibrary, colour
from vid2cad_fg.viz.overlay import (
    OverlayFrame,
    Style,
    draw_frame,
    write_overlays,
    write_video,
)


def grey() -> np.ndarray:
    return np.full((H, W, 3), 90, np.uint8)


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels that differ."""
    return np.any(a != b, axis=2)


def inside(mask: np.ndarray, box, margin: float) -> bool:
    """Whether every True pixel of ``mask`` lies in ``box`` grown by ``margin`` pixels."""
    ys, xs = np.nonzero(mask)
    x0, y0, x1, y1 = box
    return bool(np.all((xs >= x0 - margin) & (xs <= x1 + margin)
                       & (ys >= y0 - margin) & (ys <= y1 + margin)))


@pytest.mark.parametrize("mode", ["silhouette", "wireframe"])
def test_only_the_projected_object_changes(mode: str) -> None:
    obj = box_object([0.4, -0.1, 3.0] if mode == "silhouette" else [0.0, 0.0, 3.0])
    img = grey()
    out = draw_frame(img, camera(), [obj], MeshLibrary(), Style(mode, labels=False))
    diff = changed(img, out)
    box = footprint(obj.t)
    assert inside(diff, box, margin=3)                     # nothing outside the object
    x0, y0, x1, y1 = (round(v) for v in box)
    if mode == "silhouette":
        core = diff[y0 + 3:y1 - 3, x0 + 3:x1 - 3]
        assert core.all()                                  # all of its inside is tinted
        cy, cx = (y0 + y1) // 2, (x0 + x1) // 2
        tint = out[cy, cx].astype(float)
        expected = 0.55 * 90 + 0.45 * np.array(colour(0))
        np.testing.assert_allclose(tint, expected, atol=1.5)
    else:
        assert diff[y0 - 1:y0 + 2, x0 + 5:x1 - 5].mean(axis=0).all()   # its top edge drawn
        assert not diff[H // 2 - 15:H // 2 + 15, W // 2 - 15:W // 2 + 15].any()  # inside: no


def test_object_behind_the_camera_draws_nothing() -> None:
    img = grey()
    out = draw_frame(img, camera(), [box_object([0.0, 0.0, -3.0])], MeshLibrary())
    assert not changed(img, out).any()


def test_nearer_object_is_drawn_on_top() -> None:
    """Silhouettes blend far to near, whatever the order of the objects."""
    far, near = box_object([0.0, 0.0, 6.0], oid=0), box_object([0.0, 0.0, 3.0], oid=1)
    outs = [draw_frame(grey(), camera(), order, MeshLibrary(), Style(labels=False))
            for order in ([far, near], [near, far])]
    np.testing.assert_array_equal(outs[0], outs[1])
    under = (0.55 * 90 + 0.45 * np.array(colour(0))).astype(np.uint8).astype(float)
    expected = 0.55 * under + 0.45 * np.array(colour(1))
    np.testing.assert_allclose(outs[0][H // 2, W // 2 + 5], expected, atol=1.5)


def test_label_boxes_and_gt() -> None:
    """The label is written at the projected centre, boxes and ground truth are drawn."""
    obj = box_object([0.0, 0.0, 3.0])
    plain = draw_frame(grey(), camera(), [obj], MeshLibrary(), Style(labels=False))
    labelled = draw_frame(grey(), camera(), [obj], MeshLibrary())
    assert changed(plain, labelled)[H // 2 - 3:H // 2 + 3, W // 2 - 10:W // 2 + 10].any()
    det = Detection("chair", 0.9, np.array([10.0, 10.0, 60.0, 50.0]), np.array([35.0, 30.0]))
    gt = box_object([-0.8, 0.0, 3.0], oid=5)
    out = draw_frame(grey(), camera(), [], MeshLibrary(), boxes=[det], gt=[gt])
    diff = changed(grey(), out)
    assert diff[10, 20:50].all()                         # the detection's top side
    assert inside(diff & (np.arange(W)[None, :] > 70), footprint(gt.t), margin=3)
    assert np.all(out[diff & (np.arange(W)[None, :] > 70)] >= 90)   # white-ish lines


def test_write_overlays_and_video(tmp_path) -> None:
    frames = [OverlayFrame(k, grey(), camera()) for k in (3, 12)]
    paths = write_overlays(frames, [box_object([0.0, 0.0, 3.0])], MeshLibrary(), tmp_path)
    assert [p.name for p in paths] == ["000003.png", "000012.png"]
    back = cv2.imread(str(paths[0]))[:, :, ::-1]
    assert back.shape == (H, W, 3) and changed(grey(), back).any()
    mp4 = write_video(paths, tmp_path / "overlay.mp4", fps=2)
    cap = cv2.VideoCapture(str(mp4))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 2
    cap.release()
    assert not list(tmp_path.glob(".*"))                 # no temporary file left


def _dead_pid() -> int:
    import subprocess
    import sys

    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              capture_output=True, text=True, check=True).stdout)


def test_overlay_temporary_files_are_per_process_and_cleaned_up(tmp_path) -> None:
    dead = _dead_pid()
    stale_png = tmp_path / f".000003.png.{dead}.0123456789ab.tmp"
    stale_mp4 = tmp_path / f".overlay.mp4.{dead}.0123456789ab.tmp.mp4"
    for p in (stale_png, stale_mp4):
        p.write_bytes(b"partial")                        # left by a killed overlay run
    frames = [OverlayFrame(k, grey(), camera()) for k in (3, 4, 5)]
    paths = write_overlays(frames, [box_object([0.0, 0.0, 3.0])], MeshLibrary(), tmp_path)
    assert not stale_png.exists()
    paths[1].write_bytes(b"not a png")                   # a frame that cannot be read back
    with pytest.raises(OutputError, match="000004.png"):
        write_video(paths, tmp_path / "overlay.mp4", fps=2)
    assert not (tmp_path / "overlay.mp4").exists() and not stale_mp4.exists()
    assert not list(tmp_path.glob(".*"))                 # the MP4's temporary file is gone
