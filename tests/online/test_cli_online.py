"""``vid2cad-fg solve --online`` and examples/slam_integration.py, run as processes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from vid2cad_fg.io import write_json_atomic

from .helpers import assert_close_objects, video

ROOT = Path(__file__).resolve().parents[2]


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], check=False, cwd=cwd, capture_output=True,
                          text=True)


def test_solve_online_writes_the_batch_alignments_and_the_latency(tmp_path):
    doc = video(tmp_path, seed=2, n_objects=4, n_frames=20)
    det = write_json_atomic(tmp_path / "detections.json", doc)
    on = _run(["-m", "vid2cad_fg", "solve", str(det), "--online", "-o", "online.json"],
              tmp_path)
    assert on.returncode == 0, on.stderr
    assert "online: 20 frames, per-frame latency median " in on.stdout
    assert " ms, p95 " in on.stdout
    batch = _run(["-m", "vid2cad_fg", "solve", str(det), "-o", "batch.json", "-q"], tmp_path)
    assert batch.returncode == 0, batch.stderr
    a = json.loads((tmp_path / "online.json").read_text())
    b = json.loads((tmp_path / "batch.json").read_text())
    assert a["objects"] and a["config"] == b["config"] and a["dropped"] == b["dropped"]
    assert a["solver"]["online"] and a["solver"]["seconds"] > 0      # the latency kept
    assert_close_objects(a["objects"], b["objects"], 1e-4, 1e-4)


def test_solve_online_names_a_bad_frame(tmp_path):
    doc = video(tmp_path, seed=2, n_objects=2, n_frames=6)
    doc["frames"][3]["index"] = doc["frames"][1]["index"]
    det = write_json_atomic(tmp_path / "detections.json", doc)
    out = _run(["-m", "vid2cad_fg", "solve", str(det), "--online", "-o", "x.json"], tmp_path)
    assert out.returncode == 2
    assert "frames[3].index" in out.stderr
    assert not (tmp_path / "x.json").exists()


def test_solve_online_refine_cameras_writes_the_cameras(tmp_path):
    doc = video(tmp_path, seed=2, n_objects=2, n_frames=6)
    det = write_json_atomic(tmp_path / "detections.json", doc)
    out = _run(["-m", "vid2cad_fg", "solve", str(det), "--online", "--refine-cameras", "-o",
                "x.json"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "refined 6 camera poses ('cameras' in x.json)" in out.stdout
    written = json.loads((tmp_path / "x.json").read_text())
    assert [c["frame"] for c in written["cameras"]] == [f["index"] for f in doc["frames"]]
    assert written["config"]["cameras"]["refine"] is True and written["objects"]
    for cam, frame in zip(written["cameras"], doc["frames"]):     # clean: exact poses kept
        assert np.abs(np.subtract(cam["camera_to_world"], frame["camera_to_world"])).max() < 1e-4


def test_the_slam_integration_example_runs(tmp_path):
    out = _run([str(ROOT / "examples" / "slam_integration.py"), "--frames", "16", "--out",
                str(tmp_path)], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "appears:" in out.stdout and "-- halfway" in out.stdout
    assert (tmp_path / "trajectory.txt").is_file()
    doc = json.loads((tmp_path / "alignments.json").read_text())
    assert doc["format"] == "vid2cad-alignments" and doc["objects"]
