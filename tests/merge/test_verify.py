"""Merge-and-verify (vid2cad_fg/merge/verify.py): one object seen in two fragments is joined
although its fragment estimates are far apart; two objects are not."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.box_world import CORNERS, Obj, camera_at, make_video, project
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.graph.solve import solve_object
from vid2cad_fg.merge.cluster import ClusterThresholds, Estimate, same_object
from vid2cad_fg.merge.fragments import verify_fragments
from vid2cad_fg.merge.verify import (
    PER_WORKER,
    JointCache,
    PairIndex,
    VerifyGates,
    candidate_pairs,
    half_diagonal,
    join_explains,
    mean_iou,
    projected_boxes,
    verified_merges,
)
from vid2cad_fg.pipeline import problem_for

CFG = merge(default_config(), {"association": {"mode": "auto"}})
NEAR = CFG["solver"]["near_clip"]
GATES = VerifyGates()


def observations(ds, cls: str, frames: range) -> list:
    return [(f.index, f.camera, d) for f in ds.frames if f.index in frames
            for d in f.detections if d.cls == cls]


def fragments(ds, cls: str, parts: list[range]):
    """(problems, own results) of the detections of ``cls`` in each frame range."""
    problems = [problem_for(ds, CFG, observations(ds, cls, r)) for r in parts]
    return problems, [solve_object(p, CFG) for p in problems]


def moved(result, shift: np.ndarray):
    """``result`` with its box centre (and origin) moved by ``shift`` (3,)."""
    return replace(result, centre=result.centre + shift, t=result.t + shift)


@pytest.fixture(scope="module")
def one_chair():
    """A chair seen from the left (frames 0-5) and, after a turn, from the right (6-11)."""
    cams = ([camera_at([-1.0 + 0.1 * i, 0.0, 0.0], 0.3) for i in range(6)]
            + [camera_at([1.0 + 0.1 * i, 0.0, 0.0], -0.3) for i in range(6)])
    chair = Obj("chair", np.array([0.0, 0.2, 3.2]), s=np.array([0.5, 0.8, 0.6]), R=rot_y(0.4))
    ds, _ = make_video([chair], cams)
    return ds, chair


def test_projected_boxes_are_the_bounding_boxes_of_the_corners(one_chair):
    ds, _ = one_chair
    (p,), (r,) = fragments(ds, "chair", [range(12)])
    boxes = projected_boxes(p, r, NEAR)
    for k, frame in enumerate(ds.frames):
        pts, _ = project(frame.camera, r.centre + (r.R @ (r.s * CORNERS).T).T)
        want = np.clip(np.concatenate([pts.min(0), pts.max(0)]), 0, [640, 480, 640, 480])
        np.testing.assert_allclose(boxes[k], want, atol=1e-6)
    assert mean_iou(p, r, NEAR) > 0.99          # noise-free: the solution fits every box


def test_fragments_of_one_object_are_joined_when_the_gates_miss_them(one_chair):
    ds, chair = one_chair
    problems, results = fragments(ds, "chair", [range(6), range(6, 12)])
    # a short fragment's depth is poor: put the second one 0.45 m further along its rays
    ray = results[1].centre - ds.frames[9].camera.world_to_camera[:3, :3].T @ (
        -ds.frames[9].camera.world_to_camera[:3, 3])
    results[1] = moved(results[1], 0.45 * ray / np.linalg.norm(ray))
    a, b = (Estimate.of(p, r) for p, r in zip(problems, results))
    assert not same_object(a, b, ClusterThresholds())
    assert candidate_pairs(problems, results, GATES) == [(0, 1)]
    out_p, out_r = verified_merges(problems, results,
                                   lambda obs: problem_for(ds, CFG, obs),
                                   lambda p: solve_object(p, CFG), GATES, NEAR)
    assert len(out_p) == 1 and out_p[0].n == 12
    assert np.linalg.norm(out_r[0].centre - chair.t) < 0.02


def test_solving_pairs_ahead_in_batches_gives_the_same_joins(one_chair):
    """Four fragments of one chair: with ``width`` 3 the joint solves go in batches of pairs
    with disjoint parts, ahead of their turn; the joins and their solutions are unchanged."""
    ds, _ = one_chair
    problems, results = fragments(ds, "chair", [range(3), range(3, 6), range(6, 9),
                                                range(9, 12)])
    build = lambda obs: problem_for(ds, CFG, obs)
    solve = lambda p: solve_object(p, CFG)
    one_p, one_r = verified_merges(problems, results, build, solve, GATES, NEAR)
    batches = []

    def solve_many(ps):
        batches.append(len(ps))
        return [solve(p) for p in ps]

    out_p, out_r = verified_merges(problems, results, build, solve, GATES, NEAR, solve_many,
                                   width=3)
    assert max(batches) > 1 and len(one_p) < len(problems)
    assert [p.frames.tolist() for p in out_p] == [p.frames.tolist() for p in one_p]
    for a, b in zip(out_r, one_r):
        assert np.array_equal(a.t, b.t) and np.array_equal(a.q, b.q) and a.cost == b.cost


def test_two_objects_are_not_joined():
    """Two chairs 45 cm apart (beyond the 40 cm gate), each taken from its own half of the
    video."""
    cams = ([camera_at([-0.8 + 0.05 * i, 0.0, 0.0], 0.0) for i in range(6)]
            + [camera_at([0.8 + 0.05 * i, 0.0, 0.0], 0.0) for i in range(6)])
    left = Obj("chair", np.array([-0.225, 0.2, 3.0]), s=np.array([0.5, 0.8, 0.6]))
    right = Obj("chair", np.array([0.225, 0.2, 3.0]), s=np.array([0.5, 0.8, 0.6]))
    ds, truth = make_video([left, right], cams)
    problems = [problem_for(ds, CFG, [(f.index, f.camera, d) for f in ds.frames
                                      if f.index in r for d in f.detections if truth[id(d)] == j])
                for j, r in ((0, range(6)), (1, range(6, 12)))]
    assert [p.n for p in problems] == [6, 6]
    results = [solve_object(p, CFG) for p in problems]
    assert candidate_pairs(problems, results, GATES) == [(0, 1)]     # close enough to try
    joint = problem_for(ds, CFG, problems[0].observations + problems[1].observations)
    result = solve_object(joint, CFG)
    assert not join_explains(joint, result, list(zip(problems, results)), GATES, NEAR)
    out_p, _ = verified_merges(problems, results, lambda obs: problem_for(ds, CFG, obs),
                               lambda p: solve_object(p, CFG), GATES, NEAR)
    assert len(out_p) == 2


def test_fragments_with_a_shared_frame_or_another_class_are_never_tried(one_chair):
    ds, _ = one_chair
    problems, results = fragments(ds, "chair", [range(7), range(6, 12)])
    assert candidate_pairs(problems, results, GATES) == []           # frame 6 in both
    problems, results = fragments(ds, "chair", [range(6), range(6, 12)])
    problems[1] = replace(problems[1], cls="table")
    assert candidate_pairs(problems, results, GATES) == []


def test_radius_gate_grows_with_the_objects(one_chair):
    ds, _ = one_chair
    problems, results = fragments(ds, "chair", [range(6), range(6, 12)])
    results[1] = moved(results[1], np.array([1.0, 0.0, 0.0]))
    assert candidate_pairs(problems, results, GATES) == []           # 1 m: too far for a chair
    big = [replace(r, s=3 * r.s) for r in results]
    assert candidate_pairs(problems, big, GATES) == [(0, 1)]


def test_pipeline_step_reads_the_config(one_chair):
    ds, _ = one_chair
    problems, results = fragments(ds, "chair", [range(6), range(6, 12)])
    results[1] = moved(results[1], np.array([0.0, 0.0, 0.45]))
    build = lambda obs: problem_for(ds, CFG, obs)
    joined, _ = verify_fragments(problems, results, build, lambda p: solve_object(p, CFG), CFG)
    assert len(joined) == 1
    strict = merge(CFG, {"merge": {"verify_radius": 0.01}})
    kept, _ = verify_fragments(problems, results, build, lambda p: solve_object(p, strict),
                               strict)
    assert len(kept) == 2


# --- issue 20: the spatial index finds exactly the brute-force pairs ------------------------

def _fake_objects(n: int, seed: int):
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    verts = np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    problems, results = [], []
    for _ in range(n):
        frames = np.sort(rng.choice(60, size=rng.integers(1, 6), replace=False))
        problems.append(SimpleNamespace(cls=str(rng.choice(["chair", "table"])), frames=frames,
                                        verts=verts * rng.uniform(0.5, 2.0)))
        results.append(SimpleNamespace(centre=rng.uniform(0, 6, 3), s=rng.uniform(0.5, 1.5, 3)))
    return problems, results


def _brute_pairs(problems, results, gates):
    pairs = []
    for i in range(len(problems)):
        for j in range(i + 1, len(problems)):
            a, b = problems[i], problems[j]
            if a.cls != b.cls or np.intersect1d(a.frames, b.frames).size:
                continue
            d = float(np.linalg.norm(results[i].centre - results[j].centre))
            reach = gates.radius * 0.5 * (half_diagonal(a, results[i])
                                          + half_diagonal(b, results[j]))
            if d <= reach:
                pairs.append((d / reach, i, j))
    return [(i, j) for _, i, j in sorted(pairs)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_candidate_pairs_match_the_brute_force_gate(seed):
    problems, results = _fake_objects(120, seed)
    gates = VerifyGates(radius=1.0)
    pairs = candidate_pairs(problems, results, gates)
    assert pairs == _brute_pairs(problems, results, gates) and pairs


def test_the_pairs_of_an_added_object_are_those_a_full_search_finds(one_chair):
    """The index tests an added object against its own class only, and forgets removed ones:
    its pairs are those that testing every pair of the index finds."""
    ds, _ = one_chair
    problems, results = fragments(ds, "chair", [range(3), range(3, 6), range(6, 9),
                                                range(9, 12)])
    problems[1] = replace(problems[1], cls="table")
    index = PairIndex(problems[:3], results[:3], GATES)
    index.remove(2)
    index.add(7, problems[3], results[3])
    index.add(8, replace(problems[2], cls="table"), results[2])
    for key in (0, 1, 7, 8):
        full = [x for x in index.pairs_among(list(index.items)) if key in x[1:]]
        assert sorted(index.pairs_with(key)) == sorted(full)
    assert [x[1:] for x in index.pairs_with(7)] == [(0, 7)]       # not 2 (removed), not 1
    assert [x[1:] for x in index.pairs_with(8)] == [(1, 8)]       # tables: 1 and 8 only


def test_a_batch_of_joint_solves_gives_each_worker_several_pairs():
    """In a pool of n workers a batch holds PER_WORKER x n pairs; in-process, one."""
    solve_many = lambda ps: ps
    assert JointCache({}, None, None, solve_many, 2).width == PER_WORKER * 2 > 2
    assert JointCache({}, None, None, solve_many, lambda: 3).width == PER_WORKER * 3
    assert JointCache({}, None, None, solve_many, 1).width == 1
    assert JointCache({}, None, None, None, 4).width == 1
