"""Greedy 3D clustering of object estimates (paper Sec. 3.4, "Temporal association").

Take the highest-scored estimate, put every estimate of the same class within the translation,
rotation and scale thresholds of it into its cluster, repeat with what is left. Used to merge
track fragments (then re-solved together) and, for the single-frame baselines, to remove
duplicates (keep the top of each cluster).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import defaults
from ..core.geometry import quat_to_matrix, symmetric_rotation_error


@dataclass(frozen=True)
class ClusterThresholds:
    """Same-object gates: metres, degrees, and the scale error ``|mean(s / s_ref) - 1|``
    (defaults: the ``merge`` section of configs/default.yaml)."""

    t: float = defaults("merge")["t"]
    r_deg: float = defaults("merge")["r_deg"]
    s: float = defaults("merge")["s"]


def same_object(a: dict, b: dict, thr: ClusterThresholds) -> bool:
    """True if object dicts ``a`` and ``b`` (class, t, q, s, symmetry) are within ``thr``.

    ``b`` is compared with ``a`` under ``a``'s symmetry label.
    """
    if a["class"] != b["class"]:
        return False
    if np.linalg.norm(np.subtract(a["t"], b["t"])) > thr.t:
        return False
    s_err = abs(float(np.mean(np.divide(b["s"], a["s"]))) - 1.0)
    if s_err > thr.s:
        return False
    r_err = symmetric_rotation_error(quat_to_matrix(b["q"]), quat_to_matrix(a["q"]),
                                     a.get("symmetry") or "none")
    return bool(np.degrees(r_err) <= thr.r_deg)


def cluster_objects(objects: list[dict], thr: ClusterThresholds | None = None) -> list[list[int]]:
    """Greedy clusters of object dicts, as lists of indices; each list starts with its seed.

    Seeds are taken in descending ``score`` (ties: input order). Only the estimates that a
    k-d tree of the translations finds within ``thr.t`` of a seed are tested with
    :func:`same_object` (the same clusters as testing all, in near-linear time).
    """
    thr = thr or ClusterThresholds()
    order = sorted(range(len(objects)), key=lambda i: (-float(objects[i].get("score") or 0), i))
    rank = {i: r for r, i in enumerate(order)}
    near = _neighbours(objects, thr.t)
    alive = set(order)
    clusters = []
    for seed in order:
        if seed not in alive:
            continue
        alive.discard(seed)
        cands = sorted((i for i in near(seed) if i in alive), key=rank.__getitem__)
        members = [i for i in cands if same_object(objects[seed], objects[i], thr)]
        alive.difference_update(members)
        clusters.append([seed, *members])
    return clusters


def _neighbours(objects: list[dict], radius: float):
    """``near(i)``: indices whose translation may lie within ``radius`` of object ``i``'s
    (a superset: the exact gate is :func:`same_object`'s)."""
    t = np.array([o["t"] for o in objects], dtype=float).reshape(-1, 3)
    if len(objects) < 32 or not np.all(np.isfinite(t)):
        return lambda i: range(len(objects))
    from scipy.spatial import cKDTree

    tree = cKDTree(t)
    r = radius * (1 + 1e-9) + 1e-12
    return lambda i: tree.query_ball_point(t[i], r)
