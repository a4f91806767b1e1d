"""``overlay``, ``export`` and ``run --overlay`` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import trimesh

from tests.viz.scenes import F, H, W, footprint

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rendered_room"


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def scannet_folder(root: Path, n: int = 3) -> Path:
    """A ScanNet-layout folder of grey frames, every camera at the origin looking along +z."""
    for sub in ("color", "pose", "intrinsic"):
        (root / sub).mkdir(parents=True)
    for k in range(n):
        cv2.imwrite(str(root / "color" / f"{k}.png"), np.full((H, W, 3), 90, np.uint8))
        np.savetxt(root / "pose" / f"{k}.txt", np.eye(4))
    K = np.eye(4)
    K[:3, :3] = [[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]]
    np.savetxt(root / "intrinsic" / "intrinsic_color.txt", K)
    return root


def alignments(path: Path, t=(0.3, 0.0, 3.0)) -> Path:
    obj = {"id": 0, "class": "chair", "t": list(t), "q": [1, 0, 0, 0], "s": [1, 1, 1]}
    path.write_text(json.dumps({"format": "vid2cad-alignments", "version": 1,
                                "objects": [obj]}))
    return path


def test_overlay_writes_pngs_and_mp4(tmp_path: Path) -> None:
    scene = scannet_folder(tmp_path / "scene")
    al = alignments(tmp_path / "al.json")
    out = run("overlay", str(scene), str(al), "-o", "ov", "--video", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 3 images" in out.stdout and "canonical boxes" in out.stderr
    pngs = sorted((tmp_path / "ov").glob("*.png"))
    assert [p.name for p in pngs] == ["000000.png", "000001.png", "000002.png"]
    image = cv2.imread(str(pngs[1]))
    diff = np.any(image != 90, axis=2)
    x0, y0, x1, y1 = footprint([0.3, 0.0, 3.0])
    ys, xs = np.nonzero(diff)
    assert diff[int(y0) + 4:int(y1) - 4, int(x0) + 4:int(x1) - 4].all()
    assert xs.min() >= x0 - 3 and xs.max() <= x1 + 3 and ys.min() >= y0 - 3
    assert (tmp_path / "ov" / "overlay.mp4").stat().st_size > 0


def test_overlay_bad_alignments_is_one_line_and_no_output(tmp_path: Path) -> None:
    scene = scannet_folder(tmp_path / "scene")
    (tmp_path / "al.json").write_text('{"format": "vid2cad-alignments", "version": 1, '
                                      '"objects": [{"class": "chair", "t": [0, 0]}]}')
    out = run("overlay", str(scene), "al.json", "-o", "ov", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "al.json: objects[0]" in out.stderr
    assert not (tmp_path / "ov").exists()


def test_export_glb(tmp_path: Path) -> None:
    alignments(tmp_path / "al.json")
    gt = alignments(tmp_path / "gt.json", t=(0.0, 0.0, 2.0))
    out = run("export", "al.json", "--glb", "s.glb", "--gt", str(gt), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 1 objects, 1 ground-truth objects to s.glb" in out.stdout
    scene = trimesh.load(tmp_path / "s.glb")
    assert sorted(scene.graph.nodes_geometry) == ["0_chair", "gt_0_chair"]
    np.testing.assert_allclose(scene.graph["0_chair"][0][:3, 3], [0.3, 0.0, 3.0])
    bad = run("export", "missing.json", "--glb", "t.glb", cwd=tmp_path)
    assert bad.returncode == 2 and not (tmp_path / "t.glb").exists()


def test_run_overlay_on_the_example(tmp_path: Path) -> None:
    out = run("run", str(EXAMPLE), "-o", "out", "--frames", "8", "--overlay", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    pngs = sorted((tmp_path / "out" / "overlay").glob("*.png"))
    assert len(pngs) == 8 and "wrote 8 overlay images" in out.stdout
    objects = json.loads((tmp_path / "out" / "alignments.json").read_text())["objects"]
    frames = json.loads((tmp_path / "out" / "detections.json").read_text())["frames"]
    seen = {f for o in objects for f in o["frames"]}
    assert objects and seen
    for frame, png in zip(frames, pngs):
        original = cv2.imread(str(tmp_path / "out" / frame["image"]))
        drawn = cv2.imread(str(png))
        assert original.shape == drawn.shape
        if frame["index"] in seen:                    # a frame that observed an object
            assert np.mean(np.any(original != drawn, axis=2)) > 0.01


def test_overlay_skips_a_non_finite_pose_unless_strict(tmp_path: Path) -> None:
    scene = scannet_folder(tmp_path / "scene")
    np.savetxt(scene / "pose" / "1.txt", np.full((4, 4), -np.inf))
    al = alignments(tmp_path / "al.json")
    out = run("overlay", str(scene), str(al), "-o", "ov", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "skipped 1 selected frame with a non-finite pose" in out.stderr
    assert "1.txt" in out.stderr
    assert sorted(p.name for p in (tmp_path / "ov").glob("*.png")) == ["000000.png",
                                                                       "000002.png"]
    strict = run("overlay", str(scene), str(al), "-o", "ov2", "--strict-poses", cwd=tmp_path)
    assert strict.returncode == 2 and "1.txt" in strict.stderr
    assert not (tmp_path / "ov2").exists()
