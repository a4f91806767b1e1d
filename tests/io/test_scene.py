"""scene.json / alignments.json reading, validation and writing (FORMATS.md)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.geometry import matrix_to_quat, quat_to_matrix, rot_y
from vid2cad_fg.io import (
    ObjectPose,
    Scene,
    load_scene,
    parse_scene,
    read_json,
    scene_to_json,
    write_scene,
)

FILE = "scene_under_test.json"
CAD_ID = "03001627/2c03bcb2a133ce28bb6caad47eee6580"


def alignments_doc() -> dict:
    """The alignments example of FORMATS.md (q rounded to 2 decimals) plus a second object."""
    return {
        "format": "vid2cad-alignments", "version": 1, "scene": "scene0470_00",
        "objects": [
            {"id": 0, "class": "chair", "cad_id": CAD_ID, "symmetry": "none", "score": 0.91,
             "t": [0.55, -0.35, 0.90], "q": [0.99, 0.01, 0.03, -0.01], "s": [1.41, 1.22, 1.45],
             "n_frames": 23, "frames": [0, 3, 7], "cost": 12.4},
            {"id": "t1", "class": "table", "symmetry": "__SYM_ROTATE_UP_4", "score": 0,
             "t": [1, 2, 3], "q": rot_y(0.5).tolist(), "s": [1, 1, 1],
             "covariance": [[0.1, 0], [0, 0.1]]},
        ],
    }


def scene_doc() -> dict:
    """A ground-truth scene.json: no scores, no ids."""
    return {
        "format": "vid2cad-scene", "version": 1, "scene": "scene0470_00",
        "objects": [{"class": "chair", "cad_id": CAD_ID, "symmetry": "__SYM_ROTATE_UP_2",
                     "t": [0.5, -0.3, 0.9], "q": [1, 0, 0, 0], "s": [1.4, 1.2, 1.4]}],
    }


def test_alignments_parse() -> None:
    scene = parse_scene(alignments_doc(), FILE)
    assert scene.kind == "vid2cad-alignments" and scene.scene == "scene0470_00"
    a, b = scene.objects
    assert a.cls == "chair" and a.cad_id == CAD_ID and a.id == 0 and a.score == 0.91
    np.testing.assert_array_equal(a.t, [0.55, -0.35, 0.90])
    q = np.array([0.99, 0.01, 0.03, -0.01])
    np.testing.assert_allclose(a.q, q / np.linalg.norm(q), atol=1e-15)
    assert np.linalg.norm(a.q) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(a.s, [1.41, 1.22, 1.45])
    assert a.extra == {"n_frames": 23, "frames": [0, 3, 7], "cost": 12.4}
    assert b.id == "t1" and b.symmetry == "rot4" and b.score == 0.0 and b.cad_id is None
    assert b.extra == {"covariance": [[0.1, 0], [0, 0.1]]}


def test_rotation_matrix_becomes_quaternion() -> None:
    b = parse_scene(alignments_doc(), FILE).objects[1]
    assert b.q.shape == (4,)
    np.testing.assert_allclose(b.q, matrix_to_quat(rot_y(0.5)), atol=1e-15)
    np.testing.assert_allclose(quat_to_matrix(b.q), rot_y(0.5), atol=1e-14)


def test_ground_truth_scene_parse() -> None:
    scene = parse_scene(scene_doc(), FILE)
    obj = scene.objects[0]
    assert scene.kind == "vid2cad-scene"
    assert obj.score is None and obj.id is None and obj.symmetry == "rot2" and obj.extra == {}


def test_symmetry_defaults_to_none_and_empty_scene_is_valid() -> None:
    doc = scene_doc()
    del doc["objects"][0]["symmetry"]
    assert parse_scene(doc, FILE).objects[0].symmetry == "none"
    doc["objects"] = []
    assert parse_scene(doc, FILE).objects == []


def test_prediction_file_is_a_valid_ground_truth_file(tmp_path: Path) -> None:
    path = tmp_path / "alignments.json"
    path.write_text(json.dumps(alignments_doc()))
    scene = load_scene(path)
    assert scene.kind == "vid2cad-alignments" and scene.source == path.resolve()
    assert len(scene.objects) == 2


@pytest.mark.parametrize("kind", ["vid2cad-alignments", "vid2cad-scene"])
def test_round_trip(tmp_path: Path, kind: str) -> None:
    scene = parse_scene(alignments_doc(), FILE)
    out = write_scene(tmp_path / "out.json", scene, kind, extra_top={"config": {"iters": 3}})
    assert out == tmp_path / "out.json"
    back = load_scene(out)
    assert back.kind == kind and back.scene == scene.scene
    for a, b in zip(scene.objects, back.objects, strict=True):
        for key in ("t", "q", "s"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))  # bit-exact
        assert (a.cls, a.cad_id, a.symmetry, a.score, a.id) == \
            (b.cls, b.cad_id, b.symmetry, b.score, b.id)
        assert a.extra == b.extra
    assert read_json(out)["config"] == {"iters": 3}
    assert list(tmp_path.iterdir()) == [out]  # no temp file left behind


def test_round_trip_keeps_full_float_precision(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    obj = ObjectPose(cls="chair", t=rng.normal(size=3), q=q / np.linalg.norm(q),
                     s=rng.uniform(0.1, 3, size=3), score=float(rng.uniform()))
    back = load_scene(write_scene(tmp_path / "a.json", Scene([obj]))).objects[0]
    np.testing.assert_array_equal(back.t, obj.t)
    np.testing.assert_array_equal(back.s, obj.s)
    np.testing.assert_allclose(back.q, obj.q, rtol=0, atol=1e-16)
    assert back.score == obj.score


def test_scene_to_json_layout_and_numpy_extra() -> None:
    obj = ObjectPose(cls="chair", t=np.zeros(3), q=np.array([2.0, 0, 0, 0]), s=np.ones(3),
                     id=np.int64(4), extra={"frames": np.arange(3), "cost": np.float32(1.5),
                                            "nested": {"r": np.eye(2)}})
    doc = scene_to_json(Scene([obj], scene="s1"))
    assert doc["format"] == "vid2cad-alignments" and doc["version"] == 1
    assert doc["scene"] == "s1"
    o = doc["objects"][0]
    assert list(o)[:7] == ["id", "class", "symmetry", "t", "q", "s", "frames"]
    assert o["q"] == [1.0, 0.0, 0.0, 0.0] and o["id"] == 4 and type(o["id"]) is int
    assert o["frames"] == [0, 1, 2] and o["cost"] == 1.5
    assert o["nested"] == {"r": [[1.0, 0.0], [0.0, 1.0]]}
    assert "score" not in o and "cad_id" not in o
    json.dumps(doc, allow_nan=False)  # plain JSON types only


def test_scene_to_json_rejects_bad_arguments() -> None:
    scene = Scene([])
    with pytest.raises(ValueError, match="kind"):
        scene_to_json(scene, kind="vid2cad-detections")
    with pytest.raises(ValueError, match="format"):
        scene_to_json(scene, extra_top={"format": "x"})


def test_not_json(tmp_path: Path) -> None:
    path = tmp_path / "gt.json"
    path.write_text("{'single': 'quotes'}")
    with pytest.raises(InputError, match=r"gt\.json: \$: expected a JSON document"):
        load_scene(path)


# --- bad documents ---------------------------------------------------------------------------

def _set(keys: list, value: object):
    def mutate(doc: dict) -> None:
        node = doc
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return mutate


def _del(keys: list):
    def mutate(doc: dict) -> None:
        node = doc
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]
    return mutate


O0, O1 = ["objects", 0], ["objects", 1]
BAD = [
    ("format", _set(["format"], "vid2cad-detections"), "format", "vid2cad-scene"),
    ("format-missing", _del(["format"]), "format", "vid2cad-alignments"),
    ("version", _set(["version"], 2), "version", "version 1"),
    ("version-bool", _set(["version"], True), "version", "version 1"),
    ("scene", _set(["scene"], 7), "scene", "string"),
    ("objects-missing", _del(["objects"]), "objects", "a list"),
    ("objects-dict", _set(["objects"], {"0": {}}), "objects", "a list"),
    ("object-not-dict", _set(O0, [1]), "objects[0]", "object"),
    ("class-missing", _del(O0 + ["class"]), "objects[0].class", "class"),
    ("class-empty", _set(O1 + ["class"], ""), "objects[1].class", "non-empty"),
    ("t-missing", _del(O0 + ["t"]), "objects[0].t", "3 finite"),
    ("t-short", _set(O0 + ["t"], [1, 2]), "objects[0].t", "3 finite"),
    ("t-nan", _set(O0 + ["t"], [1, 2, float("nan")]), "objects[0].t", "finite"),
    ("t-str", _set(O0 + ["t"], ["1", 2, 3]), "objects[0].t", "finite"),
    ("q-missing", _del(O0 + ["q"]), "objects[0].q", "quaternion"),
    ("q-not-unit", _set(O0 + ["q"], [1, 1, 0, 0]), "objects[0].q", "unit quaternion"),
    ("q-len3", _set(O0 + ["q"], [0, 0, 1]), "objects[0].q", "quaternion"),
    ("q-bad-matrix", _set(O1 + ["q"], np.diag([1, 1, -1.0]).tolist()), "objects[1].q",
     "rotation matrix"),
    ("s-negative", _set(O0 + ["s"], [1, -1, 1]), "objects[0].s", "positive"),
    ("s-zero", _set(O0 + ["s"], [1, 0, 1]), "objects[0].s", "positive"),
    ("s-len4", _set(O0 + ["s"], [1, 1, 1, 1]), "objects[0].s", "3 positive"),
    ("symmetry", _set(O0 + ["symmetry"], "mirror"), "objects[0].symmetry", "symmetry"),
    ("cad-id", _set(O0 + ["cad_id"], 3), "objects[0].cad_id", "string"),
    ("id-bool", _set(O0 + ["id"], True), "objects[0].id", "integer"),
    ("id-float", _set(O0 + ["id"], 0.5), "objects[0].id", "integer"),
    ("score-high", _set(O0 + ["score"], 1.2), "objects[0].score", "[0, 1]"),
    ("score-str", _set(O1 + ["score"], "high"), "objects[1].score", "number"),
]


@pytest.mark.parametrize("mutate,path,word", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_document(mutate, path: str, word: str) -> None:
    doc = copy.deepcopy(alignments_doc())
    mutate(doc)
    with pytest.raises(InputError) as exc:
        parse_scene(doc, FILE)
    msg = str(exc.value)
    assert msg.startswith(f"{FILE}: {path}: expected "), msg
    assert word in msg, msg


def test_document_not_an_object() -> None:
    with pytest.raises(InputError, match=r"^g\.json: \$: expected a JSON object"):
        parse_scene([1, 2], "g.json")
