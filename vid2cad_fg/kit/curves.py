"""Accuracy as a function of one error threshold (the paper's Fig. 5).

For translation, rotation and scale separately, a ground-truth object counts as found when
a same-class prediction has that one error within the threshold (the other two are free);
matching stays greedy and one-to-one in descending score.
"""

from __future__ import annotations

import numpy as np

from ..core.types import Scene
from ..eval.scan2cad import aggregate, evaluate, pair_errors

SWEEPS = {
    "translation": ("t", np.linspace(0.0, 0.5, 26)),     # metres
    "rotation": ("r_deg", np.linspace(0.0, 45.0, 31)),   # degrees
    "scale": ("s", np.linspace(0.0, 0.5, 26)),           # fraction
}


def accuracy_curves(pairs: list[tuple[Scene, Scene]]) -> dict:
    """Class- and global-average accuracy per threshold for each error type.

    Args:
        pairs: (ground truth, prediction) scenes.

    Returns:
        ``{kind: {"thresholds": [...], "class_average": [...], "global_average": [...]}}``.
    """
    errors = [pair_errors(gt, pred) for gt, pred in pairs]
    out = {}
    for kind, (key, grid) in SWEEPS.items():
        cls_avg, glob_avg = [], []
        for thr in grid:
            limits = {"t_thr": np.inf, "r_thr": np.inf, "s_thr": np.inf}
            limits[{"t": "t_thr", "r_deg": "r_thr", "s": "s_thr"}[key]] = float(thr)
            res = aggregate([evaluate(gt, pred, errors=err, **limits)
                             for (gt, pred), err in zip(pairs, errors)])
            cls_avg.append(res.class_average())
            glob_avg.append(res.global_average())
        out[kind] = {"thresholds": grid.tolist(), "class_average": cls_avg,
                     "global_average": glob_avg}
    return out
