"""alignments.json as a binary glTF scene (``vid2cad-fg export --glb``), through trimesh.

One node per object, named ``<id>_<class>``, whose transform is the object's 9-DoF pose
``[R diag(s) | t]`` and whose mesh is its CAD in the canonical frame, coloured per object;
ground-truth objects as ``gt_<index>_<class>`` in grey; camera frustums as ``camera_<k>``
line sets (k-th frame from 0). The world frame is the input's (no axis swap to glTF's +y up).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..core.errors import OutputError
from ..core.types import Camera, ObjectPose
from .meshes import Mesh, MeshLibrary, colour, object_transform

GT_RGBA = (160, 160, 160, 255)
CAMERA_RGBA = (40, 40, 40, 255)
FRUSTUM_DEPTH = 0.2   # metres from the camera centre to the drawn image plane


def node_name(obj: ObjectPose, i: int, prefix: str = "") -> str:
    """``<id>_<class>`` (``i`` when the object has no id), with an optional prefix."""
    ident = obj.id if obj.id is not None else i
    return f"{prefix}{ident}_{obj.cls}".replace(" ", "_")


def _trimesh(mesh: Mesh, rgba: Sequence[int]):
    import trimesh

    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    tm.visual.face_colors = np.tile(np.asarray(rgba, dtype=np.uint8), (len(mesh.faces), 1))
    return tm


def frustum_segments(camera: Camera, depth: float = FRUSTUM_DEPTH) -> np.ndarray:
    """(8, 2, 3) world line segments of a camera's frustum: 4 rays and the image rectangle
    at ``depth`` metres."""
    K, w, h = camera.K, camera.width, camera.height
    px = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float)
    rays = np.column_stack([(px[:, 0] - K[0, 2]) / K[0, 0], (px[:, 1] - K[1, 2]) / K[1, 1],
                            np.ones(4)]) * depth
    c2w = camera.camera_to_world
    corners = rays @ c2w[:3, :3].T + c2w[:3, 3]
    apex = np.repeat(c2w[None, :3, 3], 4, axis=0)
    rim = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    return np.concatenate([np.stack([apex, corners], axis=1), rim])


def build_scene(objects: Sequence[ObjectPose], library: MeshLibrary,
                gt: Sequence[ObjectPose] = (), cameras: Sequence[Camera] = ()):
    """A ``trimesh.Scene`` of the objects, the ground truth and the camera frustums."""
    import trimesh

    scene = trimesh.Scene()
    for i, obj in enumerate(objects):
        name = node_name(obj, i)
        rgb = colour(obj.id if isinstance(obj.id, int) else i)
        scene.add_geometry(_trimesh(library.mesh(obj.cad_id), (*rgb, 255)), node_name=name,
                           geom_name=f"{name}_mesh", transform=object_transform(obj))
    for i, obj in enumerate(gt):
        name = f"gt_{i}_{obj.cls}".replace(" ", "_")
        scene.add_geometry(_trimesh(library.mesh(obj.cad_id), GT_RGBA), node_name=name,
                           geom_name=f"{name}_mesh", transform=object_transform(obj))
    for k, cam in enumerate(cameras):
        path = trimesh.load_path(frustum_segments(cam))
        path.colors = np.tile(np.asarray(CAMERA_RGBA, dtype=np.uint8), (len(path.entities), 1))
        scene.add_geometry(path, node_name=f"camera_{k}", geom_name=f"camera_{k}_frustum")
    return scene


def export_glb(path: str | Path, objects: Sequence[ObjectPose], library: MeshLibrary,
               gt: Sequence[ObjectPose] = (), cameras: Sequence[Camera] = ()) -> Path:
    """Write the scene of :func:`build_scene` as a GLB file, atomically; returns the path.

    Raises:
        OutputError: the file cannot be written.
    """
    path = Path(path)
    data = build_scene(objects, library, gt, cameras).export(file_type="glb")
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        tmp.replace(path)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    return path
