"""One entry point for the three evaluation protocols (docs/evaluation.md).

- ``vid2cad-fg``: this project's rules (:func:`~vid2cad_fg.eval.scan2cad.evaluate`): greedy by
  score, benchmark class, GT symmetry with ``inf`` exact; a GT scene without a prediction counts
  all its objects missed.
- ``scan2cad``: the official Scan2CAD benchmark script (:mod:`.official`).
- ``vid2cad``: ROCA's Vid2CAD evaluator (:mod:`.roca`).
"""

from __future__ import annotations

from dataclasses import replace

from ..core.types import Scene
from .official import evaluate_scan2cad
from .roca import evaluate_vid2cad
from .scan2cad import EvalResult, aggregate, evaluate

PROTOCOLS = ("vid2cad-fg", "scan2cad", "vid2cad")


def evaluate_protocol(pairs: list[tuple[str, Scene, Scene | None]], protocol: str = "vid2cad-fg",
                      appearances: dict | None = None) -> EvalResult:
    """Accuracy of many scenes under ``protocol``: ``pairs`` of (name, GT, prediction or None).

    ``appearances`` (``scannet_cad_appearances.json``) is used by ``scan2cad`` only.

    Raises:
        ValueError: unknown protocol.
    """
    if protocol == "scan2cad":
        return evaluate_scan2cad(pairs, appearances)
    if protocol == "vid2cad":
        return evaluate_vid2cad(pairs)
    if protocol != "vid2cad-fg":
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    results = []
    for name, gt, pred in pairs:
        res = evaluate(gt, pred if pred is not None else Scene(objects=[]))
        res.scene = name
        res.objects = [replace(o, scene=name) for o in res.objects]
        results.append(res)
    return aggregate(results)


__all__ = ["PROTOCOLS", "evaluate_protocol"]
