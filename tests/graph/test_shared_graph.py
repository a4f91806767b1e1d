"""Several objects and camera variables in one graph, through the public face of
``vid2cad_fg.graph``; and the runnable example of docs/factors.md, run as a user would.

The scene is the example's (examples/factors_two_objects.py: two boxes, three cameras,
noise-free detections), loaded from the file so that the test and the documentation show the
same data.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.graph import (
    ObjectKeys,
    ObjectProblem,
    add_object_factors,
    add_weak_priors,
    insert_auxiliaries,
    insert_object_values,
    object_estimate,
)
from vid2cad_fg.graph.factors.centre import centre_rays
from vid2cad_fg.graph.solve import build_graph

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "factors_two_objects.py"


def load_example():
    spec = importlib.util.spec_from_file_location("factors_two_objects", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ex = load_example()


def scene_problems(T_cw: np.ndarray) -> tuple[dict, list[ObjectProblem]]:
    """The example's scene and one ObjectProblem per object, its cameras given as (N, 4, 4)
    world -> camera ``T_cw`` (the estimates the caller has)."""
    scene = ex.make_scene()
    n = len(scene["cameras"])
    problems = []
    for obj, det in zip(scene["objects"], ex.detect(scene)):
        problems.append(ObjectProblem(
            cls="box", symmetry="none", frames=np.arange(n), K=np.tile(ex.K, (n, 1, 1)),
            T_cw=T_cw, size=np.tile([ex.WIDTH, ex.HEIGHT], (n, 1)).astype(float),
            boxes=det["boxes"], centres=det["centres"], scores=np.ones(n),
            rotations=det["rotations"], has_rotation=np.ones(n, bool), scales=det["scales"],
            verts=obj["verts"], box_centre=np.zeros(3)))
    return scene, problems


def perturbed_cameras(scene: dict) -> list[gtsam.Pose3]:
    """Camera 0 exact; cameras 1, 2 turned 2-3 degrees and moved 5-10 cm."""
    offsets = [np.zeros(6), np.r_[np.radians([3.0, -2.0, 1.0]), 0.1, 0.05, -0.05],
               np.r_[np.radians([-2.0, 2.5, -1.5]), -0.05, 0.1, 0.08]]
    return [pose.retract(off) for pose, off in zip(scene["cameras"], offsets)]


def lm(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Values:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-16)
    params.setMaxIterations(200)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


@pytest.mark.parametrize("centre_term", ["angular", "ray", "paper", "reprojection"])
def test_two_objects_and_free_cameras_share_a_graph(centre_term):
    """Two objects under ObjectKeys.for_object(i), three Pose3 cameras; only camera 0 has a
    prior (the gauge). From objects 5 deg / 15 cm / 15 % and cameras 1, 2 up to 3 deg / 10 cm
    off, the object terms alone bring every object and camera back to the truth."""
    cfg = merge(default_config(), {"solver": {"centre_term": centre_term}})
    start_cams = perturbed_cameras(ex.make_scene())
    T_cw = np.stack([p.inverse().matrix() for p in start_cams])
    scene, problems = scene_problems(T_cw)
    keys = [ObjectKeys.for_object(i) for i in range(len(problems))]
    cams = [ex.camera_key(j) for j in range(len(start_cams))]

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for problem, k, obj in zip(problems, keys, scene["objects"]):
        add_object_factors(graph, problem, cfg, keys=k, cameras=cams)
        add_weak_priors(graph, k)
        start_t = obj["t"] + np.array([0.1, -0.1, 0.05])
        insert_object_values(values, obj["R"] @ ex.rot("z", np.radians(5.0)), start_t,
                             obj["s"] * 1.15, k)
        if centre_term == "paper":
            insert_auxiliaries(values, problem, start_t, cfg["solver"]["min_depth"], k)
    graph.add(gtsam.PriorFactorPose3(cams[0], scene["cameras"][0],
                                     gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
    for key, pose in zip(cams, start_cams):
        values.insert(key, pose)
    assert max(ex.errors(scene, keys, values).values()) > 0.05

    result = lm(graph, values)
    err = ex.errors(scene, keys, result)
    # the weak priors (sigma 1e3 rad, 1e4 m, 1e2) move the optimum by ~1e-8
    assert max(err.values()) < 1e-6, err


def test_constant_cameras_build_the_batch_graph():
    """add_object_factors with constant cameras and the default keys, plus the weak priors,
    is build_graph: same factors, same error anywhere."""
    cfg = default_config()
    scene = ex.make_scene()
    T_cw = np.stack([p.inverse().matrix() for p in scene["cameras"]])
    _, (problem, _) = scene_problems(T_cw)
    problem = replace(problem, floor=(np.array([0.0, 0.0, 1.0]), 0.05),
                      layout=(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])))
    mine = gtsam.NonlinearFactorGraph()
    add_object_factors(mine, problem, cfg)
    add_weak_priors(mine)
    batch = build_graph(problem, cfg, *centre_rays(problem.K, problem.T_cw, problem.centres),
                        problem.symmetry)
    assert mine.size() == batch.size() == 9      # centre, R, box, s, floor, layout, 3 weak
    obj = scene["objects"][0]
    values = gtsam.Values()
    R0 = obj["R"] @ ex.rot("z", 0.2)
    insert_object_values(values, R0, obj["t"] + 0.1, obj["s"] * 1.2)
    assert mine.error(values) == batch.error(values) > 0
    for got, want in zip(object_estimate(values), (R0, obj["t"] + 0.1, obj["s"] * 1.2)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("centre_term", ["angular", "paper", "reprojection"])
def test_adding_frames_one_at_a_time_sums_to_the_batch_terms(centre_term):
    """What an online mapper does, "add object i's factors for frame f with camera key X":
    one-detection problems added frame by frame (auxiliaries named by the frame) cost the same
    as the object's whole problem added at once, floor and layout priors included."""
    cfg = merge(default_config(), {"solver": {"centre_term": centre_term}})
    scene = ex.make_scene()
    T_cw = np.stack([p.inverse().matrix() for p in scene["cameras"]])
    _, (problem, _) = scene_problems(T_cw)
    problem = replace(problem, floor=(np.array([0.0, 0.0, 1.0]), 0.05),
                      layout=(np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])))
    keys, cams = ObjectKeys.for_object(7), [ex.camera_key(j) for j in range(problem.n)]
    whole, by_frame = gtsam.NonlinearFactorGraph(), gtsam.NonlinearFactorGraph()
    add_object_factors(whole, problem, cfg, keys=keys, cameras=cams)
    for f in range(problem.n):
        one = replace(problem, **{name: getattr(problem, name)[f:f + 1] for name in (
            "frames", "K", "T_cw", "size", "boxes", "centres", "scores", "rotations",
            "has_rotation", "scales")})
        add_object_factors(by_frame, one, cfg, keys=keys, cameras=[cams[f]], aux_ids=[f])
    obj = scene["objects"][0]
    values = gtsam.Values()
    start_t = obj["t"] + np.array([0.05, 0.1, -0.1])
    insert_object_values(values, obj["R"] @ ex.rot("x", 0.1), start_t, obj["s"] * 0.9, keys)
    if centre_term == "paper":
        insert_auxiliaries(values, problem, start_t, 0.1, keys)
    for key, pose in zip(cams, perturbed_cameras(scene)):
        values.insert(key, pose)
    assert by_frame.error(values) == pytest.approx(whole.error(values), rel=1e-12)
    assert whole.error(values) > 1.0


def test_example_runs_and_recovers_the_truth(tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLE)], cwd=tmp_path, capture_output=True,
                         text=True, check=False)
    assert run.returncode == 0, run.stderr
    assert "recovered the truth: objects and cameras" in run.stdout
    assert "2 objects, 3 cameras" in run.stdout
    assert list(tmp_path.iterdir()) == []          # it writes nothing


def test_graph_package_imports_light():
    """``import vid2cad_fg.graph`` loads no mesh library, simulator, bench runner or torch."""
    code = ("import sys, vid2cad_fg.graph as g; g.ObjectKeys.for_object(1); "
            "print(' '.join(sorted(sys.modules)))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = run.stdout.split()
    assert "vid2cad_fg.graph.solve" in loaded
    heavy = [m for m in loaded if m.split(".")[0] in ("trimesh", "torch", "cv2", "onnxruntime")
             or m.startswith(("vid2cad_fg.kit", "vid2cad_fg.synth", "vid2cad_fg.eval.bench"))]
    assert heavy == []
