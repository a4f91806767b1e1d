"""Real CAD models (a CAD index) and real Scan2CAD room layouts (skip without the data)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.kit.synth.conftest import need_data
from tests.tolerances import NUMERIC
from vid2cad_fg.cad.mesh import load_cad
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.geometry import project_points, quat_to_matrix
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.io.scan2cad import load_scan2cad_entry
from vid2cad_fg.kit.synth import generate


@pytest.fixture(scope="module")
def index():
    return need_data("cads", "cads.json")


def _entry(scene: str):
    return need_data("scan2cad", scene, "full_annotations_entry.json")


def test_cad_index_models_are_used_by_absolute_path(tmp_path, index):
    video = generate(tmp_path, seed=0, n_objects=6, n_frames=20, cad_index=index)
    doc = video.detections
    paths = {m["id"]: m["path"] for m in doc["cad_models"]}
    assert len(paths) == 48 and all(p.startswith("/") for p in paths.values())
    assert not (tmp_path / "cads").exists()           # nothing copied, nothing procedural
    n = 0
    for frame in doc["frames"]:
        T_cw = np.linalg.inv(np.asarray(frame["camera_to_world"]))
        for det in frame["detections"]:
            gt = video.scene["objects"][det["track_id"]]
            cad = load_cad(paths[gt["cad_id"]])
            R, t, s = quat_to_matrix(gt["q"]), np.asarray(gt["t"]), np.asarray(gt["s"])
            uv = project_points(np.asarray(frame["K"]), T_cw, t + cad.vertices @ (R * s).T)
            assert np.abs(np.r_[uv.min(0), uv.max(0)] - det["box"]).max() < 1e-6
            n += 1
    assert n > 10
    parse_detections(doc, base_dir=tmp_path, cad_roots=[index.parent])
    with pytest.raises(InputError, match="--cad-root"):     # outside the file's folder
        parse_detections(doc, base_dir=tmp_path)


def test_scan2cad_layout_with_its_cads(tmp_path, index):
    entry = _entry("scene0470_00")
    truth = load_scan2cad_entry(entry)
    video = generate(tmp_path, seed=0, n_frames=30, cad_index=index, layout=entry)
    assert video.scene["scene"] == "scene0470_00"
    objs = video.scene["objects"]
    assert len(objs) == len(truth.objects) == 7
    for o, a in zip(objs, truth.objects):
        assert o["cad_id"] == a.cad_id                            # all 6 CADs are indexed
        assert np.allclose(o["t"], a.t) and np.allclose(o["s"], a.s)
        assert abs(abs(np.dot(o["q"], a.q)) - 1) < 1e-9
    assert video.room.contains(video.poses[:, :2, 3], 0.0).all()
    assert sum(o["n_detected"] >= 2 for o in objs) >= 5
    parse_scene(video.scene)


def test_scan2cad_layout_without_cads_uses_fitted_standins(tmp_path):
    entry = _entry("scene0339_00")
    truth = load_scan2cad_entry(entry)
    video = generate(tmp_path, seed=1, n_frames=30, layout=entry)
    for obj, a in zip(video.objects, truth.objects):
        assert obj.cad_id.startswith("synth/") and obj.cls == a.cls
        R = quat_to_matrix(a.q)
        centre = a.t + R @ (a.s * np.asarray(a.extra["center"]))
        assert np.allclose(obj.centre_world(), centre, atol=NUMERIC)
        size = 2 * np.asarray(a.extra["bbox"]) * a.s
        fitted = obj.s * obj.model.extent
        assert np.allclose(fitted, size, rtol=NUMERIC)
        if a.symmetry == "rot4":
            assert obj.symmetry == "rot4"
    paths = [m["path"] for m in video.detections["cad_models"]]
    assert all((tmp_path / p).is_file() for p in paths)
