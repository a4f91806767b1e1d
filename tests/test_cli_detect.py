"""``vid2cad-fg detect`` and ``run`` on a small ScanNet-layout folder, as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
onnx_models = pytest.importorskip("tests.detect.onnx_models")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], cwd=cwd, check=False,
                          capture_output=True, text=True)


@pytest.fixture
def scene(tmp_path) -> Path:
    """A 4-frame ScanNet-layout folder (color/, pose/, intrinsic/) and a constant model."""
    root = tmp_path / "scene"
    for sub in ("color", "pose", "intrinsic"):
        (root / sub).mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(4):
        cv2.imwrite(str(root / "color" / f"{i}.jpg"), rng.integers(0, 255, (120, 160, 3),
                                                                   dtype=np.uint8))
        T = np.eye(4)
        T[:3, 3] = [0.3 * i, 0.0, 0.0]
        np.savetxt(root / "pose" / f"{i}.txt", T)
    K = np.eye(4)
    K[:3, :3] = [[150, 0, 80], [0, 150, 60], [0, 0, 1]]
    np.savetxt(root / "intrinsic" / "intrinsic_color.txt", K)
    onnx_models.save(onnx_models.make_model(), tmp_path / "model.onnx")
    return root


def test_detect_writes_a_valid_detections_file(scene, tmp_path):
    out = run("detect", "scene", "-o", "out/d.json", "--model", "model.onnx", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "out/d.json").read_text())
    assert doc["format"] == "vid2cad-detections" and len(doc["frames"]) == 4
    assert all(f["detections"] for f in doc["frames"])
    # image paths are relative to the output file and point at the real images
    assert (tmp_path / "out" / doc["frames"][0]["image"]).resolve() == \
        (scene / "color" / "0.jpg").resolve()
    from vid2cad_fg.io import load_detections

    assert len(load_detections(tmp_path / "out/d.json").frames) == 4


def test_frame_selection(scene, tmp_path):
    out = run("detect", "scene", "-o", "d.json", "--model", "model.onnx", "--every", "2",
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert [f["index"] for f in json.loads((tmp_path / "d.json").read_text())["frames"]] == [0, 2]


def test_run_detects_solves_and_evaluates(scene, tmp_path):
    gt = {"format": "vid2cad-scene", "version": 1, "objects": [
        {"class": "chair", "t": [0, 0, 3], "q": [1, 0, 0, 0], "s": [1, 1, 1]}]}
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    # the constant model's boxes move with the camera: the tracker's 3D static check would
    # (rightly) drop them, so track in 2D here
    out = run("run", "scene", "-o", "res", "--model", "model.onnx", "--gt", "gt.json",
              "--set", "track.use_3d=false", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    for name in ("detections.json", "alignments.json", "eval.json"):
        assert (tmp_path / "res" / name).is_file()
    assert "class avg" in out.stdout
    assert json.loads((tmp_path / "res/alignments.json").read_text())["objects"]


def test_missing_pose_is_one_line(scene, tmp_path):
    (scene / "pose" / "2.txt").unlink()
    out = run("detect", "scene", "-o", "d.json", "--model", "model.onnx", cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.stderr and "pose" in out.stderr
    assert not (tmp_path / "d.json").exists()


def test_bad_model_is_one_line(scene, tmp_path):
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    out = run("detect", "scene", "-o", "d.json", "--model", "junk.onnx", cwd=tmp_path)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "junk.onnx" in out.stderr and not (tmp_path / "d.json").exists()


def test_a_bad_cads_file_is_a_one_line_error(scene, tmp_path):
    (tmp_path / "cads.json").write_text("[1]")
    out = run("detect", "scene", "-o", "out/d.json", "--model", "model.onnx", "--cads",
              "cads.json", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert "cads.json: [0]: expected a cad_models entry object" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()
