"""Scan2CAD annotation entries -> Scene in the scan frame (synthetic and real data)."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from tests.real_data import DATA
from tests.tolerances import ROUNDING
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.geometry import matrix_to_quat, quat_to_matrix, rot_y
from vid2cad_fg.io.scan2cad import load_scan2cad_entry, scan2cad_entry_to_scene

S2C = DATA / "scan2cad"
needs_data = pytest.mark.skipif(not S2C.is_dir(), reason=f"real data not found at {S2C}")


def _trs(t, R, s) -> dict:
    return {"translation": list(map(float, t)), "rotation": matrix_to_quat(R).tolist(),
            "scale": list(map(float, s))}


def _matrix(trs: dict) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = quat_to_matrix(trs["rotation"]) * np.asarray(trs["scale"])
    M[:3, 3] = trs["translation"]
    return M


def _entry(scan_scale=(1.0, 1.0, 1.0), obj_R=None) -> dict:
    scan_R = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # Scan2CAD's usual -90 deg about x
    model = {
        "trs": _trs([1.5, -0.4, -0.1], rot_y(0.7) if obj_R is None else obj_R, [0.7, 0.55, 0.52]),
        "bbox": [0.3, 0.33, 0.21], "center": [0.0, -0.1, 0.0],
        "sym": "__SYM_ROTATE_UP_2", "id_cad": "abc", "catid_cad": "02747177",
    }
    return {"id_scan": "scene9999_00", "trs": _trs([-1.7, -0.7, 1.4], scan_R, scan_scale),
            "aligned_models": [model]}


def _check_exact(entry: dict) -> None:
    scene = scan2cad_entry_to_scene(entry)
    inv_scan = np.linalg.inv(_matrix(entry["trs"]))
    v = np.random.default_rng(1).normal(size=(20, 3))
    for model, o in zip(entry["aligned_models"], scene.objects):
        M = inv_scan @ _matrix(model["trs"])
        expected = v @ M[:3, :3].T + M[:3, 3]
        got = o.t + (quat_to_matrix(o.q) @ (o.s * v).T).T
        np.testing.assert_allclose(got, expected, atol=ROUNDING)


def test_entry_to_scene_fields():
    scene = scan2cad_entry_to_scene(_entry())
    assert scene.scene == "scene9999_00" and len(scene.objects) == 1
    o = scene.objects[0]
    assert o.cls == "trashbin" and o.cad_id == "02747177/abc" and o.symmetry == "rot2"
    assert o.id == 0
    assert o.extra == {"bbox": [0.3, 0.33, 0.21], "center": [0.0, -0.1, 0.0]}
    np.testing.assert_allclose(o.s, [0.7, 0.55, 0.52])
    _check_exact(_entry())


def test_uniform_scan_scale_divides_object_scale():
    entry = _entry(scan_scale=(2.0, 2.0, 2.0))
    np.testing.assert_allclose(scan2cad_entry_to_scene(entry).objects[0].s,
                               [0.35, 0.275, 0.26])
    _check_exact(entry)


def test_non_uniform_scan_scale():
    with pytest.raises(InputError) as info:
        scan2cad_entry_to_scene(_entry(scan_scale=(1.0, 1.3, 0.8)), "x.json")
    assert info.value.path == "trs.scale" and "x.json" in str(info.value)
    # an object whose axes stay aligned with the scan's still decomposes exactly
    quarter = rot_y(math.pi / 2)
    entry = _entry(scan_scale=(1.0, 1.3, 0.8), obj_R=quarter)
    _check_exact(entry)


@pytest.mark.parametrize("mutate, path", [
    (lambda e: e["aligned_models"][0]["trs"].update(rotation=[1, 0, 0]),
     "aligned_models[0].trs.rotation"),
    (lambda e: e["aligned_models"][0]["trs"].update(scale=[1, -1, 1]),
     "aligned_models[0].trs.scale"),
    (lambda e: e["aligned_models"][0]["trs"].update(translation=[0, "a", 0]),
     "aligned_models[0].trs.translation"),
    (lambda e: e["aligned_models"][0].update(sym="__SYM_WEIRD"), "aligned_models[0].sym"),
    (lambda e: e["aligned_models"][0].pop("id_cad"), "aligned_models[0].id_cad"),
    (lambda e: e["aligned_models"][0].update(bbox=[1, 2]), "aligned_models[0].bbox"),
    (lambda e: e.pop("aligned_models"), "aligned_models"),
    (lambda e: e["trs"].update(rotation=[0, 0, 0, 0]), "trs.rotation"),
    (lambda e: e.pop("trs"), "trs"),
])
def test_bad_entry(mutate, path):
    entry = copy.deepcopy(_entry())
    mutate(entry)
    with pytest.raises(InputError) as info:
        scan2cad_entry_to_scene(entry, "bad.json")
    assert info.value.path == path and info.value.file == "bad.json"


def test_integer_catid_and_default_sym():
    entry = _entry()
    entry["aligned_models"][0]["catid_cad"] = 3001627
    del entry["aligned_models"][0]["sym"]
    o = scan2cad_entry_to_scene(entry).objects[0]
    assert o.cls == "chair" and o.cad_id == "03001627/abc" and o.symmetry == "none"


def test_load_single_and_list(tmp_path):
    one, other = _entry(), _entry()
    other["id_scan"] = "scene0001_00"
    other["aligned_models"] *= 2
    (tmp_path / "d.json").write_text(json.dumps(one))
    (tmp_path / "l.json").write_text(json.dumps([one, other]))
    (tmp_path / "l1.json").write_text(json.dumps([other]))
    assert load_scan2cad_entry(tmp_path / "d.json").scene == "scene9999_00"
    scene = load_scan2cad_entry(tmp_path / "l.json", scene_id="scene0001_00")
    assert len(scene.objects) == 2 and scene.source == tmp_path / "l.json"
    assert load_scan2cad_entry(tmp_path / "l1.json").scene == "scene0001_00"
    with pytest.raises(InputError, match="scene_id"):
        load_scan2cad_entry(tmp_path / "l.json")
    with pytest.raises(InputError, match="scene7"):
        load_scan2cad_entry(tmp_path / "l.json", scene_id="scene7")


def test_load_errors(tmp_path):
    bad = _entry()
    bad["aligned_models"][0]["trs"]["scale"] = [0, 1, 1]
    bad["id_scan"] = "x"
    (tmp_path / "l.json").write_text(json.dumps([_entry(), bad]))
    with pytest.raises(InputError) as info:
        load_scan2cad_entry(tmp_path / "l.json", scene_id="x")
    assert info.value.path == "[1].aligned_models[0].trs.scale"
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(InputError, match="broken.json: \\$: expected valid JSON"):
        load_scan2cad_entry(tmp_path / "broken.json")
    with pytest.raises(InputError, match="missing.json"):
        load_scan2cad_entry(tmp_path / "missing.json")


# --- real data ---------------------------------------------------------------------------------

CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _to_scan(o, v: np.ndarray) -> np.ndarray:
    """(N, 3) CAD points -> scan frame by the object's t, q, s."""
    return o.t + (v * o.s) @ quat_to_matrix(o.q).T


@pytest.fixture(scope="module")
def scene0470():
    if not S2C.is_dir():
        pytest.skip(f"real data not found at {S2C}")
    return load_scan2cad_entry(S2C / "scene0470_00" / "full_annotations_entry.json")


@pytest.fixture(scope="module")
def scan0470():
    trimesh = pytest.importorskip("trimesh")
    path = S2C / "scene0470_00" / "scene0470_00_vh_clean_2.ply"
    if not path.is_file():
        pytest.skip(f"real data not found at {path}")
    return np.asarray(trimesh.load(path, process=False).vertices)


@needs_data
def test_real_scene0470_objects(scene0470):
    assert scene0470.scene == "scene0470_00" and len(scene0470.objects) == 7
    assert [o.cls for o in scene0470.objects].count("chair") == 5
    syms = {o.cad_id.split("/")[0]: o.symmetry for o in scene0470.objects}
    assert syms["02747177"] == "rot2" and syms["04379243"] == "inf"


@needs_data
def test_real_boxes_inside_scan(scene0470, scan0470):
    lo, hi = scan0470.min(axis=0) - 0.1, scan0470.max(axis=0) + 0.1
    for o in scene0470.objects:
        box = CORNERS * o.extra["bbox"] + o.extra["center"]
        X = _to_scan(o, box)
        assert np.all(X >= lo) and np.all(X <= hi), o.cad_id


@needs_data
def test_real_cad_meshes_agree(scene0470, scan0470):
    from scipy.spatial import cKDTree

    from vid2cad_fg.cad import load_cad

    tree = cKDTree(scan0470)
    for o in scene0470.objects:
        cad = load_cad(DATA / "cads" / f"{o.cad_id}.obj")
        np.testing.assert_allclose(cad.box_center, o.extra["center"], atol=1e-3)
        np.testing.assert_allclose(cad.half_extent, o.extra["bbox"], atol=1e-3)
        # the posed hull vertices lie on the reconstructed scan surface
        dist, _ = tree.query(_to_scan(o, cad.vertices))
        assert np.median(dist) < 0.1, o.cad_id


@needs_data
def test_real_scene0339_rot4():
    scene = load_scan2cad_entry(S2C / "scene0339_00" / "full_annotations_entry.json",
                                scene_id="scene0339_00")
    assert [o.cls for o in scene.objects].count("sofa") == 4
    assert [o.symmetry for o in scene.objects if o.cls == "table"] == ["rot4", "rot4"]
