"""Greedy 3D clustering of object estimates (paper Sec. 3.4, "Temporal association").

Take the highest-scored estimate, put every estimate of the same class within the translation,
rotation and scale thresholds of it into its cluster, repeat with what is left. Used to merge
track fragments (then re-solved together) and, for the single-frame baselines, to remove
duplicates (keep the top of each cluster).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..core.config import defaults
from ..core.geometry import quat_to_matrix, symmetric_rotation_error

if TYPE_CHECKING:
    from ..graph.problem import ObjectProblem
    from ..graph.solve import ObjectResult


@dataclass(frozen=True)
class ClusterThresholds:
    """Same-object gates: metres, degrees, and the scale error ``|mean(s / s_ref) - 1|``
    (defaults: the ``merge`` section of configs/default.yaml)."""

    t: float = defaults("merge")["t"]
    r_deg: float = defaults("merge")["r_deg"]
    s: float = defaults("merge")["s"]

    @classmethod
    def from_config(cls, cfg: dict) -> ClusterThresholds:
        """The ``merge`` section's ``t``, ``r_deg``, ``s`` of a resolved configuration."""
        m = cfg["merge"]
        return cls(t=float(m["t"]), r_deg=float(m["r_deg"]), s=float(m["s"]))


@dataclass(frozen=True)
class Estimate:
    """One object's pose as the clustering compares it (``x = t + R(q) diag(s) v``).

    Attributes:
        cls: class name. t: (3,) world position of the CAD origin. q: (4,) unit quaternion
        ``[w, x, y, z]``. s: (3,) scale. symmetry: ``none|rot2|rot4|inf``. score: the seed
        order (higher first).
    """

    cls: str
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    symmetry: str = "none"
    score: float = 0.0

    @classmethod
    def of(cls, problem: ObjectProblem, result: ObjectResult) -> Estimate:
        """The estimate of a solved object: an ``ObjectProblem`` and its ``ObjectResult``
        (the score is the mean detection score, as alignments.json writes it)."""
        return cls(problem.cls, np.asarray(result.t, float), np.asarray(result.q, float),
                   np.asarray(result.s, float), problem.symmetry or "none",
                   float(problem.scores.mean()))

    @classmethod
    def from_json(cls, obj: dict) -> Estimate:
        """The estimate of an alignments.json object dict (class, t, q, s, symmetry, score)."""
        return cls(obj["class"], np.asarray(obj["t"], float), np.asarray(obj["q"], float),
                   np.asarray(obj["s"], float), obj.get("symmetry") or "none",
                   float(obj.get("score") or 0))


def same_object(a: Estimate, b: Estimate, thr: ClusterThresholds) -> bool:
    """True if ``a`` and ``b`` are of one class and within ``thr`` of each other.

    ``b`` is compared with ``a`` under ``a``'s symmetry label.
    """
    if a.cls != b.cls:
        return False
    if np.linalg.norm(np.subtract(a.t, b.t)) > thr.t:
        return False
    s_err = abs(float(np.mean(np.divide(b.s, a.s))) - 1.0)
    if s_err > thr.s:
        return False
    r_err = symmetric_rotation_error(quat_to_matrix(b.q), quat_to_matrix(a.q), a.symmetry)
    return bool(np.degrees(r_err) <= thr.r_deg)


def cluster_objects(objects: list[Estimate],
                    thr: ClusterThresholds | None = None) -> list[list[int]]:
    """Greedy clusters of estimates, as lists of indices; each list starts with its seed.

    Seeds are taken in descending ``score`` (ties: input order). Only the estimates that a
    k-d tree of the translations finds within ``thr.t`` of a seed are tested with
    :func:`same_object` (the same clusters as testing all, in near-linear time).
    """
    thr = thr or ClusterThresholds()
    order = sorted(range(len(objects)), key=lambda i: (-objects[i].score, i))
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


def _neighbours(objects: list[Estimate], radius: float):
    """``near(i)``: indices whose translation may lie within ``radius`` of object ``i``'s
    (a superset: the exact gate is :func:`same_object`'s)."""
    t = np.array([o.t for o in objects], dtype=float).reshape(-1, 3)
    if len(objects) < 32 or not np.all(np.isfinite(t)):
        return lambda i: range(len(objects))
    from scipy.spatial import cKDTree

    tree = cKDTree(t)
    r = radius * (1 + 1e-9) + 1e-12
    return lambda i: tree.query_ball_point(t[i], r)
