"""Greedy 3D clustering of object estimates (paper Sec. 3.4, "Temporal association").

Take the highest-scored estimate, put every estimate of the same class within the translation,
rotation and scale thresholds of it into its cluster, repeat with what is left. Used to merge
track fragments (then re-solved together) and, for the single-frame baselines, to remove
duplicates (keep the top of each cluster).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import defaults
from ..geometry import quat_to_matrix, symmetric_rotation_error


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

    Seeds are taken in descending ``score`` (ties: input order).
    """
    thr = thr or ClusterThresholds()
    order = sorted(range(len(objects)), key=lambda i: (-float(objects[i].get("score") or 0), i))
    left = list(order)
    clusters = []
    while left:
        seed = left.pop(0)
        members = [i for i in left if same_object(objects[seed], objects[i], thr)]
        left = [i for i in left if i not in members]
        clusters.append([seed, *members])
    return clusters
