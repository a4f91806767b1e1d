"""evaluate_protocol: one entry point that sums scenes under each protocol's own rules."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval.official import evaluate_scan2cad
from vid2cad_fg.eval.protocols import PROTOCOLS, evaluate_protocol
from vid2cad_fg.eval.roca import evaluate_vid2cad


def obj(cls: str, t=(0.0, 0.0, 0.0), score: float | None = 0.9) -> ObjectPose:
    """A unit-scale, unrotated object of class ``cls`` at ``t`` (m)."""
    return ObjectPose(cls=cls, t=np.array(t, float), q=np.array([1.0, 0, 0, 0]),
                      s=np.ones(3), score=score)


def pairs() -> list[tuple[str, Scene, Scene | None]]:
    """Scene a: a chair found, a table missed (prediction 1 m off); scene b: no prediction."""
    gt_a = Scene([obj("chair", score=None), obj("table", (2, 0, 0), None)], scene="a")
    pred_a = Scene([obj("chair", (0.05, 0, 0)), obj("table", (3, 0, 0))], scene="a",
                   kind="vid2cad-alignments")
    gt_b = Scene([obj("chair", (1, 0, 1), None)], scene="b")
    return [("a", gt_a, pred_a), ("b", gt_b, None)]


def test_vid2cad_fg_sums_scenes_and_counts_a_missing_prediction_as_missed() -> None:
    res = evaluate_protocol(pairs())
    assert res.protocol == "vid2cad-fg"
    assert res.n_gt == {"chair": 2, "table": 1}
    assert res.n_correct.get("chair", 0) == 1 and res.n_correct.get("table", 0) == 0
    assert res.global_average() == pytest.approx(1 / 3)
    assert res.class_average() == pytest.approx((1 / 2 + 0) / 2)
    assert [(o.scene, o.cls, o.pred_index is not None) for o in res.objects] == [
        ("a", "chair", True), ("a", "table", False), ("b", "chair", False)]


def test_each_protocol_is_its_own_evaluator() -> None:
    assert PROTOCOLS == ("vid2cad-fg", "scan2cad", "vid2cad")
    assert evaluate_protocol(pairs(), "scan2cad").to_json() == \
        evaluate_scan2cad(pairs(), None).to_json()
    assert evaluate_protocol(pairs(), "vid2cad").to_json() == evaluate_vid2cad(pairs()).to_json()
    assert [evaluate_protocol(pairs(), p).protocol for p in PROTOCOLS] == list(PROTOCOLS)


def test_unknown_protocol_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="protocol must be one of"):
        evaluate_protocol(pairs(), "scannet")
