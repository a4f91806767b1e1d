"""--gt-dir: the accuracy of a whole batch (batch/evaluate.py), tested directly."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vid2cad_fg.batch.evaluate import evaluate_batch, gt_path
from vid2cad_fg.io import load_scene

CHAIR = {"class": "chair", "t": [0, 0, 0], "q": [1, 0, 0, 0], "s": [1, 1, 1]}


def write(path: Path, kind: str, objects: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"format": f"vid2cad-{kind}", "version": 1, "objects": objects}))
    return path


def test_gt_path_prefers_name_json_then_scene_json(tmp_path: Path) -> None:
    assert gt_path(tmp_path, "v0") is None
    nested = write(tmp_path / "v0" / "scene.json", "scene", [CHAIR])
    assert gt_path(tmp_path, "v0") == nested
    flat = write(tmp_path / "v0.json", "scene", [CHAIR])
    assert gt_path(tmp_path, "v0") == flat
    (tmp_path / "v1").mkdir()                             # a folder is no ground truth
    assert gt_path(tmp_path, "v1") is None


def test_batch_accuracy_sums_scenes_and_lists_the_left_out(tmp_path: Path) -> None:
    gt, out = tmp_path / "gt", tmp_path / "out"
    write(gt / "v0.json", "scene", [CHAIR, {**CHAIR, "t": [2, 0, 0]}])
    write(gt / "v1" / "scene.json", "scene", [CHAIR])
    write(out / "v0" / "alignments.json", "alignments",
          [{**CHAIR, "t": [0.05, 0, 0], "score": 0.9}])   # one of two found
    write(out / "v2" / "alignments.json", "alignments", [CHAIR])   # no ground truth
    loaded = []

    def load_gt(path: Path):
        loaded.append(path.relative_to(gt).as_posix())
        return load_scene(path)

    total, doc = evaluate_batch(["v0", "v1", "v2"], out, gt, load_gt)
    assert loaded == ["v0.json", "v1/scene.json"]
    assert total.n_gt == {"chair": 3} and total.n_correct.get("chair", 0) == 1
    assert doc["scenes"] == ["v0", "v1"] and doc["no_gt"] == ["v2"]
    assert doc["no_prediction"] == ["v1"]                 # failed: all its objects missed
    assert doc["global_average"] == pytest.approx(1 / 3)
    assert [o.scene for o in total.objects] == ["v0", "v0", "v1"]


def test_a_batch_without_ground_truth_still_has_a_document(tmp_path: Path) -> None:
    total, doc = evaluate_batch(["v0"], tmp_path / "out", tmp_path / "gt")
    assert total.n_gt == {} and doc["scenes"] == [] and doc["no_gt"] == ["v0"]
    assert doc["no_prediction"] == []
    assert doc["global_average"] is None and doc["class_average"] is None
    assert doc["thresholds"] == {"t": 0.2, "r_deg": 20.0, "s": 0.2}
