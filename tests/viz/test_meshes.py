"""CAD libraries for drawing: which one is used, and their meshes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from tests.tolerances import ROUNDING
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.types import CadModelRef, ObjectPose
from vid2cad_fg.io.detections import load_cad_models
from vid2cad_fg.viz.meshes import canonical_box_mesh, object_transform, resolve_library


def library_file(tmp_path):
    (tmp_path / "cads").mkdir()
    trimesh.creation.box(extents=[1.0, 2.0, 3.0]).export(tmp_path / "cads" / "b.obj")
    path = tmp_path / "cad_models.json"
    path.write_text(json.dumps([{"id": "b", "class": "cabinet", "path": "cads/b.obj"},
                                {"id": "x", "class": "chair"}]))
    return path


def test_library_order_and_meshes(tmp_path) -> None:
    path = library_file(tmp_path)
    models = load_cad_models(path)
    assert models[0].path == (tmp_path / "cads" / "b.obj").resolve() and models[1].path is None
    lib, where = resolve_library(path, None, None)
    assert str(path) in where
    np.testing.assert_allclose(np.ptp(lib.mesh("b").vertices, axis=0), [1, 2, 3])
    assert len(lib.mesh("x").faces) == 12 and len(lib.mesh("x").edges) == 12   # a box
    lib, where = resolve_library(None, [CadModelRef("b", "cabinet", models[0].path)], tmp_path)
    assert "detections" in where and lib.has_file("b")
    lib, where = resolve_library(None, None, tmp_path)          # tmp_path/cad_models.json
    assert str(path) in where
    lib, where = resolve_library(None, None, tmp_path / "cads")
    assert "canonical boxes" in where and not lib.has_file("b")
    (tmp_path / "bad.json").write_text(json.dumps([{"id": "b", "class": "c", "path": "no.obj"}]))
    with pytest.raises(InputError, match=r"bad.json: \[0\].path|bad.json: cad_models\[0\].path"):
        load_cad_models(tmp_path / "bad.json")


def test_canonical_box_and_transform() -> None:
    box = canonical_box_mesh()
    np.testing.assert_allclose(np.linalg.norm(np.ptp(box.vertices, axis=0)), 1.0)
    obj = ObjectPose("chair", np.array([1.0, 2, 3]), np.array([0.0, 0, 1, 0]),
                     np.array([2.0, 1, 1]))
    T = object_transform(obj)                  # 180 deg about y, then x scaled by 2
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0] + T[:3, 3], [-1, 2, 3], atol=ROUNDING)
