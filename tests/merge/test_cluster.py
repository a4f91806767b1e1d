"""Greedy 3D clustering of object estimates (vid2cad_fg/merge/cluster.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.merge.cluster import ClusterThresholds, Estimate, cluster_objects, same_object


def est(cls="chair", t=(0.0, 0.0, 0.0), yaw_deg=0.0, s=(1.0, 1.0, 1.0), score=0.9,
        symmetry="none", axis=None) -> Estimate:
    """An estimate from an object dict as alignments.json holds it (the keys clustering
    reads; ``symmetry`` None reads as ``none``)."""
    R = rot_y(np.radians(yaw_deg)) if axis is None else axis
    return Estimate.from_json({"class": cls, "t": list(t), "q": matrix_to_quat(R).tolist(),
                               "s": list(s), "score": score, "symmetry": symmetry})


def rot_x(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


THR = ClusterThresholds()


def test_default_thresholds_are_the_papers():
    assert (THR.t, THR.r_deg, THR.s) == (0.40, 40.0, 0.40)


@pytest.mark.parametrize("dx, same", [(0.0, True), (0.39, True), (0.41, False)])
def test_translation_threshold(dx, same):
    assert same_object(est(), est(t=(dx, 0.0, 0.0)), THR) is same
    assert same_object(est(), est(t=(0.0, 0.0, dx)), THR) is same


@pytest.mark.parametrize("deg, same", [(0.0, True), (39.0, True), (41.0, False)])
def test_rotation_threshold(deg, same):
    assert same_object(est(), est(yaw_deg=deg), THR) is same
    assert same_object(est(), est(axis=rot_x(deg)), THR) is same


@pytest.mark.parametrize("ratio, same", [(1.0, True), (1.39, True), (1.41, False),
                                         (0.61, True), (0.59, False)])
def test_scale_threshold(ratio, same):
    assert same_object(est(s=(0.5, 0.8, 1.0)), est(s=(0.5 * ratio, 0.8 * ratio, ratio)),
                       THR) is same


def test_scale_error_is_the_mean_ratio():
    # per-axis errors that cancel in the mean ratio pass (the Scan2CAD scale metric)
    assert same_object(est(s=(1, 1, 1)), est(s=(1.5, 0.5, 1.0)), THR)


def test_different_classes_never_cluster():
    assert not same_object(est("chair"), est("table"), THR)
    assert cluster_objects([est("chair"), est("table")]) == [[0], [1]]


@pytest.mark.parametrize("symmetry, yaw, same", [
    ("none", 180.0, False), ("rot2", 180.0, True), ("rot2", 90.0, False),
    ("rot4", 90.0, True), ("rot4", 270.0, True), ("rot4", 45.0, False),
    ("inf", 137.0, True), ("inf", 63.0, True)])
def test_rotation_with_the_seeds_symmetry(symmetry, yaw, same):
    a = est(symmetry=symmetry)
    assert same_object(a, est(yaw_deg=yaw), THR) is same


def test_symmetry_about_other_axes_does_not_count():
    assert not same_object(est(symmetry="inf"), est(axis=rot_x(90.0)), THR)
    assert same_object(est(symmetry="inf"), est(axis=rot_x(30.0)), THR)


def test_the_seeds_symmetry_label_decides():
    # b's own label is not used: a symmetric b against an asymmetric seed is a different pose
    assert not same_object(est(), est(yaw_deg=180.0, symmetry="rot2"), THR)
    assert same_object(est(symmetry="rot2"), est(yaw_deg=180.0), THR)
    assert not same_object(est(symmetry=None), est(yaw_deg=180.0), THR)


def test_seed_is_the_highest_score_and_comes_first():
    objs = [est(score=0.3), est(t=(0.1, 0, 0), score=0.9), est(t=(0.2, 0, 0), score=0.5)]
    assert cluster_objects(objs) == [[1, 2, 0]]


def test_greedy_not_transitive():
    # a chain 0.3 m apart: the seed takes its neighbour, the far end starts its own cluster
    objs = [est(t=(0.0, 0, 0), score=0.9), est(t=(0.3, 0, 0), score=0.8),
            est(t=(0.6, 0, 0), score=0.7)]
    assert cluster_objects(objs) == [[0, 1], [2]]
    objs[1] = replace(objs[1], score=0.95)      # the middle one seeds and takes both ends
    assert cluster_objects(objs) == [[1, 0, 2]]


def test_clusters_in_seed_score_order_ties_by_input_order():
    objs = [est("table", score=0.5), est("sofa", score=0.8), est("chair", score=0.5),
            est("bed", score=None)]
    assert cluster_objects(objs) == [[1], [0], [2], [3]]


def test_every_index_exactly_once():
    rng = np.random.default_rng(3)
    objs = [est(str(rng.choice(["chair", "table"])), t=tuple(rng.uniform(0, 1, 3)),
                yaw_deg=float(rng.uniform(0, 90)), s=tuple(rng.uniform(0.5, 1.5, 3)),
                score=float(rng.uniform())) for _ in range(40)]
    clusters = cluster_objects(objs, ClusterThresholds(t=0.3, r_deg=30, s=0.3))
    flat = [i for c in clusters for i in c]
    assert sorted(flat) == list(range(40))
    for c in clusters:
        assert all(same_object(objs[c[0]], objs[i], ClusterThresholds(0.3, 30, 0.3))
                   for i in c[1:])
        assert all(objs[c[0]].score >= objs[i].score for i in c)


def test_custom_thresholds_and_empty_input():
    tight = ClusterThresholds(t=0.05, r_deg=5.0, s=0.05)
    assert cluster_objects([est(), est(t=(0.1, 0, 0))], tight) == [[0], [1]]
    assert cluster_objects([est(), est(t=(0.1, 0, 0))]) == [[0, 1]]
    assert cluster_objects([]) == []


def _brute_clusters(objects, thr):
    order = sorted(range(len(objects)), key=lambda i: (-objects[i].score, i))
    left, clusters = list(order), []
    while left:
        seed = left.pop(0)
        members = [i for i in left if same_object(objects[seed], objects[i], thr)]
        left = [i for i in left if i not in members]
        clusters.append([seed, *members])
    return clusters


@pytest.mark.parametrize("seed", [0, 1])
def test_indexed_clusters_equal_the_all_pairs_clusters(seed):
    rng = np.random.default_rng(seed)
    objects = [Estimate(str(rng.choice(["chair", "sofa"])), rng.uniform(0, 3, 3),
                        matrix_to_quat(rot_y(rng.uniform(0, 0.8))), rng.uniform(0.8, 1.2, 3),
                        "none", float(rng.choice([0.5, 0.9]))) for _ in range(150)]
    thr = ClusterThresholds()
    clusters = cluster_objects(objects, thr)
    assert clusters == _brute_clusters(objects, thr)
    assert any(len(c) > 1 for c in clusters)
