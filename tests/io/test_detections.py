"""detections.json parsing and validation (FORMATS.md)."""

from __future__ import annotations

import copy
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from tests.io.helpers import raises_naming
from tests.tolerances import ROUNDING
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.geometry import quat_to_matrix, rot_y
from vid2cad_fg.io import DetectionSet, load_detections, parse_detections

FILE = "dets_under_test.json"
CAD_ID = "03001627/2c03bcb2a133ce28bb6caad47eee6580"


def pose(theta: float, t: list[float]) -> list[list[float]]:
    """4x4 rigid transform: rotation about y by theta, translation t."""
    T = np.eye(4)
    T[:3, :3] = rot_y(theta)
    T[:3, 3] = t
    return T.tolist()


def good_doc() -> dict:
    """A small valid detections document: one CAD model, two frames, three detections."""
    return {
        "format": "vid2cad-detections", "version": 1, "scene": "scene0470_00",
        "boxes": "amodal",
        "cad_models": [
            {"id": CAD_ID, "class": "chair", "path": "cads/chair.obj",
             "symmetry": "__SYM_ROTATE_UP_2", "code": [0.12, -0.40, 0.88]},
            {"id": "table-1", "class": "table", "symmetry": None},
        ],
        "frames": [
            {"index": 0, "time": 0.0, "image": "color/0.jpg", "width": 1296, "height": 968,
             "K": [[1169.6, 0, 646.3], [0, 1167.1, 489.9], [0, 0, 1]],
             "camera_to_world": pose(0.3, [1.0, 2.0, 0.5]),
             "detections": [
                 {"class": "chair", "score": 0.93, "box": [412.0, 300.5, 655.2, 720.0],
                  "center": [530.1, 512.7], "rotation": [0.98, 0.0, 0.17, 0.0],
                  "scale": [0.55, 0.83, 0.57], "shape_code": [0.10, -0.38, 0.90],
                  "cad_id": CAD_ID, "track_id": 7},
                 {"class": "table", "score": 0.5, "box": [10, 20, 110, 220]},
             ]},
            {"index": 3, "time": 0.1, "width": 1296, "height": 968,
             "K": [[1169.6, 0, 646.3], [0, 1167.1, 489.9], [0, 0, 1]],
             "world_to_camera": pose(-0.2, [0.1, -0.3, 2.0]),
             "detections": [
                 {"class": "chair", "score": 1, "box": [0, 0, 5, 5],
                  "rotation": rot_y(0.4).tolist(), "track_id": "a7"},
             ]},
        ],
    }


@pytest.fixture
def base(tmp_path: Path) -> Path:
    """A folder holding the CAD file that good_doc() names."""
    (tmp_path / "cads").mkdir()
    (tmp_path / "cads" / "chair.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    return tmp_path


def parse(doc: dict, base: Path) -> DetectionSet:
    return parse_detections(doc, file=FILE, base_dir=base)


# --- the good document -----------------------------------------------------------------------

def test_good_document_parses(base: Path) -> None:
    ds = parse(good_doc(), base)
    assert ds.boxes == "amodal" and ds.scene == "scene0470_00"
    assert [f.index for f in ds.frames] == [0, 3]
    assert [len(f.detections) for f in ds.frames] == [2, 1]
    f0 = ds.frames[0]
    assert f0.time == 0.0 and f0.image == "color/0.jpg"
    assert f0.camera.width == 1296 and f0.camera.height == 968
    np.testing.assert_array_equal(f0.camera.K[2], [0, 0, 1])
    assert f0.camera.K.dtype == np.float64 and f0.camera.K.shape == (3, 3)
    assert ds.frames[1].time == pytest.approx(0.1) and ds.frames[1].image is None


def test_solver_config_extension(base: Path) -> None:
    assert parse(good_doc(), base).solver_config == {}
    doc = good_doc()
    doc["solver_config"] = {"weights": {"sb": 3.0}}
    assert parse(doc, base).solver_config == {"weights": {"sb": 3.0}}
    doc["solver_config"] = [1]
    with raises_naming(FILE, "solver_config", "a JSON object of configuration overrides"):
        parse(doc, base)


def test_camera_to_world_is_inverted_exactly(base: Path) -> None:
    doc = good_doc()
    c2w = np.array(doc["frames"][0]["camera_to_world"])
    w2c = parse(doc, base).frames[0].camera.world_to_camera
    R, t = c2w[:3, :3], c2w[:3, 3]
    np.testing.assert_array_equal(w2c[:3, :3], R.T)
    np.testing.assert_array_equal(w2c[:3, 3], -R.T @ t)
    np.testing.assert_array_equal(w2c[3], [0, 0, 0, 1])
    np.testing.assert_allclose(w2c @ c2w, np.eye(4), atol=1e-14)
    cam = parse(doc, base).frames[0].camera
    np.testing.assert_allclose(cam.camera_to_world, c2w, atol=1e-14)
    np.testing.assert_allclose(cam.center, t, atol=1e-14)


def test_world_to_camera_is_stored_as_given(base: Path) -> None:
    doc = good_doc()
    w2c = parse(doc, base).frames[1].camera.world_to_camera
    np.testing.assert_array_equal(w2c, np.array(doc["frames"][1]["world_to_camera"]))


def test_detection_arrays(base: Path) -> None:
    d0, d1 = parse(good_doc(), base).frames[0].detections
    assert d0.cls == "chair" and d0.score == 0.93 and d0.cad_id == CAD_ID and d0.track_id == 7
    np.testing.assert_array_equal(d0.box, [412.0, 300.5, 655.2, 720.0])
    np.testing.assert_array_equal(d0.center, [530.1, 512.7])
    q = np.array([0.98, 0.0, 0.17, 0.0])
    np.testing.assert_allclose(d0.rotation, quat_to_matrix(q / np.linalg.norm(q)), atol=1e-15)
    assert d0.rotation.shape == (3, 3)
    np.testing.assert_array_equal(d0.scale, [0.55, 0.83, 0.57])
    np.testing.assert_array_equal(d0.shape_code, [0.10, -0.38, 0.90])
    assert d1.rotation is None and d1.scale is None and d1.shape_code is None
    assert d1.cad_id is None and d1.track_id is None


def test_default_center_is_box_centre(base: Path) -> None:
    d1 = parse(good_doc(), base).frames[0].detections[1]
    np.testing.assert_array_equal(d1.center, [60.0, 120.0])
    assert d1.center.shape == (2,)


def test_rotation_matrix_and_string_track_id(base: Path) -> None:
    det = parse(good_doc(), base).frames[1].detections[0]
    np.testing.assert_allclose(det.rotation, rot_y(0.4), atol=1e-15)
    assert det.track_id == "a7" and det.score == 1.0


def test_nearly_unit_quaternion_is_renormalised(base: Path) -> None:
    doc = good_doc()
    doc["frames"][0]["detections"][0]["rotation"] = [1.0005, 0.0, 0.0, 0.0]
    R = parse(doc, base).frames[0].detections[0].rotation
    np.testing.assert_allclose(R, np.eye(3), atol=1e-15)


FORMATS_EXAMPLE = """
{
  "format": "vid2cad-detections", "version": 1,
  "scene": "scene0470_00",
  "boxes": "amodal",
  "cad_models": [
    {"id": "03001627/2c03bcb2a133ce28bb6caad47eee6580", "class": "chair",
     "path": "cads/03001627/2c03bcb2a133ce28bb6caad47eee6580.obj", "symmetry": "none",
     "code": [0.12, -0.40, 0.88]}
  ],
  "frames": [
    {"index": 0, "time": 0.0, "image": "color/0.jpg", "width": 1296, "height": 968,
     "K": [[1169.6, 0, 646.3], [0, 1167.1, 489.9], [0, 0, 1]],
     "camera_to_world": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
     "detections": [
       {"class": "chair", "score": 0.93,
        "box": [412.0, 300.5, 655.2, 720.0],
        "center": [530.1, 512.7],
        "rotation": [0.98, 0.0, 0.17, 0.0],
        "scale": [0.55, 0.83, 0.57],
        "shape_code": [0.10, -0.38, 0.90],
        "cad_id": "03001627/2c03bcb2a133ce28bb6caad47eee6580",
        "track_id": 7}
     ]}
  ]
}
"""


def test_formats_md_example_is_accepted(tmp_path: Path) -> None:
    """The example of FORMATS.md (quaternion rounded to 2 decimals, norm 0.9946) loads."""
    cad = tmp_path / "cads" / "03001627" / "2c03bcb2a133ce28bb6caad47eee6580.obj"
    cad.parent.mkdir(parents=True)
    cad.write_text("v 0 0 0\n")
    (tmp_path / "detections.json").write_text(FORMATS_EXAMPLE)
    ds = load_detections(tmp_path / "detections.json")
    R = ds.frames[0].detections[0].rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=ROUNDING)
    np.testing.assert_allclose(R, quat_to_matrix([0.98, 0.0, 0.17, 0.0]), atol=1e-15)


@pytest.mark.parametrize("q", [[1.05, 0, 0, 0], [0.9, 0, 0, 0], [0.7, 0.7, 0.7, 0]])
def test_clearly_non_unit_quaternion_is_rejected(base: Path, q: list) -> None:
    doc = good_doc()
    doc["frames"][0]["detections"][0]["rotation"] = q
    with pytest.raises(InputError, match=r"rotation: expected a unit quaternion"):
        parse(doc, base)


def test_cad_models(base: Path) -> None:
    chair, table = parse(good_doc(), base).cad_models
    assert chair.id == CAD_ID and chair.cls == "chair"
    assert chair.symmetry == "rot2"  # Scan2CAD spelling normalised
    assert chair.path == (base / "cads" / "chair.obj").resolve() and chair.path.is_absolute()
    np.testing.assert_array_equal(chair.code, [0.12, -0.40, 0.88])
    assert table.symmetry == "none" and table.path is None and table.code is None


@pytest.mark.parametrize("label,expected", [
    ("none", "none"), ("rot4", "rot4"), ("inf", "inf"), ("__SYM_NONE", "none"),
    ("__SYM_ROTATE_UP_4", "rot4"), ("__SYM_ROTATE_UP_INF", "inf")])
def test_symmetry_spellings(base: Path, label: str, expected: str) -> None:
    doc = good_doc()
    doc["cad_models"][1]["symmetry"] = label
    assert parse(doc, base).cad_models[1].symmetry == expected


def test_defaults_and_optional_nulls(base: Path) -> None:
    doc = good_doc()
    for key in ("boxes", "cad_models", "scene"):
        del doc[key]
    del doc["frames"][1]["index"]  # defaults to its position in the list
    del doc["frames"][1]["detections"]
    doc["frames"][0]["detections"][0].update(center=None, rotation=None, track_id=None)
    ds = parse(doc, base)
    assert ds.boxes == "amodal" and ds.cad_models == [] and ds.scene is None
    assert ds.frames[1].index == 1 and ds.frames[1].detections == []
    det = ds.frames[0].detections[0]
    assert det.rotation is None and det.track_id is None
    np.testing.assert_array_equal(det.center, [(412.0 + 655.2) / 2, (300.5 + 720.0) / 2])


def test_modal_boxes_and_integral_floats(base: Path) -> None:
    doc = good_doc()
    doc["boxes"] = "modal"
    doc["frames"][0]["width"] = 1296.0  # JSON Schema calls 1296.0 an integer too
    doc["frames"][0]["detections"][0]["box"] = [0, 0, 1296, 968]
    ds = parse(doc, base)
    assert ds.boxes == "modal" and ds.frames[0].camera.width == 1296
    assert isinstance(ds.frames[0].camera.width, int)


def test_mask_is_accepted(base: Path) -> None:
    doc = good_doc()
    doc["frames"][0]["detections"][1]["mask"] = {"size": [968, 1296], "counts": "abc"}
    doc["frames"][0]["detections"][0]["mask"] = {"size": [968, 1296], "counts": [5, 3, 2]}
    parse(doc, base)


def test_unknown_keys_warn_once_per_name(base: Path, caplog: pytest.LogCaptureFixture) -> None:
    doc = good_doc()
    doc["producer"] = "roca"
    for frame in doc["frames"]:
        for det in frame["detections"]:
            det["logits"] = [0.1, 0.2]
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg.io.detections"):
        parse(doc, base)
    messages = [r.getMessage() for r in caplog.records]
    assert sum("'logits'" in m for m in messages) == 1
    assert sum("'producer'" in m for m in messages) == 1
    assert all(FILE in m for m in messages)


def test_load_detections_from_file(base: Path) -> None:
    path = base / "detections.json"
    path.write_text(json.dumps(good_doc()))
    ds = load_detections(path)
    assert ds.source == path.resolve()
    assert ds.cad_models[0].path == (base / "cads" / "chair.obj").resolve()
    assert len(ds.frames) == 2


def test_load_detections_resolves_paths_against_the_json_folder(base: Path,
                                                                monkeypatch) -> None:
    path = base / "detections.json"
    path.write_text(json.dumps(good_doc()))
    monkeypatch.chdir(base / "cads")  # the working directory must not matter
    assert load_detections(path).cad_models[0].path == (base / "cads" / "chair.obj").resolve()


@pytest.mark.parametrize("text", ["{not json", "", "[1, 2", "\xff\xfe"])
def test_not_json_file(tmp_path: Path, text: str) -> None:
    path = tmp_path / "broken.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(InputError) as exc:
        load_detections(path)
    msg = str(exc.value)
    assert "broken.json" in msg and "$: expected a JSON document" in msg


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.json: \$: expected a JSON document"):
        load_detections(tmp_path / "nope.json")


# --- bad documents ---------------------------------------------------------------------------

def _set(path: list, value: object):
    """Mutation setting doc[path...] = value."""
    def mutate(doc: dict) -> None:
        node = doc
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return mutate


def _del(path: list):
    """Mutation deleting doc[path...]."""
    def mutate(doc: dict) -> None:
        node = doc
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return mutate


def _pose_with(**cells: float) -> list[list[float]]:
    """The frame-0 pose with some cells changed: _pose_with(a00=2.0)."""
    T = np.array(pose(0.3, [1.0, 2.0, 0.5]))
    for name, v in cells.items():
        T[int(name[1]), int(name[2])] = v
    return T.tolist()


def _both_poses(doc: dict) -> None:
    doc["frames"][0]["world_to_camera"] = pose(0.0, [0, 0, 0])


def _dup_frame_index(doc: dict) -> None:
    doc["frames"][1]["index"] = 0


def _dup_cad_id(doc: dict) -> None:
    doc["cad_models"][1]["id"] = CAD_ID


F0, F1 = ["frames", 0], ["frames", 1]
D00 = ["frames", 0, "detections", 0]
C0 = ["cad_models", 0]
REFLECT = np.diag([1.0, 1.0, -1.0]).tolist()

BAD = [
    # header
    ("format", _set(["format"], "vid2cad-scene"), "format", "vid2cad-detections"),
    ("format-missing", _del(["format"]), "format", "vid2cad-detections"),
    ("version", _set(["version"], 2), "version", "version 1"),
    ("version-bool", _set(["version"], True), "version", "version 1"),
    ("version-str", _set(["version"], "1"), "version", "version 1"),
    ("boxes", _set(["boxes"], "visible"), "boxes", "amodal"),
    ("scene", _set(["scene"], 5), "scene", "string"),
    # frames list
    ("frames-empty", _set(["frames"], []), "frames", "a non-empty list of frames"),
    ("frames-missing", _del(["frames"]), "frames", "a non-empty list of frames"),
    ("frames-object", _set(["frames"], {"0": {}}), "frames", "a non-empty list of frames"),
    ("frame-not-object", _set(F0, [1, 2]), "frames[0]", "a frame object"),
    ("index-dup", _dup_frame_index, "frames[1].index", "unique"),
    ("index-str", _set(F0 + ["index"], "0"), "frames[0].index", "integer"),
    ("index-float", _set(F0 + ["index"], 0.5), "frames[0].index", "integer"),
    ("index-bool", _set(F0 + ["index"], False), "frames[0].index", "integer"),
    ("time-str", _set(F0 + ["time"], "0s"), "frames[0].time", "number"),
    ("time-order", _set(F1 + ["time"], -1.0), "frames[1].time", "temporal order"),
    ("image", _set(F0 + ["image"], 3), "frames[0].image", "string"),
    # intrinsics and image size
    ("K-missing", _del(F0 + ["K"]), "frames[0].K", "3x3 intrinsics"),
    ("K-shape", _set(F0 + ["K"], [[1, 0, 0], [0, 1, 0]]), "frames[0].K", "3x3"),
    ("K-ragged", _set(F0 + ["K"], [[1, 0], [0, 1, 0], [0, 0, 1]]), "frames[0].K", "3x3"),
    ("K-nan", _set(F0 + ["K"], [[float("nan"), 0, 1], [0, 1, 1], [0, 0, 1]]), "frames[0].K",
     "finite"),
    ("K-inf", _set(F0 + ["K"], [[1, 0, 1], [0, float("inf"), 1], [0, 0, 1]]), "frames[0].K",
     "finite"),
    ("K-str", _set(F0 + ["K"], [[1, 0, "1"], [0, 1, 1], [0, 0, 1]]), "frames[0].K", "finite"),
    ("K-last-row", _set(F0 + ["K"], [[500, 0, 1], [0, 500, 1], [0, 0, 2]]), "frames[0].K",
     "last row [0, 0, 1]"),
    ("K-fx", _set(F0 + ["K"], [[-500, 0, 1], [0, 500, 1], [0, 0, 1]]), "frames[0].K",
     "positive focal"),
    ("K-fy", _set(F0 + ["K"], [[500, 0, 1], [0, 0, 1], [0, 0, 1]]), "frames[0].K",
     "positive focal"),
    ("width-zero", _set(F0 + ["width"], 0), "frames[0].width", "positive integer"),
    ("width-neg", _set(F0 + ["width"], -5), "frames[0].width", "positive integer"),
    ("width-float", _set(F0 + ["width"], 12.5), "frames[0].width", "positive integer"),
    ("width-bool", _set(F0 + ["width"], True), "frames[0].width", "positive integer"),
    ("width-missing", _del(F0 + ["width"]), "frames[0].width", "positive integer"),
    ("height-str", _set(F1 + ["height"], "968"), "frames[1].height", "positive integer"),
    # poses
    ("pose-both", _both_poses, "frames[0].camera_to_world", "exactly one"),
    ("pose-neither", _del(F0 + ["camera_to_world"]), "frames[0].camera_to_world",
     "exactly one"),
    ("pose-scaled", _set(F0 + ["camera_to_world"], _pose_with(a00=2.0)),
     "frames[0].camera_to_world", "rigid"),
    ("pose-sheared", _set(F1 + ["world_to_camera"], _pose_with(a01=0.01)),
     "frames[1].world_to_camera", "rigid"),
    ("pose-reflection", _set(F0 + ["camera_to_world"],
                             (np.diag([1.0, 1.0, -1.0, 1.0])).tolist()),
     "frames[0].camera_to_world", "det R = +1"),
    ("pose-last-row", _set(F0 + ["camera_to_world"], _pose_with(a32=1.0)),
     "frames[0].camera_to_world", "last row [0, 0, 0, 1]"),
    ("pose-nan", _set(F0 + ["camera_to_world"], _pose_with(a03=float("nan"))),
     "frames[0].camera_to_world", "finite"),
    ("pose-inf", _set(F1 + ["world_to_camera"], _pose_with(a11=float("-inf"))),
     "frames[1].world_to_camera", "finite"),
    ("pose-3x4", _set(F1 + ["world_to_camera"], _pose_with()[:3]),
     "frames[1].world_to_camera", "4x4"),
    # detections
    ("dets-object", _set(F0 + ["detections"], {"a": 1}), "frames[0].detections", "a list"),
    ("det-not-object", _set(D00, "chair"), "frames[0].detections[0]", "a detection object"),
    ("class-empty", _set(D00 + ["class"], ""), "frames[0].detections[0].class", "non-empty"),
    ("class-int", _set(D00 + ["class"], 3), "frames[0].detections[0].class", "string"),
    ("class-missing", _del(D00 + ["class"]), "frames[0].detections[0].class", "string"),
    ("score-high", _set(D00 + ["score"], 1.5), "frames[0].detections[0].score", "[0, 1]"),
    ("score-low", _set(D00 + ["score"], -0.1), "frames[0].detections[0].score", "[0, 1]"),
    ("score-str", _set(D00 + ["score"], "0.9"), "frames[0].detections[0].score", "number"),
    ("score-bool", _set(D00 + ["score"], True), "frames[0].detections[0].score", "number"),
    ("score-nan", _set(D00 + ["score"], float("nan")), "frames[0].detections[0].score",
     "number"),
    ("score-missing", _del(D00 + ["score"]), "frames[0].detections[0].score", "score"),
    ("box-3", _set(D00 + ["box"], [1, 2, 3]), "frames[0].detections[0].box", "4 finite"),
    ("box-5", _set(D00 + ["box"], [1, 2, 3, 4, 5]), "frames[0].detections[0].box", "4 finite"),
    ("box-str", _set(D00 + ["box"], [1, 2, "3", 4]), "frames[0].detections[0].box", "finite"),
    ("box-nan", _set(D00 + ["box"], [1, 2, float("nan"), 4]), "frames[0].detections[0].box",
     "finite"),
    ("box-bool", _set(D00 + ["box"], [True, 2, 3, 4]), "frames[0].detections[0].box",
     "finite"),
    ("box-missing", _del(D00 + ["box"]), "frames[0].detections[0].box", "box"),
    ("box-x", _set(D00 + ["box"], [5, 0, 4, 9]), "frames[0].detections[0].box", "x0 < x1"),
    ("box-y-equal", _set(D00 + ["box"], [0, 9, 4, 9]), "frames[0].detections[0].box",
     "y0 < y1"),
    ("center-3", _set(D00 + ["center"], [1, 2, 3]), "frames[0].detections[0].center", "2"),
    ("center-inf", _set(D00 + ["center"], [1, float("inf")]),
     "frames[0].detections[0].center", "finite"),
    ("rot-len5", _set(D00 + ["rotation"], [1, 0, 0, 0, 0]),
     "frames[0].detections[0].rotation", "quaternion"),
    ("rot-len3", _set(D00 + ["rotation"], [0.1, 0.2, 0.3]),
     "frames[0].detections[0].rotation", "3x3 rotation matrix"),
    ("rot-not-unit", _set(D00 + ["rotation"], [1, 1, 0, 0]),
     "frames[0].detections[0].rotation", "unit quaternion"),
    ("rot-zero", _set(D00 + ["rotation"], [0, 0, 0, 0]),
     "frames[0].detections[0].rotation", "unit quaternion"),
    ("rot-nan", _set(D00 + ["rotation"], [float("nan"), 0, 0, 1]),
     "frames[0].detections[0].rotation", "quaternion"),
    ("rot-matrix-scaled", _set(D00 + ["rotation"], (2 * np.eye(3)).tolist()),
     "frames[0].detections[0].rotation", "rotation matrix"),
    ("rot-matrix-reflect", _set(D00 + ["rotation"], REFLECT),
     "frames[0].detections[0].rotation", "det R = +1"),
    ("rot-matrix-3x2", _set(D00 + ["rotation"], [[1, 0], [0, 1], [0, 0]]),
     "frames[0].detections[0].rotation", "rotation matrix"),
    ("rot-str", _set(D00 + ["rotation"], "identity"),
     "frames[0].detections[0].rotation", "quaternion"),
    ("scale-neg", _set(D00 + ["scale"], [1, -1, 1]), "frames[0].detections[0].scale",
     "positive"),
    ("scale-zero", _set(D00 + ["scale"], [1, 0, 1]), "frames[0].detections[0].scale",
     "positive"),
    ("scale-2", _set(D00 + ["scale"], [1, 1]), "frames[0].detections[0].scale", "3 positive"),
    ("scale-inf", _set(D00 + ["scale"], [1, float("inf"), 1]),
     "frames[0].detections[0].scale", "finite"),
    ("code-str", _set(D00 + ["shape_code"], ["a"]), "frames[0].detections[0].shape_code",
     "finite"),
    ("code-empty", _set(D00 + ["shape_code"], []), "frames[0].detections[0].shape_code",
     "non-empty"),
    ("code-scalar", _set(D00 + ["shape_code"], 0.5), "frames[0].detections[0].shape_code",
     "list"),
    ("cad-id-int", _set(D00 + ["cad_id"], 5), "frames[0].detections[0].cad_id", "string"),
    ("track-float", _set(D00 + ["track_id"], 1.5), "frames[0].detections[0].track_id",
     "integer or a non-empty string"),
    ("track-bool", _set(D00 + ["track_id"], True), "frames[0].detections[0].track_id",
     "integer"),
    ("track-list", _set(D00 + ["track_id"], [7]), "frames[0].detections[0].track_id",
     "integer"),
    ("track-empty", _set(D00 + ["track_id"], ""), "frames[0].detections[0].track_id",
     "string"),
    ("mask", _set(D00 + ["mask"], {"counts": "abc"}), "frames[0].detections[0].mask.size",
     "COCO RLE"),
    ("mask-list", _set(D00 + ["mask"], [[1, 2, 3]]), "frames[0].detections[0].mask",
     "COCO RLE"),
    # cad_models
    ("cads-object", _set(["cad_models"], {"id": "a"}), "cad_models", "a list"),
    ("cad-not-object", _set(C0, "chair"), "cad_models[0]", "object"),
    ("cad-id-dup", _dup_cad_id, "cad_models[1].id", "unique"),
    ("cad-id-missing", _del(C0 + ["id"]), "cad_models[0].id", "string"),
    ("cad-id-int", _set(C0 + ["id"], 12), "cad_models[0].id", "string"),
    ("cad-class-missing", _del(C0 + ["class"]), "cad_models[0].class", "class"),
    ("cad-class-int", _set(C0 + ["class"], 3), "cad_models[0].class", "string"),
    ("cad-path-missing-file", _set(C0 + ["path"], "cads/nope.obj"), "cad_models[0].path",
     "an existing file"),
    ("cad-path-dir", _set(C0 + ["path"], "cads"), "cad_models[0].path", "an existing file"),
    ("cad-path-int", _set(C0 + ["path"], 3), "cad_models[0].path", "existing file"),
    ("cad-symmetry", _set(C0 + ["symmetry"], "rot3"), "cad_models[0].symmetry", "symmetry"),
    ("cad-symmetry-int", _set(C0 + ["symmetry"], 2), "cad_models[0].symmetry", "symmetry"),
    ("cad-code-nan", _set(C0 + ["code"], [0.1, float("nan")]), "cad_models[0].code",
     "finite"),
    ("cad-code-str", _set(C0 + ["code"], "0.1 0.2"), "cad_models[0].code", "finite"),
]


@pytest.mark.parametrize("mutate,path,word", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_document(base: Path, mutate, path: str, word: str) -> None:
    doc = copy.deepcopy(good_doc())
    mutate(doc)
    with pytest.raises(InputError) as exc:
        parse(doc, base)
    msg = str(exc.value)
    assert msg.startswith(f"{FILE}: {path}: expected "), msg
    assert word in msg, msg
    assert exc.value.file == FILE and exc.value.path == path
    assert "\n" not in msg


def test_modal_box_outside_image(base: Path) -> None:
    doc = good_doc()
    doc["boxes"] = "modal"
    doc["frames"][0]["detections"][1]["box"] = [-50, 20, 110, 220]
    with pytest.raises(InputError, match=r"frames\[0\]\.detections\[1\]\.box: expected a modal"):
        parse(doc, base)
    doc["boxes"] = "amodal"  # an amodal box may reach outside the image
    parse(doc, base)


@pytest.mark.parametrize("doc", [[], "text", None, 3])
def test_document_not_an_object(doc: object) -> None:
    with pytest.raises(InputError, match=r"^x\.json: \$: expected a JSON object"):
        parse_detections(doc, file="x.json")


def test_bad_value_in_file_names_the_file(base: Path) -> None:
    doc = good_doc()
    doc["frames"][1]["detections"][0]["box"] = [5, 0, 4, 9]
    path = base / "scene0470_00.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as exc:
        load_detections(path)
    assert str(exc.value).startswith(f"{path}: frames[1].detections[0].box: expected ")


# --- physical ranges, solver_config, CAD confinement (issue 20) -----------------------------

F0K = ["frames", 0, "K"]
RANGE_CASES = [
    ("index-1e20", _set(F0 + ["index"], 1e20), "frames[0].index", "integer"),
    ("index-huge-int", _set(F0 + ["index"], 10**400), "frames[0].index", "integer"),
    ("focal-1e-308", _set(F0K, [[1e-308, 0, 648], [0, 1169, 484], [0, 0, 1]]),
     "frames[0].K[0][0]", "focal length"),
    ("focal-1e9", _set(F0K, [[1169, 0, 648], [0, 1e9, 484], [0, 0, 1]]),
     "frames[0].K[1][1]", "focal length"),
    ("principal-far", _set(F0K, [[1169, 0, -1e6], [0, 1169, 484], [0, 0, 1]]),
     "frames[0].K[0][2]", "principal point"),
    ("skew", _set(F0K, [[1169, 5000, 648], [0, 1169, 484], [0, 0, 1]]), "frames[0].K",
     "skew"),
    ("width-1e308", _set(F0 + ["width"], 1e308), "frames[0].width", "16-65536"),
    ("width-1px", _set(F0 + ["width"], 1), "frames[0].width", "16-65536"),
    ("time-huge", _set(F0 + ["time"], 1e300), "frames[0].time", "seconds"),
    ("pose-far", _set(F0 + ["camera_to_world"], pose(0.0, [1e9, 0, 0])),
     "frames[0].camera_to_world", "translation"),
    ("box-tiny", _set(D00 + ["box"], [10, 10, 10 + 1e-9, 10 + 1e-9]),
     "frames[0].detections[0].box", "at least 1 px"),
    ("box-far", _set(D00 + ["box"], [-60000, 10, -59950, 60]),
     "frames[0].detections[0].box", "within 10 image sides"),
    ("center-far", _set(D00 + ["center"], [-1e5, 10]), "frames[0].detections[0].center",
     "within 10 image sides"),
    ("scale-1e308", _set(D00 + ["scale"], [1, 1, 1e308]), "frames[0].detections[0].scale",
     "[0.001, 1000]"),
    ("scale-tiny", _set(D00 + ["scale"], [1, 1, 1e-9]), "frames[0].detections[0].scale",
     "[0.001, 1000]"),
    ("track-huge", _set(D00 + ["track_id"], 2**64), "frames[0].detections[0].track_id",
     "track id"),
    ("code-long", _set(D00 + ["shape_code"], [0.0] * 5000),
     "frames[0].detections[0].shape_code", "finite"),
]


@pytest.mark.parametrize("mutate,path,word", [b[1:] for b in RANGE_CASES],
                         ids=[b[0] for b in RANGE_CASES])
def test_out_of_range_values_are_rejected_with_their_path(base: Path, mutate, path: str,
                                                          word: str) -> None:
    doc = copy.deepcopy(good_doc())
    mutate(doc)
    with raises_naming(FILE, f"{path}: expected", word):
        parse(doc, base)


def test_solver_config_null_is_absent(base: Path) -> None:
    doc = good_doc()
    doc["solver_config"] = None
    assert parse(doc, base).solver_config == {}


@pytest.mark.parametrize("value, word", [
    ({"weights": {"t": -1}}, "weights.t"),
    ({"robust": {"R": 0}}, "robust.R"),
    ({"weights": {"sb": float("nan")}}, "weights.sb"),
    ({"solver": {"lambda_initial": -1}}, "solver.lambda_initial"),
    ({"solver": {"max_iterations": 50}}, "cannot be recommended"),
    ({"solver": {"workers": 1}}, "cannot be recommended"),
    ({"solver": {"method": "paper-gd"}}, "cannot be recommended"),
    ({"paper_gd": {"iterations": 10}}, "cannot be recommended"),
])
def test_solver_config_is_held_to_the_schema_and_the_allow_list(base: Path, value,
                                                                word: str) -> None:
    doc = good_doc()
    doc["solver_config"] = value
    with raises_naming(FILE, "solver_config: expected configuration overrides", word):
        parse(doc, base)


def _outside_file(tmp_path: Path) -> Path:
    outside = tmp_path.parent / f"{tmp_path.name}-outside.obj"
    outside.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    return outside


@pytest.mark.parametrize("where", ["absolute", "dotdot", "missing-absolute", "missing-dotdot"])
def test_cad_paths_outside_the_input_folder_get_one_error(base: Path, where: str) -> None:
    outside = _outside_file(base)
    name = outside.name if where.startswith("missing") is False else "nothing-here.obj"
    rel = str(outside.parent / name) if "absolute" in where else f"../{name}"
    doc = good_doc()
    doc["cad_models"][0]["path"] = rel
    with pytest.raises(InputError) as info:
        parse(doc, base)
    msg = str(info.value)
    assert msg == (f"{FILE}: cad_models[0].path: expected a CAD file under the input file's "
                   f"folder or a --cad-root folder, got {rel!r}")
    assert str(outside.parent.resolve()) not in msg.replace(rel, "")


def test_cad_roots_allow_a_named_folder(base: Path) -> None:
    outside = _outside_file(base)
    doc = good_doc()
    doc["cad_models"][0]["path"] = str(outside)
    ds = parse_detections(doc, file=FILE, base_dir=base, cad_roots=[outside.parent])
    assert ds.cad_models[0].path == outside.resolve()


def test_a_symlink_out_of_the_folder_is_outside(base: Path) -> None:
    outside = _outside_file(base)
    (base / "cads" / "link.obj").symlink_to(outside)
    doc = good_doc()
    doc["cad_models"][0]["path"] = "cads/link.obj"
    with raises_naming(FILE, "cad_models[0].path", "under the input file's folder"):
        parse(doc, base)


def test_a_fifo_is_no_cad_file(base: Path) -> None:
    import os

    os.mkfifo(base / "cads" / "pipe.obj")
    doc = good_doc()
    doc["cad_models"][0]["path"] = "cads/pipe.obj"
    with raises_naming(FILE, "cad_models[0].path", "regular file"):
        parse(doc, base)


def test_a_cad_file_over_the_size_limit(base: Path, monkeypatch) -> None:
    import vid2cad_fg.io.detections as mod

    monkeypatch.setattr(mod, "MAX_CAD_BYTES", 8)
    with raises_naming(FILE, "cad_models[0].path", "at most 0 MiB"):
        parse(good_doc(), base)


def test_relocated_cad_list_names_the_same_files_from_another_folder(tmp_path: Path) -> None:
    """cad_models.json paths are rewritten relative to where the detections will be written,
    so they still name the same mesh; other keys are kept; a bad table is a one-line error."""
    from vid2cad_fg.io.detections import relocated_cad_list

    lib = tmp_path / "lib"
    (lib / "meshes").mkdir(parents=True)
    (lib / "meshes" / "a.obj").write_text("v 0 0 0\n")
    table = lib / "cad_models.json"
    table.write_text(json.dumps([{"id": "a", "cls": "chair", "path": "meshes/a.obj"},
                                 {"id": "b", "cls": "table"}]))
    out = tmp_path / "runs" / "one"
    out.mkdir(parents=True)
    entries = relocated_cad_list(table, out)
    assert entries[0]["path"] == "../../lib/meshes/a.obj"
    assert (out / entries[0]["path"]).resolve() == (lib / "meshes" / "a.obj").resolve()
    assert entries[1] == {"id": "b", "cls": "table"}
    table.write_text(json.dumps({"id": "a"}))
    with pytest.raises(InputError, match="a list of cad_models entries"):
        relocated_cad_list(table, out)
    table.write_text(json.dumps([{"id": "a"}, 3]))
    with pytest.raises(InputError, match=r"\[1\]"):
        relocated_cad_list(table, out)
