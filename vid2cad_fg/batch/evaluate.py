"""``--gt-dir``: Scan2CAD accuracy of a whole batch, counts summed over its scenes.

The ground truth of video ``<name>`` is ``GT_DIR/<name>.json`` or ``GT_DIR/<name>/scene.json``.
A video without ground truth is left out (and listed); a video with ground truth but no
output (it failed) counts all its objects as missed, as :func:`vid2cad_fg.eval.evaluate_dirs`
counts a scene without a prediction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from ..eval import EvalResult, aggregate, evaluate
from ..io import Scene, load_scene


def gt_path(gt_dir: Path, name: str) -> Path | None:
    """The ground-truth file of video ``name`` in ``gt_dir``, or None."""
    for path in (gt_dir / f"{name}.json", gt_dir / name / "scene.json"):
        if path.is_file():
            return path
    return None


def evaluate_batch(names: list[str], out_dir: Path, gt_dir: Path,
                   load_gt: Callable[[Path], Scene] = load_scene) -> tuple[EvalResult, dict]:
    """Evaluate ``OUT_DIR/<name>/alignments.json`` of every video against its ground truth.

    Returns:
        the summed result, and its eval.json document: :meth:`EvalResult.to_json` plus
        ``scenes`` (evaluated), ``no_gt`` (left out) and ``no_prediction`` (all missed).

    Raises:
        InputError: a ground-truth or output file that cannot be read.
    """
    results, no_gt, no_pred = [], [], []
    for name in names:
        gt_file = gt_path(gt_dir, name)
        if gt_file is None:
            no_gt.append(name)
            continue
        pred_file = out_dir / name / "alignments.json"
        if not pred_file.is_file():
            no_pred.append(name)
        pred = load_scene(pred_file) if pred_file.is_file() else Scene(objects=[])
        res = evaluate(load_gt(gt_file), pred)
        res.scene = name
        res.objects = [replace(o, scene=name) for o in res.objects]
        results.append(res)
    total = aggregate(results)
    if not results:
        total.thresholds = evaluate(Scene([]), Scene([])).thresholds
    doc = {**total.to_json(), "scenes": [r.scene for r in results], "no_gt": no_gt,
           "no_prediction": no_pred}
    return total, doc
