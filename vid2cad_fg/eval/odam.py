"""ODAM's detection metric: 3D box IoU precision / recall / F1 (Li et al., ICCV 2021).

Every object's 3D box is its CAD model's axis-aligned canonical box moved by the 9-DoF pose.
A prediction is a true positive when it is matched, one to one and greedily in descending
score, to a ground-truth box of the same benchmark class with IoU at or above the threshold.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from ..core.geometry import quat_to_matrix
from ..core.types import ObjectPose, Scene
from .scan2cad import benchmark_class

IOU_THRESHOLDS = (0.25, 0.5, 0.7)
UNIT_BOX = (np.full(3, -0.5 / np.sqrt(3)), np.full(3, 0.5 / np.sqrt(3)))
BoxOf = Callable[[ObjectPose], tuple[np.ndarray, np.ndarray]]


def box_corners(obj: ObjectPose, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) world corners of the canonical box ``[lo, hi]`` (each (3,)) under the pose."""
    grid = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    local = lo + grid * (hi - lo)
    return obj.t + local @ (quat_to_matrix(obj.q) * obj.s).T


def box_halfspaces(obj: ObjectPose, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(6, 4) halfspaces ``A x + b <= 0`` of the posed box (scipy's HalfspaceIntersection form)."""
    R = quat_to_matrix(obj.q)
    centre = obj.t + R @ (obj.s * (lo + hi) / 2)
    half = obj.s * (hi - lo) / 2
    rows = []
    for k in range(3):
        n = R[:, k]
        rows.append(np.r_[n, -(n @ centre) - half[k]])
        rows.append(np.r_[-n, n @ centre - half[k]])
    return np.array(rows)


def box_iou(a: ObjectPose, box_a, b: ObjectPose, box_b) -> float:
    """IoU of two oriented 3D boxes (``box_*`` = (lo, hi) canonical corners, each (3,))."""
    va = float(np.prod(a.s * (box_a[1] - box_a[0])))
    vb = float(np.prod(b.s * (box_b[1] - box_b[0])))
    ca, cb = box_corners(a, *box_a), box_corners(b, *box_b)
    ra = np.linalg.norm(ca - ca.mean(0), axis=1).max()
    rb = np.linalg.norm(cb - cb.mean(0), axis=1).max()
    if np.linalg.norm(ca.mean(0) - cb.mean(0)) >= ra + rb:
        return 0.0
    inter = _intersection_volume(np.vstack([box_halfspaces(a, *box_a),
                                            box_halfspaces(b, *box_b)]))
    return inter / (va + vb - inter) if inter > 0 else 0.0


def _intersection_volume(halfspaces: np.ndarray) -> float:
    """Volume of ``{x : A x + b <= 0}`` for (m, 4) halfspaces; 0 when (nearly) empty."""
    A, b = halfspaces[:, :3], halfspaces[:, 3]
    norms = np.linalg.norm(A, axis=1)
    # Chebyshev centre: maximise r with A x + r |A| <= -b
    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[A, norms], b_ub=-b,
                  bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if not res.success or res.x[3] < 1e-9:
        return 0.0
    try:
        points = HalfspaceIntersection(halfspaces, res.x[:3]).intersections
        return float(ConvexHull(points).volume)
    except (QhullError, ValueError):
        return 0.0


def odam_metrics(gt: Scene, pred: Scene, box_of: BoxOf | None = None,
                 thresholds: tuple[float, ...] = IOU_THRESHOLDS) -> dict:
    """Counts and precision / recall / F1 at each IoU threshold for one scene.

    ``box_of(obj) -> (lo, hi)`` gives an object's canonical box (default: the unit-diagonal
    cube of docs/formats.md, for CAD-less objects).
    """
    box_of = box_of or (lambda _o: UNIT_BOX)
    iou = _iou_matrix(gt, pred, box_of)
    out = {}
    for thr in thresholds:
        tp = _greedy_tp(pred, iou, thr)
        out[f"{thr:g}"] = _prf(tp, len(pred.objects), len(gt.objects))
    return out


def _iou_matrix(gt: Scene, pred: Scene, box_of: BoxOf) -> np.ndarray:
    """(G, P) IoU of every same-class pair (0 across classes)."""
    out = np.zeros((len(gt.objects), len(pred.objects)))
    for i, g in enumerate(gt.objects):
        for j, p in enumerate(pred.objects):
            if benchmark_class(g.cls) == benchmark_class(p.cls):
                out[i, j] = box_iou(g, box_of(g), p, box_of(p))
    return out


def _greedy_tp(pred: Scene, iou: np.ndarray, thr: float) -> int:
    used: set[int] = set()
    for j in sorted(range(len(pred.objects)), key=lambda j: -(pred.objects[j].score or 0.0)):
        fits = [i for i in range(iou.shape[0]) if i not in used and iou[i, j] >= thr]
        if fits:
            used.add(max(fits, key=lambda i: iou[i, j]))
    return len(used)


def _prf(tp: int, n_pred: int, n_gt: int) -> dict:
    p = tp / n_pred if n_pred else 0.0
    r = tp / n_gt if n_gt else 0.0
    return {"tp": tp, "n_pred": n_pred, "n_gt": n_gt, "precision": p, "recall": r,
            "f1": 2 * p * r / (p + r) if p + r else 0.0}


def aggregate_odam(per_scene: list[dict]) -> dict:
    """Sum the counts of :func:`odam_metrics` results over scenes, then recompute P/R/F1."""
    out = {}
    for key in per_scene[0] if per_scene else []:
        tp = sum(s[key]["tp"] for s in per_scene)
        n_pred = sum(s[key]["n_pred"] for s in per_scene)
        n_gt = sum(s[key]["n_gt"] for s in per_scene)
        out[key] = _prf(tp, n_pred, n_gt)
    return out
