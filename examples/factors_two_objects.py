"""Two CAD objects and three camera poses in ONE gtsam graph, built from scratch.

Run it: ``python examples/factors_two_objects.py`` (prints a summary, exits 0 when the solve
recovers the truth). It uses only numpy, gtsam and :mod:`vid2cad_fg.graph` (see
docs/factors.md for the conventions):

1. makes a noise-free scene with numpy: two boxes (rotation, box centre, per-axis scale) and
   three cameras ``T_wc`` (camera -> world, x right, y down, z forward) looking at them;
2. "detects" each object in each camera: the projected box centre (pixels), the 2D box of
   the projected corners, the CAD -> camera rotation and the scale;
3. builds one graph: per object, the centre-ray, rotation, box and scale terms on that
   object's keys (``ObjectKeys.for_object(i)``) and on the cameras' ``Pose3`` keys; per
   camera a prior (tight on camera 0, which fixes the world frame; loose on the others);
4. starts every object and cameras 1, 2 away from the truth and solves with
   Levenberg-Marquardt, then asserts that objects and cameras are back at the truth.
"""

from __future__ import annotations

import gtsam
import numpy as np

from vid2cad_fg.graph import (
    ObjectKeys,
    box_factor,
    box_mask,
    centre_ray_factor,
    insert_object_values,
    object_estimate,
    rotation_factor,
    scale_factor,
)

WIDTH, HEIGHT = 640, 480
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
# term weights and Huber thresholds (the package defaults, configs/default.yaml)
CENTRE = {"min_depth": 0.1, "weight": 7.0, "threshold": 0.01, "ref_depth": 2.5}  # metres
ROTATION = {"weight": 1.0, "threshold": 0.3}                              # Frobenius
BOX = {"near": 0.05, "weight": 10.0, "threshold": 0.004}                  # image widths
SCALE = {"weight": 0.3, "threshold": 0.02}                                # scale units
TOLERANCE = 1e-9            # metres, radians and relative scale of the recovered truth


def camera_key(j: int) -> int:
    """Key of camera j's Pose3 variable (``T_wc``)."""
    return gtsam.symbol("x", j)


def rot(axis: str, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about world axis ``x``, ``y`` or ``z``."""
    return {"x": gtsam.Rot3.Rx, "y": gtsam.Rot3.Ry, "z": gtsam.Rot3.Rz}[axis](angle).matrix()


def look_at(position: np.ndarray, target: np.ndarray) -> gtsam.Pose3:
    """``T_wc`` of a camera at ``position`` looking at ``target``, world up = +z."""
    z = (target - position) / np.linalg.norm(target - position)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return gtsam.Pose3(gtsam.Rot3(np.stack([x, np.cross(z, x), z], axis=1)), position)


def make_scene() -> dict:
    """Two boxes and three cameras.

    Objects: ``R`` (3, 3) CAD -> world, ``t`` (3,) world box centre, ``s`` (3,) scale,
    ``verts`` (8, 3) CAD corners about the box centre (CAD units). Cameras: ``Pose3`` T_wc.
    """
    boxes = [np.array([0.5, 0.4, 0.3]), np.array([0.3, 0.5, 0.25])]       # CAD half-extents
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    objects = [
        {"R": rot("z", 0.4) @ rot("x", 0.1), "t": np.array([-0.6, 0.0, 0.4]),
         "s": np.array([1.2, 0.8, 1.0])},
        {"R": rot("z", -1.1) @ rot("y", 0.15), "t": np.array([0.7, 0.3, 0.5]),
         "s": np.array([0.9, 1.1, 1.3])},
    ]
    for obj, half in zip(objects, boxes):
        obj["verts"] = corners * half
    target = np.array([0.05, 0.15, 0.45])
    cameras = [look_at(target + np.array([3.0 * np.sin(a), -3.0 * np.cos(a), 0.9]), target)
               for a in np.radians([-30.0, 5.0, 40.0])]
    return {"objects": objects, "cameras": cameras}


def project(pose: gtsam.Pose3, X: np.ndarray) -> np.ndarray:
    """(M, 2) pixels of (M, 3) world points in the camera ``pose`` (T_wc)."""
    T_cw = pose.inverse().matrix()
    q = (X @ T_cw[:3, :3].T + T_cw[:3, 3]) @ K.T
    return q[:, :2] / q[:, 2:]


def detect(scene: dict) -> list[dict]:
    """Per object, stacked over the cameras: centres (N, 2), boxes (N, 4) px, rotations
    (N, 3, 3) CAD -> camera, scales (N, 3)."""
    dets = []
    for obj in scene["objects"]:
        world = obj["t"] + (obj["verts"] * obj["s"]) @ obj["R"].T
        uv = [project(pose, world) for pose in scene["cameras"]]
        dets.append({
            "centres": np.stack([project(pose, obj["t"][None])[0] for pose in scene["cameras"]]),
            "boxes": np.stack([np.concatenate([p.min(0), p.max(0)]) for p in uv]),
            "rotations": np.stack([pose.rotation().matrix().T @ obj["R"]
                                   for pose in scene["cameras"]]),
            "scales": np.tile(obj["s"], (len(scene["cameras"]), 1)),
        })
    return dets


def add_object(graph: gtsam.NonlinearFactorGraph, keys: ObjectKeys, verts: np.ndarray,
               det: dict, cams: list[int]) -> None:
    """The four terms of one object, on its keys and the cameras' Pose3 keys."""
    n = len(cams)
    Ks = np.tile(K, (n, 1, 1))
    size = np.tile([WIDTH, HEIGHT], (n, 1)).astype(float)
    graph.add(centre_ray_factor(Ks, cams, det["centres"], CENTRE["min_depth"], CENTRE["weight"],
                                CENTRE["threshold"], CENTRE["ref_depth"], keys=keys))
    graph.add(rotation_factor(cams, det["rotations"], "none", **ROTATION, keys=keys))
    mask = box_mask(det["boxes"], size[:, 0], size[:, 1], "amodal", 2.0)
    graph.add(box_factor(verts, Ks, cams, det["boxes"], mask, BOX["near"], BOX["weight"],
                         BOX["threshold"], np.tile(size, (1, 2)), keys=keys))
    graph.add(scale_factor(det["scales"], **SCALE, keys=keys))


def add_camera_priors(graph: gtsam.NonlinearFactorGraph, cameras: list[gtsam.Pose3]) -> None:
    """Camera 0 pinned (it fixes the world frame), cameras 1, 2 loosely held (sigmas
    [omega rad, v m], gtsam's Pose3 tangent order)."""
    for j, pose in enumerate(cameras):
        sigmas = np.full(6, 1e-4) if j == 0 else np.array([0.1] * 3 + [0.3] * 3)
        graph.add(gtsam.PriorFactorPose3(camera_key(j), pose,
                                         gtsam.noiseModel.Diagonal.Sigmas(sigmas)))


def initial_values(scene: dict, keys: list[ObjectKeys]) -> gtsam.Values:
    """Objects 5 degrees, 15 cm and 15 % off; cameras 1, 2 3 degrees and 10 cm off."""
    values = gtsam.Values()
    for obj, k in zip(scene["objects"], keys):
        R0 = obj["R"] @ rot("z", np.radians(5.0))
        insert_object_values(values, R0, obj["t"] + [0.1, -0.1, 0.05], obj["s"] * 1.15, k)
    for j, pose in enumerate(scene["cameras"]):
        off = np.zeros(6) if j == 0 else np.concatenate([np.radians([3.0, -2.0, 1.0]),
                                                         [0.1, 0.05, -0.05]])
        values.insert(camera_key(j), pose.retract(off))
    return values


def errors(scene: dict, keys: list[ObjectKeys], values: gtsam.Values) -> dict:
    """Largest error over objects (rotation rad, centre m, relative scale) and cameras."""
    out = {"R": 0.0, "t": 0.0, "s": 0.0, "camera": 0.0}
    for obj, k in zip(scene["objects"], keys):
        R, t, s = object_estimate(values, k)
        out["R"] = max(out["R"], np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(obj["R"].T @ R))))
        out["t"] = max(out["t"], np.linalg.norm(t - obj["t"]))
        out["s"] = max(out["s"], np.abs(s / obj["s"] - 1).max())
    for j, pose in enumerate(scene["cameras"]):
        out["camera"] = max(out["camera"], np.abs(pose.localCoordinates(
            values.atPose3(camera_key(j)))).max())
    return out


def main() -> int:
    scene = make_scene()
    keys = [ObjectKeys.for_object(i) for i in range(len(scene["objects"]))]
    cams = [camera_key(j) for j in range(len(scene["cameras"]))]
    graph = gtsam.NonlinearFactorGraph()
    for obj, k, det in zip(scene["objects"], keys, detect(scene)):
        add_object(graph, k, obj["verts"], det, cams)
    add_camera_priors(graph, scene["cameras"])

    start = initial_values(scene, keys)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-16)
    params.setMaxIterations(200)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
    result = optimizer.optimize()

    before, after = errors(scene, keys, start), errors(scene, keys, result)
    print(f"graph: {graph.size()} factors, {result.size()} variables "
          f"({len(keys)} objects, {len(cams)} cameras)")
    print(f"LM: {optimizer.iterations()} iterations, cost {graph.error(start):.4g} -> "
          f"{graph.error(result):.3g}")
    for name, unit in (("R", "rad"), ("t", "m"), ("s", "rel"), ("camera", "rad|m")):
        print(f"  max {name:6s} error {before[name]:.2e} -> {after[name]:.2e} {unit}")
    assert all(after[name] < TOLERANCE for name in after), after
    print("recovered the truth: objects and cameras")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
