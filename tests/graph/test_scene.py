"""Camera poses as variables: the scene graph of graph/scene.py through ``solve``."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from tests.graph.helpers import (
    assert_jacobians_close,
    key_dims,
    linearized_blocks,
    numerical_factor_jacobians,
)
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.errors import ConfigError
from vid2cad_fg.eval.scan2cad import evaluate
from vid2cad_fg.graph.drift import drift_key, walk_factor
from vid2cad_fg.graph.factors.base import ObjectKeys
from vid2cad_fg.graph.factors.floor import floor_factor
from vid2cad_fg.graph.scene import (
    add_camera_factors,
    camera_covariances,
    camera_key,
    floor_key,
    insert_camera_values,
    keep_unimproved,
    keyed_floor_factor,
    moved_with_cameras,
    object_of,
    refine_scene,
    scene_graph,
)
from vid2cad_fg.io import parse_detections, parse_scene
from vid2cad_fg.kit.synth.drift import DriftModel, drift_poses, drifted_trajectory, pose_errors
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.pipeline import _batch, object_solver, solve

ROOT = Path(__file__).resolve().parents[2]
GIVEN = {"association": {"mode": "given"}, "solver": {"workers": 1}}


def refine(**cameras) -> dict:
    """GIVEN with the cameras refined (``cameras`` overrides of that section)."""
    return {**GIVEN, "cameras": {"refine": True, **cameras}}


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("clean")
    video = generate(folder, seed=2, n_objects=3, n_frames=12, profile="clean")
    return folder, video


@pytest.fixture(scope="module")
def drifted(tmp_path_factory):
    """A low-noise video whose given poses drift (seed 1: the drift visibly moves objects)."""
    folder = tmp_path_factory.mktemp("drifted")
    video = generate(folder, seed=1, n_objects=4, n_frames=20, profile="low")
    return video, parse_detections(drift_poses(video.detections, seed=1), base_dir=folder)


def camera_poses(result) -> np.ndarray:
    return np.stack([np.asarray(c["camera_to_world"]) for c in result.cameras])


def object_error(result, scene: dict) -> float:
    """Mean distance (m) of each object's CAD origin from its ground truth (given
    association: the track id is the ground-truth object's id)."""
    truth = {o["id"]: np.asarray(o["t"]) for o in scene["objects"]}
    return float(np.mean([np.linalg.norm(np.asarray(o["t"]) - truth[o["track_ids"][0]])
                          for o in result.objects]))


def test_exact_poses_change_nothing(clean):
    """Noise-free detections and exact poses: the plain solve is at the truth and the joint
    solve keeps objects and cameras there; every per-object field is written as before."""
    folder, video = clean
    ds = parse_detections(video.detections, base_dir=folder)
    plain, refined = solve(ds, GIVEN), solve(ds, refine())
    assert plain.cameras is None and "cameras" not in plain.to_json()
    assert [c["frame"] for c in refined.cameras] == [f.index for f in ds.frames]
    np.testing.assert_allclose(camera_poses(refined), video.poses, atol=1e-5)
    assert len(refined.objects) == len(plain.objects) == 3
    for a, b in zip(plain.objects, refined.objects):
        assert set(a) == set(b) and a["status"] == b["status"] == "converged"
        assert (a["class"], a["frames"], a["on_floor"]) == (b["class"], b["frames"], b["on_floor"])
        np.testing.assert_allclose(b["t"], a["t"], atol=1e-4)
        np.testing.assert_allclose(np.abs(np.dot(a["q"], b["q"])), 1.0, atol=1e-7)
        np.testing.assert_allclose(b["s"], a["s"], rtol=1e-4)


def test_stiff_camera_priors_give_the_batch_solution(drifted):
    """With priors far tighter than the detections the cameras cannot move, and with the
    floor height fixed (``floor_sigma_m`` 0) the scene graph falls apart into the per-object
    graphs: the batch solution, on noisy data, with
    the scene priors on (the joint solve makes the batch's prior decisions: an object that
    already satisfied its priors and was not solved under them stays so)."""
    _, ds = drifted
    cfg = merge(default_config(), GIVEN)
    problems, _ = _batch(ds, cfg, False, object_solver("fg"), [])
    assert any(p.floor is not None and not p.priors_solved for p in problems)
    assert any(p.floor is not None and p.priors_solved for p in problems)
    stiff = {**GIVEN, "cameras": {"refine": True, "jitter_rotation_deg": 1e-5,
                                  "jitter_translation_m": 1e-6, "walk_rotation_deg": 1e-5,
                                  "walk_translation_m": 1e-6, "floor_sigma_m": 0.0}}
    plain, refined = solve(ds, GIVEN), solve(ds, stiff)
    np.testing.assert_allclose(camera_poses(refined),
                               np.stack([f.camera.camera_to_world for f in ds.frames]),
                               atol=1e-6)
    assert len(plain.objects) == len(refined.objects) == 4
    for a, b in zip(plain.objects, refined.objects):
        assert (a["on_floor"], a["status"]) == (b["on_floor"], b["status"])
        np.testing.assert_allclose(b["t"], a["t"], atol=1e-3)    # the prior re-solve's
        np.testing.assert_allclose(b["s"], a["s"], rtol=1e-3)    #   looser stopping rule
        assert 0.99 * a["cost"] <= b["cost"] <= a["cost"] * (1 + 1e-9)   # converged further


def test_exact_poses_keep_the_accuracy_on_noisy_data(tmp_path):
    """Exact poses, noisy detections, default sigmas, scene priors on: the cameras may move
    within their priors to fit the detections' noise, and the objects with them, but by no
    more than the noise (centimetres), and no object's accuracy is lost."""
    video = generate(tmp_path, seed=3, n_objects=5, n_frames=20, profile="medium")
    ds = parse_detections(video.detections, base_dir=tmp_path)
    plain, refined = solve(ds, GIVEN), solve(ds, refine())
    gt = parse_scene(video.scene)
    before = evaluate(gt, parse_scene(plain.to_json()))
    after = evaluate(gt, parse_scene(refined.to_json()))
    assert after.global_average() >= before.global_average()
    t, r = pose_errors(camera_poses(refined), video.poses)
    assert t.max() < 0.03 and r.max() < 1.0
    assert len(plain.objects) == len(refined.objects)
    for a, b in zip(plain.objects, refined.objects):
        assert a["on_floor"] == b["on_floor"]
        assert np.linalg.norm(np.subtract(a["t"], b["t"])) < 0.1


def test_exact_poses_refined_equal_the_plain_solve(tmp_path):
    """Exact poses, noisy detections (a video where the joint solve's cameras fit the noise
    and move objects by up to 9 cm): an object whose frames the refined cameras do not make
    agree better keeps its plain pose moved with its cameras, so every object stays within
    2 cm of the plain solve, at its accuracy; without the check (cameras.check_objects
    false) some object moves by more than 5 cm."""
    video = generate(tmp_path, seed=11, n_objects=5, n_frames=20, profile="medium")
    ds = parse_detections(video.detections, base_dir=tmp_path)
    plain = solve(ds, GIVEN)

    def moved(result) -> np.ndarray:
        assert len(result.objects) == len(plain.objects)
        return np.array([np.linalg.norm(np.subtract(a["t"], b["t"]))
                         for a, b in zip(plain.objects, result.objects)])

    refined, unchecked = solve(ds, refine()), solve(ds, refine(check_objects=False))
    assert moved(refined).max() < 0.02 and moved(unchecked).max() > 0.05
    for a, b in zip(plain.objects, refined.objects):
        assert a["on_floor"] == b["on_floor"]
        np.testing.assert_allclose(b["s"], a["s"], rtol=0.02)
    gt = parse_scene(video.scene)
    assert evaluate(gt, parse_scene(refined.to_json())).global_average() == \
        evaluate(gt, parse_scene(plain.to_json())).global_average()


def test_refinement_reduces_camera_and_object_errors(drifted):
    video, ds = drifted
    plain, refined = solve(ds, GIVEN), solve(ds, refine())
    given = np.stack([f.camera.camera_to_world for f in ds.frames])
    (t0, r0), (t1, r1) = pose_errors(given, video.poses), pose_errors(camera_poses(refined),
                                                                      video.poses)
    assert t1.mean() < 0.85 * t0.mean() and r1.mean() < 0.9 * r0.mean()
    assert object_error(refined, video.scene) < 0.8 * object_error(plain, video.scene)


def test_camera_factors_priors_and_odometry():
    """Frame k's prior sigma grows as sqrt(prior^2 + k drift^2); the between-factor holds
    the given relative motion (zero error at the given poses): ``model: odometry``."""
    cams = {**default_config()["cameras"], "model": "odometry"}
    poses = [gtsam.Pose3(gtsam.Rot3.Yaw(0.1 * k), np.array([0.3 * k, 0.0, 1.0])).matrix()
             for k in range(3)]
    graph = gtsam.NonlinearFactorGraph()
    add_camera_factors(graph, np.array([4, 9, 20]), np.stack(poses), cams)
    assert graph.size() == 5                    # 3 priors, 2 between-factors
    values = gtsam.Values()
    for k, T in enumerate(poses):                  # keyed by position, not by index
        values.insert(camera_key(k), gtsam.Pose3(T))
    assert graph.error(values) == pytest.approx(0.0, abs=1e-18)
    moved = gtsam.Values(values)
    moved.update(camera_key(2), gtsam.Pose3(poses[2]).retract(np.r_[0, 0, 0, 0.01, 0, 0]))
    prior_sigma = np.sqrt(cams["prior_translation_m"] ** 2 + 2 * cams["drift_translation_m"] ** 2)
    want = 0.5 * (0.01 / prior_sigma) ** 2 + 0.5 * (0.01 / cams["odometry_translation_m"]) ** 2
    assert graph.error(moved) == pytest.approx(want, rel=1e-6)


def _poses(rng: np.random.Generator, n: int) -> list[gtsam.Pose3]:
    return [gtsam.Pose3.Expmap(rng.normal(0.0, 0.6, 6)) for _ in range(n)]


def test_walk_factor_jacobians_match_numerical():
    """The walk step's analytic Jacobians against central differences; a key given twice
    is refused (frame 1's step, where ``Y_0`` is ``X_0``, is a built-in between-factor)."""
    rng = np.random.default_rng(4)
    X0, X1, Y1, Y2, X2 = _poses(rng, 5)
    values = gtsam.Values()
    for key, pose in ((camera_key(0), X0), (camera_key(1), X1), (camera_key(2), X2),
                      (drift_key(1), Y1), (drift_key(2), Y2)):
        values.insert(key, pose)
    sigmas = np.r_[np.full(3, 0.01), np.full(3, 0.02)]
    factor = walk_factor([camera_key(1), camera_key(2), drift_key(1), drift_key(2)], sigmas)
    blocks, _ = linearized_blocks(factor, values, [6] * 4)
    analytic = [np.diag(sigmas) @ A for A in blocks]          # unwhiten
    assert_jacobians_close(numerical_factor_jacobians(factor, values), analytic, rtol=1e-5)
    assert np.abs(factor.unwhitenedError(values)).max() > 0.1      # far from zero
    with pytest.raises(ValueError, match="four distinct keys"):
        walk_factor([camera_key(0), camera_key(1), camera_key(0), drift_key(1)], sigmas)


def test_walk_factor_twins_the_between_factor():
    """With the true cameras held, the walk step is BetweenFactorPose3(Y1, Y2) at their
    relative motion; with the estimates held, minus BetweenFactorPose3(X1, X2) at the
    estimates' relative motion: same errors, same Jacobian blocks (up to the sign)."""
    rng = np.random.default_rng(5)
    X1, X2, Y1, Y2 = _poses(rng, 4)
    keys = [camera_key(1), camera_key(2), drift_key(1), drift_key(2)]
    values = gtsam.Values()
    for key, pose in zip(keys, (X1, X2, Y1, Y2)):
        values.insert(key, pose)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.01), np.full(3, 0.02)])
    factor = walk_factor(keys, noise.sigmas())
    blocks, b = linearized_blocks(factor, values, [6] * 4)
    on_y = gtsam.BetweenFactorPose3(keys[2], keys[3], X1.between(X2), noise)
    on_x = gtsam.BetweenFactorPose3(keys[0], keys[1], Y1.between(Y2), noise)
    np.testing.assert_allclose(factor.unwhitenedError(values), on_y.unwhitenedError(values),
                               atol=1e-12)
    np.testing.assert_allclose(factor.unwhitenedError(values), -on_x.unwhitenedError(values),
                               atol=1e-12)
    (Ay, by), (Ax, _) = (linearized_blocks(f, values, [6, 6]) for f in (on_y, on_x))
    np.testing.assert_allclose(np.hstack(blocks[2:]), np.hstack(Ay), atol=1e-9)
    np.testing.assert_allclose(np.hstack(blocks[:2]), -np.hstack(Ax), atol=1e-9)
    np.testing.assert_allclose(b, by, atol=1e-9)
    assert factor.error(values) == pytest.approx(on_y.error(values), rel=1e-12)


def test_drift_model_solve_recovers_the_truth():
    """A trajectory drifted by the simulator's model (walk and jitter): zero cost at the
    given poses with X = Y = G; with the true cameras known (tight priors on X, standing in
    for strong object terms) the solve recovers the drifting estimates Y without their
    jitter (the simulator's H, drawn again without jitter), far closer than the given poses;
    with priors on X at the truth as loose as the jitter (2 cm, 1.1 deg) the cameras come
    closer to the truth than the given poses (which they also fit)."""
    n = 30
    truth = np.stack([gtsam.Pose3(gtsam.Rot3.Yaw(0.05 * k), np.array([0.08 * k, 0.02 * k,
                                                                       1.5])).matrix()
                      for k in range(n)])
    model = DriftModel(walk_m=0.005, walk_deg=0.2, jitter_m=0.03, jitter_deg=1.5)
    given = drifted_trajectory(truth, np.random.default_rng(3), model)
    smooth = drifted_trajectory(truth, np.random.default_rng(3),
                                DriftModel(model.walk_m, model.walk_deg, 0.0, 0.0))
    cams = {**default_config()["cameras"], "walk_rotation_deg": 0.2 / np.sqrt(3),
            "walk_translation_m": 0.005 / np.sqrt(3), "jitter_rotation_deg": 1.5 / np.sqrt(3),
            "jitter_translation_m": 0.03 / np.sqrt(3)}
    frames = np.arange(n)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    add_camera_factors(graph, frames, given, cams)
    insert_camera_values(values, given, given, cams)
    assert graph.size() == 2 * n - 1 and set(key_dims(values)) == \
        {camera_key(k) for k in range(n)} | {drift_key(k) for k in range(1, n)}
    assert graph.error(values) == pytest.approx(0.0, abs=1e-18)
    errors = {}
    for sigma in (1e-4, 0.02):
        known = gtsam.NonlinearFactorGraph(graph)
        for k in range(n):
            known.add(gtsam.PriorFactorPose3(camera_key(k), gtsam.Pose3(truth[k]),
                                             gtsam.noiseModel.Isotropic.Sigma(6, sigma)))
        out = gtsam.LevenbergMarquardtOptimizer(known, values).optimize()
        X = np.stack([out.atPose3(camera_key(k)).matrix() for k in range(n)])
        Y = np.stack([X[0]] + [out.atPose3(drift_key(k)).matrix() for k in range(1, n)])
        errors[sigma] = pose_errors(X, truth), pose_errors(Y, smooth)
    (tx, rx), (ty, ry) = errors[1e-4]
    (t0, r0), (tg, rg) = pose_errors(given, smooth), pose_errors(given, truth)
    assert tx.max() < 1e-3 and ty.mean() < 0.6 * t0.mean() and ry.mean() < 0.6 * r0.mean()
    (tx, rx), _ = errors[0.02]
    assert tx.mean() < 0.8 * tg.mean() and rx.mean() < 0.8 * rg.mean()


def _floor_values(R: gtsam.Rot3, centre: np.ndarray, log_s: np.ndarray, height: float,
                  keys: ObjectKeys) -> gtsam.Values:
    values = gtsam.Values()
    values.insert(keys.rot, R)
    values.insert(keys.centre, centre)
    values.insert(keys.logscale, log_s)
    values.insert(floor_key(), np.array([height]))
    return values


def test_keyed_floor_factor_jacobians_and_twin():
    """The floor prior with the height a variable: analytic Jacobians against central
    differences, and at any height the built-in-free twin floor_factor at that constant
    height (same error, same object blocks; the height's block is minus the centre's along
    up)."""
    rng = np.random.default_rng(8)
    verts = rng.uniform(-0.5, 0.5, (40, 3))
    up = np.array([0.0, 0.0, 1.0])
    keys = ObjectKeys.for_object(3)
    values = _floor_values(gtsam.Rot3.Ypr(0.4, 0.1, -0.05), np.array([1.0, 2.0, 0.9]),
                           np.array([0.1, -0.2, 0.05]), 0.03, keys)
    factor = keyed_floor_factor(verts, up, 2.0, 1.0, keys, floor_key())
    twin = floor_factor(verts, up, 0.03, 2.0, 1.0, keys=keys)
    assert factor.error(values) == pytest.approx(twin.error(values), rel=1e-12) and \
        factor.error(values) > 0.01
    np.testing.assert_allclose(factor.unwhitenedError(values), twin.unwhitenedError(values))
    blocks, _ = linearized_blocks(factor, values, [3, 3, 3, 1])
    twin_blocks, _ = linearized_blocks(twin, values, [3, 3, 3])
    for a, b in zip(blocks[:3], twin_blocks):
        np.testing.assert_allclose(a, b, atol=1e-12)
    np.testing.assert_allclose(blocks[3], -blocks[1] @ up[:, None], atol=1e-12)
    assert abs(factor.unwhitenedError(values)[0]) < 1.0      # quadratic: Huber weight 1
    sigma = np.sqrt(1.0 / 2.0)                                # robust_noise's: unwhiten
    assert_jacobians_close(numerical_factor_jacobians(factor, values),
                           [b * sigma for b in blocks], rtol=1e-5)


def test_the_floor_height_is_a_variable_of_the_scene_graph(drifted):
    """``floor_sigma_m`` > 0: one floor height variable at the batch's height, which every
    floored object's prior holds (none of them on a constant floor); 0: no variable."""
    cfg, problems, results, frames, poses, joint = _batch_scene(drifted[1])
    floored = [i for i in joint if problems[i].floor is not None and problems[i].priors_solved]
    assert floored
    for sigma, want in ((0.2, True), (0.0, False)):
        c = merge(cfg, {"cameras": {"floor_sigma_m": sigma}})
        graph, values = scene_graph(problems, results, joint, frames, poses, c)
        assert values.exists(floor_key()) == want
        on_h = [graph.at(k) for k in range(graph.size()) if floor_key() in list(graph.at(k).keys())]
        assert len(on_h) == (len(floored) + 1 if want else 0)        # + its prior
        if want:
            height = problems[floored[0]].floor[1]
            assert values.atVector(floor_key())[0] == pytest.approx(height)


def test_floored_objects_that_disagree_on_the_floor_height_are_warned_of(drifted, caplog):
    """One floor variable for the scene: an object offered another height (not from the
    scene pass) joins it with a warning; agreeing heights give none."""
    cfg, problems, results, frames, poses, joint = _batch_scene(drifted[1])
    floored = [i for i in joint if problems[i].floor is not None and problems[i].priors_solved]
    assert len(floored) >= 2
    c = merge(cfg, {"cameras": {"floor_sigma_m": 0.2}})
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg.graph.scene"):
        scene_graph(problems, results, joint, frames, poses, c)
    assert not caplog.records
    up, height = problems[floored[1]].floor
    moved = list(problems)
    moved[floored[1]] = replace(problems[floored[1]], floor=(up, height + 0.3))
    with caplog.at_level(logging.WARNING, logger="vid2cad_fg.graph.scene"):
        scene_graph(moved, results, joint, frames, poses, c)
    (rec,) = caplog.records
    assert f"floor height {height + 0.3:.3f} m joins the scene's {height:.3f} m" in rec.getMessage()


def test_a_floor_height_variable_is_recovered():
    """Objects whose bases stand at 0.12 m, their centres known (priors), a floor prior at
    0 with a loose sigma: the solve puts the floor height at their base."""
    verts = np.array([[x, y, z] for x in (-0.4, 0.4) for y in (-0.3, 0.3) for z in (-0.5, 0.5)])
    up = np.array([0.0, 0.0, 1.0])
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    tight = gtsam.noiseModel.Isotropic.Sigma(3, 1e-4)
    for i in range(3):
        keys = ObjectKeys.for_object(i)
        centre = np.array([i, 1.0, 0.62])
        graph.add(keyed_floor_factor(verts, up, 1.0, 0.05, keys, floor_key()))
        graph.add(gtsam.PriorFactorRot3(keys.rot, gtsam.Rot3(), tight))
        graph.add(gtsam.PriorFactorPoint3(keys.centre, centre, tight))
        graph.add(gtsam.PriorFactorVector(keys.logscale, np.zeros(3), tight))
        values.insert(keys.rot, gtsam.Rot3())
        values.insert(keys.centre, centre)
        values.insert(keys.logscale, np.zeros(3))
    graph.add(gtsam.PriorFactorVector(floor_key(), np.zeros(1),
                                      gtsam.noiseModel.Isotropic.Sigma(1, 1.0)))
    values.insert(floor_key(), np.zeros(1))
    out = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    assert out.atVector(floor_key())[0] == pytest.approx(0.12, abs=2e-3)


def test_an_object_moves_rigidly_with_its_cameras():
    """One world-frame motion of every camera moves the object by it exactly; two motions
    average (centre: the mean of the moved centres; rotation: the chordal mean)."""
    R = gtsam.Rot3.Ypr(0.3, -0.2, 0.1).matrix()
    centre = np.array([2.0, 1.0, 0.5])
    M = gtsam.Pose3(gtsam.Rot3.Yaw(0.05), np.array([0.1, -0.02, 0.03])).matrix()
    R1, c1 = moved_with_cameras(np.stack([M, M, M]), R, centre)
    np.testing.assert_allclose(R1, M[:3, :3] @ R, atol=1e-12)
    np.testing.assert_allclose(c1, M[:3, :3] @ centre + M[:3, 3], atol=1e-12)
    R0, c0 = moved_with_cameras(np.stack([np.eye(4), np.eye(4)]), R, centre)
    np.testing.assert_allclose(R0, R, atol=1e-12)
    np.testing.assert_allclose(c0, centre, atol=1e-12)
    A = gtsam.Pose3(gtsam.Rot3.Yaw(0.04), np.array([0.02, 0.0, 0.0])).matrix()
    B = gtsam.Pose3(gtsam.Rot3.Yaw(-0.04), np.array([-0.02, 0.0, 0.0])).matrix()
    R2, c2 = moved_with_cameras(np.stack([A, B]), R, centre)
    np.testing.assert_allclose(R2, R, atol=1e-12)            # opposite turns cancel
    want = 0.5 * (A[:3, :3] @ centre + B[:3, :3] @ centre)
    np.testing.assert_allclose(c2, want, atol=1e-12)


def _batch_scene(ds):
    """The given-association config, the batch's problems and results of ``ds``, its (T,)
    frame indices and (T, 4, 4) given poses, and every object as joint."""
    cfg = merge(default_config(), GIVEN)
    problems, results = _batch(ds, cfg, False, object_solver("fg"), [])
    frames = np.array([f.index for f in ds.frames])
    poses = np.stack([f.camera.camera_to_world for f in ds.frames])
    return cfg, problems, results, frames, poses, list(range(len(problems)))


def test_objects_whose_terms_do_not_improve_keep_their_pose_to_their_cameras(drifted):
    """keep_unimproved puts back exactly the objects whose own terms' cost fell by less
    than min_improvement, at their batch pose moved with their cameras (so with unmoved
    cameras at the batch pose); the others keep the joint solution; off: nothing."""
    cfg, problems, results, frames, poses, joint = _batch_scene(drifted[1])
    graph, values = scene_graph(problems, results, joint, frames, poses, cfg)
    out = gtsam.Values(values)                       # a fake "joint solution": object 0 and
    k0, k1 = ObjectKeys.for_object(0), ObjectKeys.for_object(1)      # 1 moved, cameras not
    out.update(k0.centre, values.atPoint3(k0.centre) + np.array([0.3, 0.0, 0.0]))
    out.update(k1.centre, values.atPoint3(k1.centre) + np.array([0.0, 0.2, 0.0]))
    cams = {**cfg["cameras"], "check_objects": True, "min_improvement": 0.1}
    kept_values, kept = keep_unimproved(graph, values, out, joint, problems, frames, cams)
    assert kept == joint                              # moving away only costs, none improved
    for i in joint:
        keys = ObjectKeys.for_object(i)
        np.testing.assert_allclose(kept_values.atPoint3(keys.centre),
                                   values.atPoint3(keys.centre), atol=1e-12)
    off, none = keep_unimproved(graph, values, out, joint, problems, frames,
                                {**cams, "check_objects": False})
    assert none == [] and np.allclose(off.atPoint3(k0.centre), out.atPoint3(k0.centre))
    better = gtsam.Values(out)                        # the batch solutions themselves improved
    for i in joint:                                  # ... from a start moved off them
        keys = ObjectKeys.for_object(i)
        better.update(keys.centre, values.atPoint3(keys.centre))
    moved = gtsam.Values(values)
    moved.update(k0.centre, values.atPoint3(k0.centre) + np.array([0.3, 0.0, 0.0]))
    _, kept = keep_unimproved(graph, moved, better, joint, problems, frames, cams)
    assert 0 not in kept and kept == joint[1:]


def test_object_of_keys():
    keys = ObjectKeys.for_object(7)
    assert {object_of(k) for k in (keys.rot, keys.centre, keys.logscale, keys.kappa(3),
                                   keys.beta(12))} == {7}
    assert object_of(camera_key(7)) is None


def test_refine_needs_method_fg(clean):
    folder, video = clean
    ds = parse_detections(video.detections, base_dir=folder)
    with pytest.raises(ConfigError, match="cameras.refine needs solver.method fg"):
        solve(ds, {"cameras": {"refine": True}, "solver": {"method": "single-frame"}})


def test_cameras_validate_against_the_schema(clean):
    jsonschema = pytest.importorskip("jsonschema")
    folder, video = clean
    doc = solve(parse_detections(video.detections, base_dir=folder),
                refine()).to_json()
    schema = json.loads((ROOT / "vid2cad_fg" / "schemas" / "alignments.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    validator.validate(json.loads(json.dumps(doc)))
    parse_scene(doc)                               # the reader takes it (no unknown-key warning)
    doc["cameras"][0]["camera_to_world"] = doc["cameras"][0]["camera_to_world"][:3]
    assert not validator.is_valid(doc)


def test_cli_solve_refine_cameras(clean, tmp_path):
    folder, video = clean
    (folder / "detections.json").write_text(json.dumps(video.detections))
    out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "solve",
                          str(folder / "detections.json"), "-o", "al.json", "--refine-cameras",
                          "--association", "given"], cwd=tmp_path, capture_output=True,
                         text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert "refined 12 camera poses ('cameras' in al.json)" in out.stdout
    doc = json.loads((tmp_path / "al.json").read_text())
    assert doc["config"]["cameras"]["refine"] is True
    assert [c["frame"] for c in doc["cameras"]] == [f["index"] for f in video.detections["frames"]]
    np.testing.assert_allclose(np.array([c["camera_to_world"] for c in doc["cameras"]]),
                               video.poses, atol=1e-5)


def test_frame_indices_are_labels_the_chain_follows_the_file(tmp_path):
    """Any unique integers may index the frames (negative, descending): the cameras are keyed
    by position and chained in the file's order, so relabelled frames refine the same."""
    video = generate(tmp_path, seed=1, n_objects=4, n_frames=20, profile="low")
    doc = drift_poses(video.detections, seed=1)
    det = parse_detections(doc, base_dir=tmp_path)
    n = len(doc["frames"])
    for k, frame in enumerate(doc["frames"]):
        frame["index"] = -10 * k - 7                 # negative, descending, not contiguous
    a, b = solve(det, refine()), solve(parse_detections(doc, base_dir=tmp_path), refine())
    assert [c["frame"] for c in b.cameras] == [-10 * k - 7 for k in range(n)]
    assert np.allclose(camera_poses(a), camera_poses(b), atol=1e-6)
    for x, y in zip(a.objects, b.objects):
        assert np.allclose(x["t"], y["t"], atol=1e-6)


def test_the_cameras_uncertainty_enters_the_covariances(drifted):
    """The covariance the cameras (and the floor height) add (free minus held, from the
    scene graph) is positive semi-definite, grows the translation variance, and vanishes
    with stiff camera priors and a fixed floor."""
    cfg, problems, results, frames, poses, joint = _batch_scene(drifted[1])
    stiff = merge(cfg, {"cameras": {"jitter_rotation_deg": 1e-4, "jitter_translation_m": 1e-5,
                                    "walk_rotation_deg": 1e-4, "walk_translation_m": 1e-5,
                                    "floor_sigma_m": 0.0}})
    added = {}
    for name, c in (("default", cfg), ("stiff", stiff)):
        graph, values = scene_graph(problems, results, joint, frames, poses, c)
        added[name] = camera_covariances(graph, values, joint)
        assert sorted(added[name]) == joint
    for i in joint:
        a, b = added["default"][i], added["stiff"][i]
        assert np.linalg.eigvalsh(a).min() > -1e-9 * np.trace(a)
        assert np.trace(a[3:6, 3:6]) > 1e-6                 # (m^2): centimetres at least
        assert np.abs(b).max() < 1e-3 * np.abs(a).max()
    refined = refine_scene(problems, results, frames, poses,
                           merge(cfg, {"solver": {"covariance": True}}))
    assert all(r.covariance is not None and r.covariance.shape == (9, 9)
               for r in refined.results)
