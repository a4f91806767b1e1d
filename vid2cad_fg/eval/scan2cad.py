"""Scan2CAD alignment accuracy (docs/formats.md, "Scan2CAD accuracy").

A ground-truth object is found when an unused prediction of the same benchmark class is within
0.20 m (CAD origins), 20 degrees (minimised over the GT's symmetry) and 20 % scale error
(``|mean(s / s_gt) - 1|``) at the same time. Predictions are matched greedily in descending
score, one to one; over many scenes the counts are summed before the averages are taken.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.classes import (  # re-exported: the vocabulary lives in io
    BENCHMARK_CLASSES,
    SYNSET_TO_CLASS,  # noqa: F401
    benchmark_class,
    score_order,
)
from ..core.geometry import normalize_symmetry, quat_to_matrix, symmetric_rotation_error
from ..core.types import ObjectPose, Scene

_TABLE_HEADER = (
    "bath", "bookshelf", "cabinet", "chair", "display", "sofa", "table", "trash bin", "other",
)
_HEADER_NAMES = dict(zip(BENCHMARK_CLASSES, _TABLE_HEADER))


def object_errors(pred: ObjectPose, gt: ObjectPose) -> tuple[float, float, float]:
    """(translation error m, rotation error degrees, scale error) of ``pred`` against ``gt``.

    The rotation error is minimised over the GT's symmetric copies (``inf`` exactly, via the
    +y axis); the scale error is ``|mean(s / s_gt) - 1|``.
    """
    t_err = float(np.linalg.norm(np.asarray(pred.t, float) - np.asarray(gt.t, float)))
    sym = normalize_symmetry(gt.symmetry) or "none"
    r_err = symmetric_rotation_error(quat_to_matrix(pred.q), quat_to_matrix(gt.q), sym)
    s_err = abs(float(np.mean(np.asarray(pred.s, float) / np.asarray(gt.s, float))) - 1.0)
    return t_err, math.degrees(r_err), s_err


@dataclass
class ObjectRecord:
    """The outcome for one ground-truth object.

    ``t_err``, ``r_err`` (degrees), ``s_err`` are the errors of the matched prediction, or of
    the closest (translation) same-class prediction when unmatched; None without one.
    """

    gt_index: int
    cls: str
    pred_index: int | None = None
    t_err: float | None = None
    r_err: float | None = None
    s_err: float | None = None
    scene: str | None = None

    def to_json(self) -> dict:
        """Plain-JSON form."""
        return {
            "scene": self.scene, "gt_index": self.gt_index, "class": self.cls,
            "matched": self.pred_index is not None, "pred_index": self.pred_index,
            "t_err": self.t_err, "r_err_deg": self.r_err, "s_err": self.s_err,
        }


@dataclass
class EvalResult:
    """Counts per benchmark class and per-GT records of one scene or of many (summed)."""

    n_gt: dict[str, int] = field(default_factory=dict)
    n_correct: dict[str, int] = field(default_factory=dict)
    objects: list[ObjectRecord] = field(default_factory=list)
    thresholds: dict[str, float] = field(
        default_factory=lambda: {"t": 0.20, "r_deg": 20.0, "s": 0.20})
    scene: str | None = None
    protocol: str = "vid2cad-fg"
    classes: tuple[str, ...] = BENCHMARK_CLASSES
    predictions: list[dict] = field(default_factory=list)   # each prediction's fate
    notes: list[str] = field(default_factory=list)          # where a script would differ
    metrics: dict[str, float] = field(default_factory=dict)  # a protocol's own numbers (%)

    def per_class(self) -> dict[str, float]:
        """Accuracy in [0, 1] of every class with ground truth, in table order."""
        return {c: self.n_correct.get(c, 0) / self.n_gt[c]
                for c in self.classes if self.n_gt.get(c, 0) > 0}

    def class_average(self) -> float:
        """Mean of :meth:`per_class` (absent classes left out); nan without ground truth."""
        acc = self.per_class()
        return sum(acc.values()) / len(acc) if acc else math.nan

    def global_average(self) -> float:
        """Found / all ground-truth objects; nan without ground truth."""
        total = sum(self.n_gt.values())
        return sum(self.n_correct.values()) / total if total else math.nan

    def to_json(self) -> dict:
        """Plain-JSON summary; accuracies are fractions, nan becomes None."""
        per_class = {c: {"n_gt": self.n_gt[c], "n_correct": self.n_correct.get(c, 0),
                         "accuracy": a} for c, a in self.per_class().items()}
        out = {
            "protocol": self.protocol,
            "class_average": _finite_or_none(self.class_average()),
            "global_average": _finite_or_none(self.global_average()),
            "per_class": per_class,
            "objects": [o.to_json() for o in self.objects],
            "thresholds": dict(self.thresholds),
        }
        if self.metrics:
            out["metrics"] = {k: _finite_or_none(v) for k, v in self.metrics.items()}
        if self.predictions:
            out["predictions"] = [dict(p) for p in self.predictions]
        if self.notes:
            out["notes"] = list(self.notes)
        return out

    def format_table(self, method: str = "vid2cad-fg") -> str:
        """Plain-text table in the layout of Vid2CAD's Table 2 (accuracy %, '-' if absent)."""
        acc = self.per_class()
        cells = [f"{100 * acc[c]:.1f}" if c in acc else "-" for c in self.classes]
        counts = [str(self.n_gt.get(c, 0)) for c in self.classes]
        names = [_HEADER_NAMES.get(c, c) for c in self.classes]
        if self.metrics:
            cells += [_pct(v / 100) for v in self.metrics.values()]
            counts += [""] * (len(self.metrics) - 1) + [str(sum(self.n_gt.values()))]
            header = ["Method", *names, *self.metrics]
        else:
            cells += [_pct(self.class_average()), _pct(self.global_average())]
            counts += ["", str(sum(self.n_gt.values()))]
            header = ["Method", *names, "class avg.", "global avg."]
        rows = [header, [method, *cells], ["#GT", *counts]]
        widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
        lines = [" | ".join(v.rjust(w) if i else v.ljust(w)
                            for i, (v, w) in enumerate(zip(r, widths))) for r in rows]
        lines.insert(1, "-+-".join("-" * w for w in widths))
        return "\n".join(lines)


def _finite_or_none(x: float) -> float | None:
    return None if math.isnan(x) else x


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.1f}"


def _passes(err: tuple[float, float, float], thr: tuple[float, float, float]) -> bool:
    return all(e <= t for e, t in zip(err, thr))


def evaluate(gt: Scene, pred: Scene, t_thr: float = 0.20, r_thr: float = 20.0,
             s_thr: float = 0.20, errors: dict | None = None) -> EvalResult:
    """Scan2CAD accuracy of one predicted scene against its ground truth.

    Each prediction in descending score (None = 0, ties in file order) takes the still-unmatched
    same-class GT object with the smallest translation error among those passing all three
    thresholds (``t_thr`` m, ``r_thr`` degrees, ``s_thr`` fraction). ``errors`` may pass in
    :func:`pair_errors` of the same scenes, to sweep thresholds without recomputing them.
    """
    err = pair_errors(gt, pred) if errors is None else errors
    match = greedy_match(pred, err, (t_thr, r_thr, s_thr))
    result = EvalResult(thresholds={"t": t_thr, "r_deg": r_thr, "s": s_thr}, scene=gt.scene)
    for i, g in enumerate(gt.objects):
        c = benchmark_class(g.cls)
        result.n_gt[c] = result.n_gt.get(c, 0) + 1
        result.n_correct[c] = result.n_correct.get(c, 0) + (i in match)
        result.objects.append(_record(i, c, match.get(i), err, gt.scene))
    return result


def pair_errors(gt: Scene, pred: Scene) -> dict[tuple[int, int], tuple[float, float, float]]:
    """``{(gt index, pred index): (t, r, s) errors}`` for every same-class pair."""
    gt_cls = [benchmark_class(o.cls) for o in gt.objects]
    pr_cls = [benchmark_class(o.cls) for o in pred.objects]
    return {(i, j): object_errors(p, g) for j, p in enumerate(pred.objects)
            for i, g in enumerate(gt.objects) if gt_cls[i] == pr_cls[j]}


def greedy_match(pred: Scene, err: dict, thr: tuple[float, float, float]) -> dict[int, int]:
    """``{gt index: pred index}``: greedy one-to-one matching in descending prediction score."""
    order = score_order(pred)
    by_pred: dict[int, list[int]] = {}
    for i, j in err:
        by_pred.setdefault(j, []).append(i)
    match: dict[int, int] = {}
    for j in order:
        fits = [i for i in by_pred.get(j, []) if i not in match and _passes(err[i, j], thr)]
        if fits:
            match[min(fits, key=lambda i: err[i, j][0])] = j
    return match


def _record(i: int, cls: str, j: int | None, err: dict, scene: str | None) -> ObjectRecord:
    """Record of GT ``i``: errors of its match ``j``, else of the closest same-class prediction."""
    if j is None:
        cands = [k for (g, k) in err if g == i]
        if not cands:
            return ObjectRecord(i, cls, scene=scene)
        best = min(cands, key=lambda k: err[i, k][0])
    else:
        best = j
    t, r, s = err[i, best]
    return ObjectRecord(i, cls, j, t, r, s, scene)


def aggregate(results: list[EvalResult]) -> EvalResult:
    """Sum counts over scenes (the benchmark's way) and concatenate the per-GT records.

    Records without a scene name get their result's ``scene``. All results must share
    thresholds (ValueError otherwise).
    """
    out = EvalResult()
    if results:
        out.thresholds = dict(results[0].thresholds)
    for res in results:
        if res.thresholds != out.thresholds:
            raise ValueError(f"cannot aggregate results with thresholds {res.thresholds} "
                             f"and {out.thresholds}")
        for c, n in res.n_gt.items():
            out.n_gt[c] = out.n_gt.get(c, 0) + n
        for c, n in res.n_correct.items():
            out.n_correct[c] = out.n_correct.get(c, 0) + n
        out.objects += [o if o.scene is not None else replace(o, scene=res.scene)
                        for o in res.objects]
    return out


def evaluate_dirs(gt_dir: str | Path, pred_dir: str | Path, load: Callable[[Path], Scene],
                  **thresholds: float) -> EvalResult:
    """Evaluate every ``<scene>.json`` of ``gt_dir`` against ``pred_dir/<scene>.json``.

    ``load`` reads one file into a :class:`Scene`. A GT file without a prediction counts all
    its objects as missed; predictions without GT are ignored. ``thresholds`` are passed to
    :func:`evaluate` (``t_thr``, ``r_thr``, ``s_thr``). Records are named by file stem.
    """
    results = []
    for gt_path in sorted(Path(gt_dir).glob("*.json")):
        pred_path = Path(pred_dir) / gt_path.name
        gt = load(gt_path)
        pred = load(pred_path) if pred_path.is_file() else Scene(objects=[])
        res = evaluate(gt, pred, **thresholds)
        res.scene = gt_path.stem
        res.objects = [replace(o, scene=gt_path.stem) for o in res.objects]
        results.append(res)
    out = aggregate(results)
    if not results:
        out.thresholds = evaluate(Scene([]), Scene([]), **thresholds).thresholds
    return out
