"""Camera-frame per-image predictions -> detections.json -> the world pose back."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.core.geometry import matrix_to_quat, quat_to_matrix, rot_y
from vid2cad_fg.io import parse_detections
from vid2cad_fg.io.camera_frame import (
    CSV_REQUIRED,
    attach_cameras,
    load_camera_frame,
    to_detections,
)

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
H = 1.0 / (2.0 * math.sqrt(3.0))                 # the solver's canonical box half-extent
CORNERS = np.array([[x, y, z] for x in (-H, H) for y in (-H, H) for z in (-H, H)])
TRUTH = [  # class, cad_id, t (CAD origin in the world), yaw about the CAD's up, s
    ("chair", "03001627/aaa", np.array([1.0, 2.0, 0.45]), 30.0, np.array([0.6, 0.9, 0.6])),
    ("table", "04379243/bbb", np.array([2.2, 1.4, 0.40]), -70.0, np.array([1.4, 0.8, 0.9])),
]
R_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])     # CAD +y up -> world +z up


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world, OpenCV axes, world +z up."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def world_pose(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    _, _, t, yaw, s = TRUTH[k]
    return t, R_UP @ rot_y(math.radians(yaw)), s


def cameras(n: int = 8) -> list[np.ndarray]:
    target = np.array([1.6, 1.7, 0.4])
    return [look_at(target + np.array([3.0 * math.cos(a), 3.0 * math.sin(a), 1.2]), target)
            for a in np.linspace(-0.6, 0.6, n) + math.pi]


def predictions_doc() -> dict:
    """What a single-image network would output for every camera: camera-frame t, q, s."""
    frames = []
    for i, T_wc in enumerate(cameras()):
        T_cw = np.linalg.inv(T_wc)
        preds = []
        for k, (cls, cad, *_rest) in enumerate(TRUTH):
            t, R, s = world_pose(k)
            t_c, R_c = T_cw[:3, :3] @ t + T_cw[:3, 3], T_cw[:3, :3] @ R
            X = (CORNERS * s) @ R_c.T + t_c
            uv = (X @ K.T)[:, :2] / (X @ K.T)[:, 2:]
            preds.append({"class": cls, "score": 0.9, "cad_id": cad, "track_id": k,
                          "box": [*uv.min(0), *uv.max(0)], "t": t_c.tolist(),
                          "q": matrix_to_quat(R_c).tolist(), "s": s.tolist()})
        frames.append({"image": f"color/{10 * i}.jpg", "camera_to_world": T_wc.tolist(),
                       "predictions": preds})
    return {"format": "vid2cad-camera-frame", "version": 1, "scene": "synthetic",
            "boxes": "amodal", "width": 640, "height": 480, "K": K.tolist(), "frames": frames}


def triangulate(rays: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    A = sum(np.eye(3) - np.outer(d, d) for _, d in rays)
    b = sum((np.eye(3) - np.outer(d, d)) @ o for o, d in rays)
    return np.linalg.solve(A, b)


def check_world_poses_back(doc: dict) -> None:
    """Every detection gives the world rotation and scale; the centres triangulate to t."""
    ds = parse_detections(doc)
    assert len(ds.frames) == 8
    for k in range(len(TRUTH)):
        t, R, s = world_pose(k)
        rays = []
        for f in ds.frames:
            det = f.detections[k]
            R_wc = f.camera.camera_to_world[:3, :3]
            assert np.allclose(R_wc @ det.rotation, R, atol=NUMERIC)
            assert np.allclose(det.scale, s) and det.cad_id == TRUTH[k][1]
            d = R_wc @ np.linalg.solve(K, [*det.center, 1.0])
            rays.append((f.camera.center, d / np.linalg.norm(d)))
        assert np.allclose(triangulate(rays), t, atol=NUMERIC)


def test_json_round_trip(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps(predictions_doc()))
    preds = load_camera_frame(tmp_path / "p.json")
    attach_cameras(preds)
    doc = to_detections(preds)
    assert doc["scene"] == "synthetic" and doc["frames"][1]["image"] == "color/10.jpg"
    check_world_poses_back(doc)


def test_csv_with_a_pose_folder_and_intrinsics(tmp_path):
    src = predictions_doc()
    (tmp_path / "pose").mkdir()
    with (tmp_path / "p.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*CSV_REQUIRED, "cad_id", "track_id"])
        for i, f in enumerate(src["frames"]):
            np.savetxt(tmp_path / "pose" / f"{10 * i}.txt", np.array(f["camera_to_world"]))
            for p in f["predictions"]:
                w.writerow([10 * i, p["class"], p["score"], *p["box"], *p["t"], *p["q"],
                            *p["s"], p["cad_id"], p["track_id"]])
    preds = load_camera_frame(tmp_path / "p.csv")
    attach_cameras(preds, tmp_path / "pose", "500,500,320,240", (640, 480))
    doc = to_detections(preds)
    assert [f["index"] for f in doc["frames"]] == [10 * i for i in range(8)]
    check_world_poses_back(doc)


def test_cad_center_moves_the_projected_centre(tmp_path):
    doc = predictions_doc()
    doc["frames"] = doc["frames"][:1]
    p = doc["frames"][0]["predictions"][0]
    (tmp_path / "a.json").write_text(json.dumps(doc))
    p["cad_center"] = [0.0, 0.2, 0.0]
    (tmp_path / "b.json").write_text(json.dumps(doc))
    centres = []
    for name in ("a.json", "b.json"):
        preds = load_camera_frame(tmp_path / name)
        attach_cameras(preds)
        centres.append(np.array(to_detections(preds)["frames"][0]["detections"][0]["center"]))
    R_c, t_c = quat_to_matrix(p["q"]), np.array(p["t"])
    X = t_c + R_c @ (np.array(p["s"]) * [0, 0.2, 0])
    assert np.allclose(centres[1], (K @ X)[:2] / (K @ X)[2])
    assert np.linalg.norm(centres[1] - centres[0]) > 10


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def test_import_then_solve_recovers_the_world_poses(tmp_path):
    """The user's path: import camera-frame predictions, then the multi-view solve."""
    (tmp_path / "p.json").write_text(json.dumps(predictions_doc()))
    out = run("import", "camera-frame", "p.json", "-o", "det.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 16 detections in 8 frames to det.json" in out.stdout
    out = run("solve", "det.json", "-o", "al.json", "--association", "given", "--quiet",
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    objs = json.loads((tmp_path / "al.json").read_text())["objects"]
    assert len(objs) == 2
    for o in objs:
        t, R, s = world_pose(0 if o["class"] == "chair" else 1)
        assert np.linalg.norm(np.array(o["t"]) - t) < 0.02
        assert np.allclose(np.array(o["s"]), s, rtol=0.02)
        R_o = quat_to_matrix(o["q"])
        assert math.degrees(math.acos(np.clip((np.trace(R_o.T @ R) - 1) / 2, -1, 1))) < 1.0


@pytest.mark.parametrize("edit, path", [
    (lambda d: d.update(format="x"), "format"),
    (lambda d: d["frames"][2]["predictions"][1].update(box=[5, 0, 4, 9]),
     "frames[2].predictions[1].box"),
    (lambda d: d["frames"][0]["predictions"][0].update(score=2), "frames[0].predictions[0].score"),
    (lambda d: d["frames"][0]["predictions"][0].update(s=[1, 0, 1]), "frames[0].predictions[0].s"),
    (lambda d: d["frames"][0]["predictions"][0].update(t=[0, 0, -2]),
     "frames[0].predictions[0].t"),
    (lambda d: d["frames"][1].pop("camera_to_world"), "frames[1]"),
    (lambda d: d.pop("K"), "frames[0]"),
])
def test_bad_input_is_one_line(tmp_path, edit, path):
    doc = predictions_doc()
    edit(doc)
    (tmp_path / "p.json").write_text(json.dumps(doc))
    out = run("import", "camera-frame", "p.json", "-o", "det.json", cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "p.json" in lines[0] and f" {path}:" in lines[0], lines
    assert not (tmp_path / "det.json").exists()


def test_bad_csv_is_one_line(tmp_path):
    (tmp_path / "p.csv").write_text("frame,class\n0,chair\n")
    out = run("import", "camera-frame", "p.csv", cwd=tmp_path)
    assert out.returncode == 2 and "line 1" in out.stderr and "missing score" in out.stderr
    (tmp_path / "p.csv").write_text(",".join(CSV_REQUIRED) + "\n0,chair,0.5,1,1,2,2,0,0,x,"
                                    "1,0,0,0,1,1,1\n")
    out = run("import", "camera-frame", "p.csv", "--intrinsics", "1,1,1,1", cwd=tmp_path)
    assert out.returncode == 2 and "line 2.tz" in out.stderr
    assert not (tmp_path / "detections.json").exists()


def test_schema_agrees():
    jsonschema = pytest.importorskip("jsonschema")
    import vid2cad_fg.schemas

    path = Path(vid2cad_fg.schemas.__file__).parent / "camera_frame.schema.json"
    v = jsonschema.Draft202012Validator(json.loads(path.read_text()))
    v.validate(predictions_doc())
    doc = (Path(__file__).resolve().parents[2] / "docs" / "own_network.md").read_text()
    v.validate(json.loads(doc.split("```json\n", 1)[1].split("```", 1)[0]))
    bad = predictions_doc()
    bad["frames"][0]["predictions"][0]["s"] = [1, 0, 1]
    assert not v.is_valid(bad)
