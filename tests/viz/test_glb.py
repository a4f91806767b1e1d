"""GLB export: reloaded with trimesh, one node per object carrying its pose."""

from __future__ import annotations

import numpy as np
import trimesh

from tests.tolerances import FLOAT32
from tests.viz.scenes import camera
from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import CadModelRef, ObjectPose
from vid2cad_fg.viz.glb import export_glb, frustum_segments
from vid2cad_fg.viz.meshes import MeshLibrary


def cad_file(tmp_path):
    """A box CAD whose box centre is off its origin, as ShapeNet models are."""
    mesh = trimesh.creation.box(extents=[0.4, 0.8, 0.3])
    mesh.apply_translation([0.1, 0.35, -0.05])
    path = tmp_path / "chair.obj"
    mesh.export(path)
    return path, np.array([0.1, 0.35, -0.05])


def objects(c: np.ndarray) -> list[ObjectPose]:
    out = []
    for k, (yaw, s) in enumerate([(0.3, [1.2, 0.9, 1.1]), (-1.2, [0.7, 0.7, 1.5])]):
        R = rot_y(yaw)
        t = np.array([1.0 + k, 0.2, -2.0 * k])
        obj = ObjectPose("chair", t, matrix_to_quat(R), np.array(s), cad_id="c", id=k + 3)
        obj.extra["box_centre"] = (t + R @ (np.array(s) * c)).tolist()
        out.append(obj)
    return out


def test_nodes_map_the_box_centre_to_the_objects_box_centre(tmp_path) -> None:
    path, c = cad_file(tmp_path)
    library = MeshLibrary([CadModelRef("c", "chair", path)])
    objs = objects(c)
    gt = [ObjectPose("table", np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3))]
    export_glb(tmp_path / "scene.glb", objs, library, gt=gt, cameras=[camera()])
    scene = trimesh.load(tmp_path / "scene.glb")
    nodes = sorted(scene.graph.nodes_geometry)
    assert nodes == ["3_chair", "4_chair", "camera_0", "gt_0_table"]
    for obj in objs:
        T, geom = scene.graph[f"{obj.id}_chair"]
        mesh = scene.geometry[geom]
        box_c = mesh.bounds.mean(axis=0)                 # the CAD's box centre, CAD frame
        np.testing.assert_allclose(box_c, c, atol=FLOAT32)
        np.testing.assert_allclose(T[:3, :3] @ box_c + T[:3, 3], obj.extra["box_centre"],
                                   atol=1e-5)
    T, geom = scene.graph["gt_0_table"]
    assert np.allclose(T, np.eye(4)) and len(scene.geometry[geom].faces) == 12   # canonical box
    colours = {tuple(scene.geometry[scene.graph[n][1]].visual.main_color[:3])
               for n in ("3_chair", "4_chair", "gt_0_table")}
    assert len(colours) == 3                             # a colour per object, grey truth


def test_frustum_of_a_camera_at_the_origin() -> None:
    seg = frustum_segments(camera(), depth=0.5)
    assert seg.shape == (8, 2, 3)
    np.testing.assert_allclose(seg[:4, 0], 0.0)                     # rays from the centre
    np.testing.assert_allclose(seg[:4, 1, 2], 0.5)                  # to the image plane
    np.testing.assert_allclose(seg[0, 1, :2], [-160 / 250 * 0.5, -120 / 250 * 0.5])
