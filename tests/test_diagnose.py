"""Diagnostics: drop records, summaries and the warnings about likely-wrong input."""

from __future__ import annotations

import copy
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vid2cad_fg
from vid2cad_fg.core.geometry import rigid_inverse
from vid2cad_fg.diagnose import (
    DROP_REASONS,
    class_summary,
    describe_degenerate,
    describe_drop,
    detection_summary,
    poses_look_inverted,
    solve_warnings,
)
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.simulate import synth_video


def one_detection_doc(score: float = 0.4) -> dict:
    """Five frames of a static camera, one chair detection in frame 2."""
    K = [[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]
    frames = [{"index": k, "width": 640, "height": 480, "K": K,
               "camera_to_world": np.eye(4).tolist(), "detections": []} for k in range(5)]
    frames[2]["detections"] = [{"class": "chair", "score": score, "box": [300, 200, 360, 300],
                                "scale": [0.5, 0.8, 0.5]}]
    return {"format": "vid2cad-detections", "version": 1, "frames": frames}


def inverted(doc: dict) -> dict:
    out = copy.deepcopy(doc)
    for f in out["frames"]:
        f["camera_to_world"] = rigid_inverse(np.array(f["camera_to_world"])).tolist()
    return out


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def _medium_det() -> dict:
    return synth_video(None, seed=0, n_objects=4, n_frames=40, profile="medium")[0]


@pytest.fixture
def medium_det(_medium_det: dict) -> dict:
    """A 4-object, 40-frame ``medium`` simulated video with procedural CADs (a fresh copy)."""
    return copy.deepcopy(_medium_det)


def test_one_detection_video_records_why_nothing_was_solved() -> None:
    result = vid2cad_fg.solve(one_detection_doc())
    assert result.objects == []
    assert result.dropped == [{"stage": "merge", "reason": "short-weak", "class": "chair",
                               "n_detections": 1, "frames": [2], "mean_score": 0.4}]
    text = describe_drop(result.dropped[0], result.config)
    assert "frame 2" in text and "merge.min_detections=3" in text
    assert result.to_json()["dropped"] == result.dropped
    assert class_summary([], result.dropped) == ["chair: 0 objects; dropped short-weak 1"]


def test_tracker_records_low_score_tracks() -> None:
    result = vid2cad_fg.solve(one_detection_doc(score=0.25))    # track.min_mean_score 0.3
    assert [(d["stage"], d["reason"]) for d in result.dropped] == [("track", "low-score")]
    strict = vid2cad_fg.solve(one_detection_doc(), {"track": {"min_length": 2}})
    assert [(d["stage"], d["reason"]) for d in strict.dropped] == [("track", "too-short")]


def test_detections_below_the_score_threshold_are_recorded_per_class() -> None:
    doc = one_detection_doc(score=0.1)                          # track.score_threshold 0.2
    doc["frames"][3]["detections"] = [
        {"class": "chair", "score": 0.15, "box": [300, 200, 360, 300]},
        {"class": "table", "score": 0.05, "box": [100, 100, 200, 200]},
        {"class": "table", "score": 0.5, "box": [400, 100, 500, 200]}]   # tracked, too short
    result = vid2cad_fg.solve(doc)
    assert result.objects == []
    below = [d for d in result.dropped if d["reason"] == "below-score-threshold"]
    assert below == [
        {"stage": "track", "reason": "below-score-threshold", "class": "chair",
         "n_detections": 2, "frames": [2, 3], "mean_score": 0.125},
        {"stage": "track", "reason": "below-score-threshold", "class": "table",
         "n_detections": 1, "frames": [3], "mean_score": 0.05}]
    assert describe_drop(below[0], result.config) == (
        "chair: 2 detections (frames 2, 3, mean score 0.12) dropped by the tracker: scores "
        "below track.score_threshold=0.2 (never tracked)")
    assert class_summary([], result.dropped)[0] == "chair: 0 objects; dropped " \
        "below-score-threshold 1"
    kept = vid2cad_fg.solve(one_detection_doc(score=0.1), {"track": {"score_threshold": 0.05}})
    assert all(d["reason"] != "below-score-threshold" for d in kept.dropped)


def test_every_drop_reason_is_described_and_documented() -> None:
    cfg = vid2cad_fg.solve(one_detection_doc()).config
    docs = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text()
    for reason in DROP_REASONS:
        record = {"stage": "track", "reason": reason, "class": "chair", "n_detections": 1,
                  "frames": [0], "mean_score": 0.5}
        assert not describe_drop(record, cfg).endswith(f": {reason}")   # has its own words
        assert f"`{reason}`" in docs


def test_cli_says_why_a_video_of_weak_detections_gives_nothing(tmp_path: Path) -> None:
    (tmp_path / "weak.json").write_text(json.dumps(one_detection_doc(score=0.1)))
    out = cli("solve", "weak.json", "-o", "al.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 0 objects" in out.stdout and "no object was solved:" in out.stdout
    assert "chair: 1 detection (frame 2, mean score 0.10) dropped by the tracker: scores " \
           "below track.score_threshold=0.2 (never tracked)" in out.stdout
    dropped = json.loads((tmp_path / "al.json").read_text())["dropped"]
    assert [d["reason"] for d in dropped] == ["below-score-threshold"]


def test_cad_library_without_meshes_names_the_input_not_a_flag() -> None:
    doc = one_detection_doc(score=0.9)
    doc["cad_models"] = [{"id": "c", "class": "chair"}]
    warnings = solve_warnings(parse_detections(doc), [])
    assert len(warnings) == 1 and "no mesh files" in warnings[0]
    assert "cad_models" in warnings[0] and "--" not in warnings[0]


def test_inverted_poses_are_told_apart(caplog, medium_det: dict) -> None:
    det = medium_det
    poses = [np.array(f["camera_to_world"]) for f in det["frames"]]
    assert not poses_look_inverted(poses)[0]
    assert poses_look_inverted([rigid_inverse(T) for T in poses])[0]
    assert not poses_look_inverted([rigid_inverse(T) for T in poses[:4]])[0]   # too few
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg"):
        vid2cad_fg.solve(det)
    assert "inverted" not in caplog.text
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg"):
        vid2cad_fg.solve(inverted(det))
    assert "camera poses look inverted" in caplog.text


def test_intrinsics_of_another_size_warn_on_solve(caplog) -> None:
    doc = one_detection_doc(score=0.9)
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg"):
        vid2cad_fg.solve(doc)
    assert "intrinsics" not in caplog.text
    for f in doc["frames"]:
        f["K"] = [[500.0, 0, 160], [0, 500, 120], [0, 0, 1]]   # K of a 320x240 camera
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg"):
        vid2cad_fg.solve(doc)
    assert "the intrinsics do not fit the 640x480 images: principal point (160.0" in caplog.text


def test_solve_accepts_a_set_a_dict_or_a_path(tmp_path: Path) -> None:
    doc = one_detection_doc(score=0.9)                     # 0.9 >= short_min_score: kept
    path = tmp_path / "d.json"
    path.write_text(json.dumps(doc))
    counts = {len(vid2cad_fg.solve(x).objects)
              for x in (doc, path, str(path), parse_detections(doc))}
    assert counts == {1}
    with pytest.raises(vid2cad_fg.InputError, match="a DetectionSet, a detections.json"):
        vid2cad_fg.solve([doc])
    saved = vid2cad_fg.solve(doc).save(tmp_path / "out" / "al.json")
    assert json.loads(saved.read_text())["format"] == "vid2cad-alignments"


def test_degenerate_objects_are_explained() -> None:
    result = vid2cad_fg.solve(one_detection_doc(score=0.9))
    assert [o["status"] for o in result.objects] == ["single-frame"]
    assert describe_degenerate(result.objects[0]) == \
        "0 chair: single-frame (seen in one frame: depth from its box and predicted scale only)"
    assert describe_degenerate({"id": 1, "class": "sofa", "status": "converged"}) is None


def test_detection_summary() -> None:
    lines = detection_summary(one_detection_doc())
    assert lines == ["chair: 1 detections in 1 of 5 frames, best score 0.40",
                     "4 of 5 frames without a detection"]


def test_cli_reports_drops_warnings_and_is_quiet_with_q(tmp_path: Path, medium_det: dict) -> None:
    (tmp_path / "one.json").write_text(json.dumps(one_detection_doc()))
    out = cli("solve", "one.json", "-o", "al.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 0 objects" in out.stdout and "no object was solved:" in out.stdout
    assert "chair: 1 detection (frame 2, mean score 0.40) dropped by fragment merging" \
        in out.stdout
    quiet = cli("solve", "one.json", "-o", "al.json", "-q", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
    (tmp_path / "inv.json").write_text(json.dumps(inverted(medium_det)))
    inv = cli("solve", "inv.json", "-o", "inv_al.json", cwd=tmp_path)
    assert inv.returncode == 0
    assert "vid2cad-fg: warning: the camera poses look inverted" in inv.stderr


def test_cli_eval_lists_misses_and_unmatched(tmp_path: Path) -> None:
    obj = {"class": "chair", "t": [0, 0, 0], "q": [1, 0, 0, 0], "s": [1, 1, 1]}
    gt = {"format": "vid2cad-scene", "version": 1,
          "objects": [obj, {**obj, "t": [3, 0, 0]}]}
    pred = {"format": "vid2cad-alignments", "version": 1,
            "objects": [{**obj, "id": 0, "t": [0.05, 0, 0]}, {**obj, "id": 1, "t": [3.5, 0, 0]},
                        {**obj, "id": 2, "class": "sofa"}]}
    (tmp_path / "gt.json").write_text(json.dumps(gt))
    (tmp_path / "p.json").write_text(json.dumps(pred))
    out = cli("eval", "--gt", "gt.json", "--pred", "p.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "missed: ground truth 1 (chair): nearest prediction off by t 0.50 m" in out.stdout
    assert "unmatched prediction 1 (chair)" in out.stdout
    assert "unmatched prediction 2 (sofa)" in out.stdout
    assert "unmatched prediction 0" not in out.stdout


def test_cli_config_by_name_and_run_flags(tmp_path: Path) -> None:
    (tmp_path / "one.json").write_text(json.dumps(one_detection_doc(score=0.9)))
    out = cli("solve", "one.json", "-o", "al.json", "--config", "paper", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    cfg = json.loads((tmp_path / "al.json").read_text())["config"]
    assert cfg["weights"]["t"] == 20.0                     # configs/paper.yaml
    bad = cli("solve", "one.json", "--config", "nonesuch", cwd=tmp_path)
    assert bad.returncode == 2 and "no packaged config of that name (default, paper)" \
        in bad.stderr
    example = Path(__file__).resolve().parents[1] / "examples" / "rendered_room"
    run = cli("run", str(example), "-o", "out", "--frames", "6", "--method", "single-frame",
              "--covariance", "-q", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    cfg = json.loads((tmp_path / "out" / "alignments.json").read_text())["config"]
    assert cfg["solver"]["method"] == "single-frame" and cfg["solver"]["covariance"]
    assert run.stdout == ""


def test_cli_detect_prints_detections_per_class(tmp_path: Path) -> None:
    example = Path(__file__).resolve().parents[1] / "examples" / "rendered_room"
    out = cli("detect", str(example), "--frames", "3", "-o", "d.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "d.json").read_text())
    classes = sorted({d["class"] for f in doc["frames"] for d in f["detections"]})
    assert classes
    for cls in classes:
        assert re.search(rf"^  {cls}: \d+ detections in \d of 3 frames, best score 0\.\d\d$",
                         out.stdout, flags=re.MULTILINE), out.stdout
    assert "frames without a detection" in out.stdout
    assert f"CAD library: {example / 'cad_models.json'}" in out.stderr
