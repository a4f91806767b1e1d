"""The command line as a user runs it: a subprocess in a temporary folder."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


@pytest.fixture
def video(noisy_video) -> tuple[Path, dict]:
    """The session's noisy simulated video (tests/conftest.py): (folder, detections doc)."""
    return noisy_video.folder, noisy_video.det


def test_help_lists_commands(tmp_path):
    out = run("--help", cwd=tmp_path)
    assert out.returncode == 0
    for command in ("solve", "eval", "synth"):
        assert command in out.stdout


def test_solve_then_eval(video, tmp_path):
    folder, det = video
    out = run("solve", str(folder / "detections.json"), "-o", "al.json",
              "--set", "solver.max_iterations=50", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote" in out.stdout and "al.json" in out.stdout
    doc = json.loads((tmp_path / "al.json").read_text())
    assert doc["format"] == "vid2cad-alignments" and doc["version"] == 1
    tracks = {d["track_id"] for f in det["frames"] for d in f["detections"]}
    assert len(doc["objects"]) == len(tracks)
    assert doc["config"]["solver"]["max_iterations"] == 50          # resolved config embedded
    for obj in doc["objects"]:
        assert obj["status"] == "converged"
        assert np.isclose(np.linalg.norm(obj["q"]), 1.0) and min(obj["s"]) > 0
    ev = run("eval", "--gt", str(folder / "scene.json"), "--pred", "al.json", "--json", "ev.json",
             cwd=tmp_path)
    assert ev.returncode == 0, ev.stderr
    assert "class avg" in ev.stdout
    result = json.loads((tmp_path / "ev.json").read_text())
    assert 0.0 <= result["class_average"] <= 1.0
    assert result["global_average"] >= 0.75   # 4 objects, mild noise: at most one miss


def test_default_output_name(video, tmp_path):
    folder, _ = video
    out = run("solve", str(folder / "detections.json"), "--quiet", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout == ""
    assert (tmp_path / "alignments.json").is_file()


def _with_solver_config(folder: Path, det: dict, tmp_path: Path, value) -> str:
    doc = copy.deepcopy(det)
    doc["solver_config"] = value
    for cad in doc["cad_models"]:
        cad["path"] = str(folder / cad["path"])
    (tmp_path / "d.json").write_text(json.dumps(doc))
    return "d.json"


def test_detector_solver_config_applies_under_the_users(video, tmp_path):
    folder, det = video
    name = _with_solver_config(folder, det, tmp_path, {"weights": {"sb": 2.5, "R": 4.0}})
    out = run("solve", name, "-o", "a.json", "--set", "weights.R=0.5", "--cad-root",
              str(folder), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "applying the detector's solver_config" in out.stderr
    weights = json.loads((tmp_path / "a.json").read_text())["config"]["weights"]
    assert weights["sb"] == 2.5 and weights["R"] == 0.5           # --set wins
    name = _with_solver_config(folder, det, tmp_path, {"weights": {"zz": 1}})
    out = run("solve", name, "-o", "b.json", "--cad-root", str(folder), cwd=tmp_path)
    assert out.returncode == 2 and not (tmp_path / "b.json").exists()
    assert "d.json: solver_config: expected configuration overrides" in out.stderr
    assert "unknown config key 'weights.zz'" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_covariance_flag(video, tmp_path):
    folder, _ = video
    out = run("solve", str(folder / "detections.json"), "-o", "c.json", "--covariance",
              "--quiet", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    obj = json.loads((tmp_path / "c.json").read_text())["objects"][0]
    assert np.asarray(obj["covariance"]).shape == (9, 9)


def test_eval_dirs_sums_counts(video, tmp_path):
    folder, _ = video
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    for name in ("a", "b"):
        (tmp_path / "gt" / f"{name}.json").write_text((folder / "scene.json").read_text())
    assert run("solve", str(folder / "detections.json"), "-o", "pred/a.json", "--quiet",
               cwd=tmp_path).returncode == 0
    out = run("eval", "--gt-dir", "gt", "--pred-dir", "pred", "--json", "agg.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    agg = json.loads((tmp_path / "agg.json").read_text())
    n_gt = sum(c["n_gt"] for c in agg["per_class"].values())
    n_objects = len(json.loads((folder / "scene.json").read_text())["objects"])
    assert n_objects > 1 and n_gt == 2 * n_objects      # two scenes, b has no prediction
    assert agg["global_average"] <= 0.5


def test_synth_command_is_deterministic(tmp_path):
    for name in ("x", "y"):
        assert run("synth", "--out", name, "--seed", "7", cwd=tmp_path).returncode == 0
    assert (tmp_path / "x/detections.json").read_text() == \
        (tmp_path / "y/detections.json").read_text()


def _drop_tracks(doc):
    for frame in doc["frames"]:
        for det in frame["detections"]:
            del det["track_id"]


def _bad_config(tmp: Path) -> list[str]:
    (tmp / "bad.yaml").write_text("solver:\n  no_such_key: 1\n")
    return ["--config", "bad.yaml"]


@pytest.mark.parametrize("edit, args, message", [
    (_drop_tracks, ["--association", "given"], "track_id"),
    (None, ["--set", "solver.max_iterations=abc"], "solver.max_iterations"),
    (None, ["--set", "nope=1"], "unknown config key 'nope'"),
    (None, "bad-config", "unknown config key 'solver.no_such_key'"),
])
def test_bad_usage_is_one_line(video, tmp_path, edit, args, message):
    folder, det = video
    doc = copy.deepcopy(det)
    if edit:
        edit(doc)
    for cad in doc["cad_models"]:
        cad["path"] = str(folder / cad["path"])
    (tmp_path / "d.json").write_text(json.dumps(doc))
    extra = _bad_config(tmp_path) if args == "bad-config" else args
    out = run("solve", "d.json", "-o", "out.json", "--cad-root", str(folder), *extra,
              cwd=tmp_path)
    assert out.returncode == 2
    assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "out.json").exists()
