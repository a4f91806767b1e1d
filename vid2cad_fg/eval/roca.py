"""ROCA's Vid2CAD evaluator's rules, reimplemented (protocol ``vid2cad``).

Reproduces ``eval_csv`` -> ``Vid2CADEvaluator.evaluate_mock`` of cangumeli/ROCA
``network/roca/evaluation/vid2cad_evaluation.py`` (commit 03955ecf, cited ``RV:<line>``),
the evaluator RayTran- and FastCAD-era video methods are compared with:

- ground truth: only the 9 synsets of ``CAD_TAXONOMY`` (bed its own class), others dropped
  (RV:92-95);
- predictions in descending score (RV:619), float32 (RV:613-617);
- duplicates removed per class, a lower-scored prediction within 0.4 m, 60 degrees (under
  the higher one's CAD symmetry) and 0.6 scale ratio of a kept higher one (RV:284-333);
- then the first N per class, N the scene's ground-truth count of that class (RV:335-346);
- each prediction takes the first still-uncovered same-class ground truth in annotation order
  that passes 0.2 m / 20 degrees / 0.2; the CAD symmetry is used only when the predicted CAD's
  label equals the ground truth's (RV:457-518);
- scenes without predictions count their ground truth as missed, but only for classes some
  other scene has (RV:363-367);
- numbers: per-class accuracy rounded to 0.1 %, ``category`` = mean of those, ``benchmark``
  = the same without bed, ``instance`` = found / all (RV:388-428).

Where ROCA would crash (a predicted CAD missing from the scene's ground truth: ``next()`` raises
StopIteration, RV:318-323 and RV:469-474; a prediction for a scene without ground truth:
KeyError, RV:440), this module goes on and says so in :attr:`EvalResult.notes`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..core.classes import ROCA_TAXONOMY, cad_key, roca_synset, score_order
from ..core.geometry import normalize_symmetry
from ..core.types import Scene
from .official import script_rotation_diff
from .scan2cad import EvalResult, ObjectRecord

ROCA_CLASSES = ("bathtub", "bed", "trashbin", "bookshelf", "cabinet", "chair", "display",
                "sofa", "table")
NOT_BENCHMARK = ("bed",)               # roca/data/constants.py:4-13 lacks bed
NMS = (0.4, 60.0, 0.6)                 # RV:42-44
THRESHOLDS = (0.2, 20.0, 0.2)          # RV:46-48


@dataclass
class _Item:
    """A prediction or label: class, CAD, pose (float32-rounded for predictions), symmetry."""

    index: int
    synset: str
    cad: tuple[str, str] | None
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    sym: str | None


def label_items(gt: Scene) -> list[_Item]:
    """The scene's labels of the taxonomy in annotation order (RV:82-107)."""
    out = []
    for i, obj in enumerate(gt.objects):
        syn = roca_synset(obj)
        if syn is not None:
            out.append(_Item(i, syn, cad_key(obj), np.asarray(obj.t, np.float32),
                             np.asarray(obj.q, float), np.asarray(obj.s, np.float32),
                             normalize_symmetry(obj.symmetry) or "none"))
    return out


def pred_items(pred: Scene, labels: list[_Item]) -> tuple[list[_Item], list[int]]:
    """Predictions in descending score as float32 (RV:613-619); outside the taxonomy apart.

    Each takes the symmetry of the first label with its CAD (None when there is none).
    """
    items, outside = [], []
    for j in score_order(pred):
        obj = pred.objects[j]
        syn = roca_synset(obj)
        if syn is None:
            outside.append(j)
            continue
        cad = cad_key(obj)
        sym = next((lb.sym for lb in labels if cad is not None and lb.cad == cad), None)
        items.append(_Item(j, syn, cad, np.asarray(obj.t, np.float32),
                           np.asarray(obj.q, np.float32).astype(float),
                           np.asarray(obj.s, np.float32), sym))
    return items, outside


def _t_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, ord=2))                       # alignment_errors.py:43


def _s_ratio(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.mean(a / b) - 1))                         # alignment_errors.py:38


def remove_duplicates(items: list[_Item]) -> tuple[list[_Item], list[_Item]]:
    """(kept, removed): RV:295-331 over score-sorted ``items``."""
    valid = [True] * len(items)
    for i, a in enumerate(items):
        for j in range(i + 1, len(items)):
            b = items[j]
            if not (valid[i] and valid[j]) or a.synset != b.synset:
                continue
            if (_t_diff(a.t, b.t) <= NMS[0] and _s_ratio(a.s, b.s) <= NMS[2]
                    and script_rotation_diff(a.q, b.q, a.sym) <= NMS[1]):
                valid[j] = False
    return ([x for x, v in zip(items, valid) if v], [x for x, v in zip(items, valid) if not v])


def top_per_class(items: list[_Item], counts: Counter) -> tuple[list[_Item], list[_Item]]:
    """(kept, removed): the first ``counts[class]`` items of each class (RV:335-346)."""
    used: Counter = Counter()
    kept, removed = [], []
    for it in items:
        if used[it.synset] >= counts[it.synset]:
            removed.append(it)
        else:
            used[it.synset] += 1
            kept.append(it)
    return kept, removed


def match(items: list[_Item], labels: list[_Item]) -> tuple[dict[int, int], dict]:
    """``({label position: item position}, {(label pos, item pos): errors})`` (RV:455-518).

    Errors are (m, degrees, fraction); symmetry only when the labels agree (RV:491-494).
    """
    covered: dict[int, int] = {}
    errs = {}
    for k, it in enumerate(items):
        for j, lb in enumerate(labels):
            if j in covered or lb.synset != it.synset:
                continue
            sym = it.sym if it.sym == lb.sym else None
            err = (_t_diff(it.t, lb.t), script_rotation_diff(it.q, lb.q, sym),
                   _s_ratio(it.s, lb.s))
            errs[j, k] = err
            if all(e <= thr for e, thr in zip(err, THRESHOLDS)):
                covered[j] = k
                break
    return covered, errs


def evaluate_vid2cad(pairs: list[tuple[str, Scene, Scene | None]]) -> EvalResult:
    """ROCA's evaluator over many scenes: ``pairs`` of (name, ground truth, prediction or None).

    Returns per-class counts (classes :data:`ROCA_CLASSES`), per-label records, each
    prediction's fate, and ``metrics`` with ROCA's rounded ``category``, ``benchmark``,
    ``instance (all)`` and ``instance (benchmark)`` numbers in percent.
    """
    res = EvalResult(protocol="vid2cad", classes=ROCA_CLASSES,
                     thresholds={"t": THRESHOLDS[0], "r_deg": THRESHOLDS[1], "s": THRESHOLDS[2]})
    for name, gt, pred in pairs:
        if pred is not None:
            _scene(res, name, gt, pred)
    for name, gt, pred in pairs:                      # RV:363-367, after every scene
        if pred is None:
            _absent(res, name, gt)
    res.metrics = roca_metrics(res)
    return res


def _scene(res: EvalResult, name: str, gt: Scene, pred: Scene) -> None:
    labels = label_items(gt)
    items, outside = pred_items(pred, labels)
    missing = [it.index for it in items if it.sym is None]
    if missing:
        res.notes.append(f"{name}: predictions {missing} have a CAD missing from the scene's "
                         f"ground truth; ROCA's evaluator raises StopIteration there "
                         f"(RV:318, RV:469); here they are kept without symmetry")
    kept, dups = remove_duplicates(items)
    kept, over = top_per_class(kept, Counter(lb.synset for lb in labels))
    covered, errs = match(kept, labels)
    _fates(res, name, kept, covered, labels, dups, over, outside)
    for j, lb in enumerate(labels):
        _record(res, name, j, lb, kept, covered, errs)


def _fates(res, name, kept, covered, labels, dups, over, outside) -> None:
    by_item = {k: j for j, k in covered.items()}
    fates = [{"pred_index": it.index, "status": "matched" if k in by_item else "unmatched",
              "gt_index": labels[by_item[k]].index if k in by_item else None}
             for k, it in enumerate(kept)]
    fates += [{"pred_index": it.index, "status": "dropped: duplicate", "gt_index": None}
              for it in dups]
    fates += [{"pred_index": it.index, "status": "dropped: over the class's ground-truth count",
               "gt_index": None} for it in over]
    fates += [{"pred_index": j, "status": "dropped: class outside ROCA's taxonomy",
               "gt_index": None} for j in outside]
    res.predictions += [{"scene": name, **f} for f in sorted(fates, key=lambda f: f["pred_index"])]


def _record(res: EvalResult, name: str, j: int, lb: _Item, kept: list[_Item],
            covered: dict, errs: dict) -> None:
    cls = ROCA_TAXONOMY[lb.synset]
    res.n_gt[cls] = res.n_gt.get(cls, 0) + 1
    res.n_correct[cls] = res.n_correct.get(cls, 0) + (j in covered)
    rec = ObjectRecord(lb.index, cls, scene=name)
    tried = [k for (jj, k) in errs if jj == j]
    k = covered.get(j, min(tried, key=lambda kk: errs[j, kk][0]) if tried else None)
    if k is not None:
        rec.t_err, rec.r_err, rec.s_err = errs[j, k]
        rec.pred_index = kept[k].index if j in covered else None
    res.objects.append(rec)


def _absent(res: EvalResult, name: str, gt: Scene) -> None:
    """A scene without predictions: its labels of classes already counted are missed."""
    known = set(res.n_gt)
    for lb in label_items(gt):
        cls = ROCA_TAXONOMY[lb.synset]
        if cls in known:
            res.n_gt[cls] += 1
            res.objects.append(ObjectRecord(lb.index, cls, scene=name))


def roca_metrics(res: EvalResult) -> dict[str, float]:
    """ROCA's four numbers in percent, rounded to 0.1 as it rounds them (RV:388-428).

    nan where a denominator is empty (ROCA raises ZeroDivisionError there).
    """
    acc = {c: np.round(100 * res.n_correct.get(c, 0) / n, 1) for c, n in res.n_gt.items()}
    bench = [c for c in acc if c not in NOT_BENCHMARK]
    n_b = sum(res.n_gt[c] for c in bench)
    n_all = sum(res.n_gt.values())
    return {
        "category": float(np.round(np.mean(list(acc.values())), 1)) if acc else float("nan"),
        "benchmark": float(np.round(np.mean([acc[c] for c in bench]), 1)) if bench
        else float("nan"),
        "instance (all)": float(np.round(100 * sum(res.n_correct.values()) / n_all, 1))
        if n_all else float("nan"),
        "instance (benchmark)": float(np.round(100 * sum(res.n_correct.get(c, 0) for c in bench)
                                               / n_b, 1)) if n_b else float("nan"),
    }


__all__ = ["NMS", "ROCA_CLASSES", "ROCA_TAXONOMY", "evaluate_vid2cad", "label_items", "match",
           "pred_items",
           "remove_duplicates", "roca_metrics", "roca_synset", "top_per_class"]
