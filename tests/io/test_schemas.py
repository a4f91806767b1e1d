"""The published JSON Schemas (draft 2020-12) agree with the parsers on good and bad files."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

import vid2cad_fg.schemas
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.io import parse_detections, parse_scene

from .test_detections import FORMATS_EXAMPLE, good_doc
from .test_scene import alignments_doc, scene_doc

jsonschema = pytest.importorskip("jsonschema")

SCHEMA_DIR = Path(vid2cad_fg.schemas.__file__).parent


def schema(name: str) -> dict:
    return json.loads((SCHEMA_DIR / f"{name}.schema.json").read_text())


def validator(name: str):
    return jsonschema.Draft202012Validator(schema(name))


@pytest.mark.parametrize("name", ["detections", "alignments", "scene"])
def test_schema_is_valid_draft_2020_12(name: str) -> None:
    s = schema(name)
    assert s["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    jsonschema.Draft202012Validator.check_schema(s)


def test_good_detections_validate() -> None:
    v = validator("detections")
    v.validate(good_doc())
    v.validate(json.loads(FORMATS_EXAMPLE))
    doc = good_doc()
    doc["frames"][0]["detections"][0]["mask"] = {"size": [968, 1296], "counts": "abc"}
    doc["frames"][0]["extension_key"] = {"anything": True}  # new optional keys are allowed
    v.validate(doc)


def test_good_scenes_validate() -> None:
    validator("alignments").validate(alignments_doc())
    validator("scene").validate(scene_doc())
    gt = alignments_doc()
    gt["format"] = "vid2cad-scene"
    for obj in gt["objects"]:
        del obj["score"]
    validator("scene").validate(gt)  # a prediction file is a GT file once scores are dropped


def _frame0(doc: dict) -> dict:
    return doc["frames"][0]


def _det0(doc: dict) -> dict:
    return doc["frames"][0]["detections"][0]


BAD_DETECTIONS = [
    ("format", lambda d: d.update(format="vid2cad-scene")),
    ("version", lambda d: d.update(version=2)),
    ("boxes", lambda d: d.update(boxes="visible")),
    ("frames-empty", lambda d: d.update(frames=[])),
    ("frames-missing", lambda d: d.pop("frames")),
    ("K-missing", lambda d: _frame0(d).pop("K")),
    ("K-last-row", lambda d: _frame0(d).update(K=[[5, 0, 1], [0, 5, 1], [0, 0, 2]])),
    ("K-focal", lambda d: _frame0(d).update(K=[[-5, 0, 1], [0, 5, 1], [0, 0, 1]])),
    ("width-zero", lambda d: _frame0(d).update(width=0)),
    ("width-float", lambda d: _frame0(d).update(width=12.5)),
    ("width-1px", lambda d: _frame0(d).update(width=1)),
    ("height-huge", lambda d: _frame0(d).update(height=10**6)),
    ("index-huge", lambda d: _frame0(d).update(index=2**64)),
    ("pose-both", lambda d: _frame0(d).update(world_to_camera=np.eye(4).tolist())),
    ("pose-neither", lambda d: _frame0(d).pop("camera_to_world")),
    ("pose-last-row", lambda d: _frame0(d).update(
        camera_to_world=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]])),
    ("score", lambda d: _det0(d).update(score=1.5)),
    ("score-bool", lambda d: _det0(d).update(score=True)),
    ("class-missing", lambda d: _det0(d).pop("class")),
    ("box-3", lambda d: _det0(d).update(box=[1, 2, 3])),
    ("center-3", lambda d: _det0(d).update(center=[1, 2, 3])),
    ("rotation-5", lambda d: _det0(d).update(rotation=[1, 0, 0, 0, 0])),
    ("rotation-big", lambda d: _det0(d).update(rotation=[2, 0, 0, 0])),
    ("scale-negative", lambda d: _det0(d).update(scale=[1, -1, 1])),
    ("track-bool", lambda d: _det0(d).update(track_id=True)),
    ("cad-symmetry", lambda d: d["cad_models"][0].update(symmetry="rot3")),
    ("cad-id-missing", lambda d: d["cad_models"][0].pop("id")),
]


@pytest.mark.parametrize("mutate", [b[1] for b in BAD_DETECTIONS],
                         ids=[b[0] for b in BAD_DETECTIONS])
def test_bad_detections_rejected_by_schema_and_parser(tmp_path: Path, mutate) -> None:
    doc = copy.deepcopy(good_doc())
    mutate(doc)
    assert not validator("detections").is_valid(doc)
    (tmp_path / "cads").mkdir()
    (tmp_path / "cads" / "chair.obj").write_text("v 0 0 0\n")
    with pytest.raises(InputError):
        parse_detections(doc, "d.json", base_dir=tmp_path)


def _obj0(doc: dict) -> dict:
    return doc["objects"][0]


BAD_ALIGNMENTS = [
    ("format", lambda d: d.update(format="vid2cad-detections")),
    ("objects-missing", lambda d: d.pop("objects")),
    ("t-missing", lambda d: _obj0(d).pop("t")),
    ("t-short", lambda d: _obj0(d).update(t=[1, 2])),
    ("q-len5", lambda d: _obj0(d).update(q=[1, 0, 0, 0, 0])),
    ("q-big", lambda d: _obj0(d).update(q=[3, 0, 0, 0])),
    ("s-negative", lambda d: _obj0(d).update(s=[1, -2, 1])),
    ("score", lambda d: _obj0(d).update(score=-0.5)),
    ("symmetry", lambda d: _obj0(d).update(symmetry="mirror")),
    ("id-bool", lambda d: _obj0(d).update(id=False)),
]


@pytest.mark.parametrize("mutate", [b[1] for b in BAD_ALIGNMENTS],
                         ids=[b[0] for b in BAD_ALIGNMENTS])
def test_bad_alignments_rejected_by_schema_and_parser(mutate) -> None:
    doc = copy.deepcopy(alignments_doc())
    mutate(doc)
    assert not validator("alignments").is_valid(doc)
    with pytest.raises(InputError):
        parse_scene(doc, "a.json")


def test_scene_schema_rejects_bad_objects() -> None:
    v = validator("scene")
    for mutate in (lambda d: d.update(format="vid2cad-alignments"),
                   lambda d: _obj0(d).pop("class"),
                   lambda d: _obj0(d).update(s=[0, 1, 1])):
        doc = copy.deepcopy(scene_doc())
        mutate(doc)
        assert not v.is_valid(doc)


def _solved(score: float) -> dict:
    """alignments.json (JSON types) of a solve of :func:`good_doc`'s detections, each at
    ``score``, without its CAD library."""
    from vid2cad_fg import solve
    from vid2cad_fg.io.json_io import dumps

    doc = good_doc()
    doc.pop("cad_models")
    for frame in doc["frames"]:
        for det in frame["detections"]:
            det["score"] = score
            det.pop("cad_id", None)
    return json.loads(dumps(solve(doc, {"solver": {"workers": 1}}).to_json()))


def test_solver_output_with_config_solver_and_dropped_validates() -> None:
    v = validator("alignments")
    for score in (0.9, 0.1):                           # 0.1: below track.score_threshold
        doc = _solved(score)
        assert {"config", "solver", "dropped"} <= set(doc)
        v.validate(doc)
    assert doc["dropped"] and doc["dropped"][0]["reason"] == "below-score-threshold"


BAD_DROPPED = [
    ("dropped-object", lambda d: d.update(dropped={"stage": "track"})),
    ("stage", lambda d: d["dropped"][0].update(stage="solve")),
    ("reason", lambda d: d["dropped"][0].update(reason="unlucky")),
    ("reason-missing", lambda d: d["dropped"][0].pop("reason")),
    ("frames-str", lambda d: d["dropped"][0].update(frames="1-3")),
    ("n-zero", lambda d: d["dropped"][0].update(n_detections=0)),
    ("mean-score", lambda d: d["dropped"][0].update(mean_score=1.5)),
    ("solver-seconds", lambda d: d.update(solver={"seconds": -1})),
    ("config-list", lambda d: d.update(config=[])),
]


@pytest.mark.parametrize("mutate", [b[1] for b in BAD_DROPPED], ids=[b[0] for b in BAD_DROPPED])
def test_bad_optional_keys_rejected_by_schema(mutate) -> None:
    doc = alignments_doc()
    doc.update(config={}, solver={"seconds": 0.5},
               dropped=[{"stage": "track", "reason": "too-short", "class": "chair",
                         "n_detections": 1, "frames": [3], "mean_score": 0.5}])
    v = validator("alignments")
    v.validate(doc)
    mutate(doc)
    assert not v.is_valid(doc)


def test_schema_reason_codes_are_the_diagnosed_ones() -> None:
    from vid2cad_fg.diagnose import DROP_REASONS

    reasons = schema("alignments")["$defs"]["dropRecord"]["properties"]["reason"]["enum"]
    assert sorted(reasons) == sorted(DROP_REASONS)
