"""Finding the videos of a batch input."""

from __future__ import annotations

import json

import pytest

from vid2cad_fg.batch.jobs import DETECTIONS, SCENE, detection_cad_files, discover
from vid2cad_fg.core.errors import InputError


def _detections(folder, cads=()):
    folder.mkdir(parents=True, exist_ok=True)
    doc = {"format": "vid2cad-detections", "version": 1, "frames": [],
           "cad_models": [{"id": c, "class": "chair", "path": c} for c in cads]}
    (folder / "detections.json").write_text(json.dumps(doc))
    return folder


def _scene(folder):
    for sub in ("color", "pose", "intrinsic"):
        (folder / sub).mkdir(parents=True)
    return folder


def test_folder_of_videos(tmp_path):
    _detections(tmp_path / "b")
    _detections(tmp_path / "a")
    _scene(tmp_path / "scene0000_00")
    (tmp_path / "notes").mkdir()
    (tmp_path / ".hidden").mkdir()
    plan = discover(tmp_path)
    assert [(j.name, j.kind) for j in plan.jobs] == [
        ("a", DETECTIONS), ("b", DETECTIONS), ("scene0000_00", SCENE)]
    assert plan.jobs[0].path == (tmp_path / "a" / "detections.json").resolve()
    assert plan.jobs[2].path == (tmp_path / "scene0000_00").resolve()
    assert plan.ignored == ["notes"] and plan.missing == []


def test_list_file(tmp_path):
    _detections(tmp_path / "data" / "x")
    _detections(tmp_path / "data" / "y")
    (tmp_path / "data" / "y" / "detections.json").rename(tmp_path / "data" / "y" / "zed.json")
    (tmp_path / "list.txt").write_text("# my videos\ndata/x\n\n data/y/zed.json  # a file\n"
                                       "data/gone\n")
    plan = discover(tmp_path / "list.txt")
    assert [(j.name, j.kind) for j in plan.jobs] == [("x", DETECTIONS), ("zed", DETECTIONS)]
    assert len(plan.missing) == 1
    name, error = plan.missing[0]
    assert name == "gone" and "no such file or directory" in error and "\n" not in error


@pytest.mark.parametrize("case, message", [
    ("missing", "no such file or directory"),
    ("empty", "none found"),
    ("duplicate", "'x' twice"),
])
def test_bad_inputs(tmp_path, case, message):
    source = tmp_path / "in"
    if case == "empty":
        source.mkdir()
    if case == "duplicate":
        _detections(tmp_path / "a" / "x")
        _detections(tmp_path / "b" / "x")
        source = tmp_path / "list.txt"
        source.write_text("a/x\nb/x\n")
    with pytest.raises(InputError, match=message):
        discover(source)


def test_cad_files_of_a_detections_file(tmp_path):
    folder = _detections(tmp_path / "v", cads=["m.obj", "gone.obj"])
    (folder / "m.obj").write_text("v 0 0 0\n")
    assert detection_cad_files(folder / "detections.json") == [("m.obj", folder / "m.obj")]
    (folder / "detections.json").write_text("{not json")
    assert detection_cad_files(folder / "detections.json") == []
