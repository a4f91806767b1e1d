"""Protocol ``vid2cad``: each rule of ROCA's Vid2CAD evaluator pinned by a small case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval.protocols import PROTOCOLS, evaluate_protocol
from vid2cad_fg.eval.roca import ROCA_CLASSES, evaluate_vid2cad, roca_metrics, roca_synset
from vid2cad_fg.eval.scan2cad import EvalResult

CHAIR, TABLE, BED, SOFA = "03001627", "04379243", "02818832", "04256520"
CLASS = {CHAIR: "chair", TABLE: "table", BED: "bed", SOFA: "sofa"}


def obj(cad: str, t=(0, 0, 0), yaw=0.0, s=(1, 1, 1), sym="none", score=None) -> ObjectPose:
    return ObjectPose(cls=CLASS.get(cad.split("/")[0], "lamp"), t=np.array(t, float),
                      q=matrix_to_quat(rot_y(math.radians(yaw))), s=np.array(s, float),
                      symmetry=sym, cad_id=cad, score=score)


def run(gt, pred) -> EvalResult:
    return evaluate_vid2cad([("s", Scene(gt, "s"), Scene(pred, "s"))])


def found(res: EvalResult) -> int:
    return sum(res.n_correct.values())


def fates(res: EvalResult) -> list[str]:
    return [p["status"] for p in res.predictions]


def test_protocol_names():
    assert PROTOCOLS == ("vid2cad-fg", "scan2cad", "vid2cad")
    with pytest.raises(ValueError):
        evaluate_protocol([], "roca")


def test_classes_are_the_taxonomy_with_bed():
    assert roca_synset(obj(f"{BED}/b")) == BED
    assert roca_synset(obj("03636649/lamp")) is None
    assert roca_synset(ObjectPose("bookcase", np.zeros(3), np.array([1.0, 0, 0, 0]),
                                  np.ones(3))) == "02871439"
    assert len(ROCA_CLASSES) == 9 and "bed" in ROCA_CLASSES


def test_ground_truth_outside_the_taxonomy_is_not_counted():
    res = run([obj(f"{CHAIR}/a"), obj("03636649/lamp", t=(3, 0, 0))], [obj(f"{CHAIR}/a")])
    assert res.n_gt == {"chair": 1} and res.metrics["instance (all)"] == 100.0


# --- duplicate removal (RV:284-333) ----------------------------------------------------------

def test_lower_scored_duplicate_is_removed_per_class():
    gt = [obj(f"{CHAIR}/a"), obj(f"{CHAIR}/a", t=(0.3, 0, 0))]
    pred = [obj(f"{CHAIR}/a", score=0.9), obj(f"{CHAIR}/a", t=(0.3, 0, 0), yaw=50, score=0.8)]
    res = run(gt, pred)
    assert fates(res) == ["matched", "dropped: duplicate"]
    far = run(gt, [pred[0], obj(f"{CHAIR}/a", t=(0.3, 0, 0), yaw=65, score=0.8)])
    assert fates(far) == ["matched", "unmatched"]             # 65 degrees apart: kept


def test_duplicate_removal_is_per_class():
    gt = [obj(f"{CHAIR}/a"), obj(f"{TABLE}/t")]
    res = run(gt, [obj(f"{CHAIR}/a", score=0.9), obj(f"{TABLE}/t", score=0.8)])
    assert found(res) == 2


def test_duplicate_of_a_removed_prediction_is_kept():
    gt = [obj(f"{CHAIR}/a")] * 3
    pred = [obj(f"{CHAIR}/a", score=0.9), obj(f"{CHAIR}/a", t=(0.3, 0, 0), score=0.8),
            obj(f"{CHAIR}/a", t=(0.6, 0, 0), score=0.7)]      # dup of #1 only, #1 removed
    assert fates(run(gt, pred)) == ["matched", "dropped: duplicate", "unmatched"]


def test_duplicate_rotation_uses_the_higher_ones_cad_symmetry():
    gt = [obj(f"{TABLE}/t", sym="rot2"), obj(f"{TABLE}/t", t=(3, 0, 0), sym="rot2")]
    pred = [obj(f"{TABLE}/t", score=0.9), obj(f"{TABLE}/t", t=(0.1, 0, 0), yaw=180, score=0.8)]
    assert fates(run(gt, pred))[1] == "dropped: duplicate"


# --- top N per class (RV:335-346) ------------------------------------------------------------

def test_only_the_top_n_per_class_by_score_count():
    gt = [obj(f"{CHAIR}/a")]
    pred = [obj(f"{CHAIR}/a", t=(2, 0, 0), score=0.9), obj(f"{CHAIR}/a", score=0.5)]
    res = run(gt, pred)
    assert found(res) == 0
    assert fates(res) == ["unmatched", "dropped: over the class's ground-truth count"]
    assert found(evaluate_protocol([("s", Scene(gt), Scene(pred))], "vid2cad-fg")) == 1


# --- matching (RV:455-518) -------------------------------------------------------------------

def test_first_uncovered_label_in_annotation_order():
    gt = [obj(f"{CHAIR}/a", t=(0.15, 0, 0)), obj(f"{CHAIR}/a", t=(0.01, 0, 0))]
    res = run(gt, [obj(f"{CHAIR}/a", score=1.0)])
    assert [o.pred_index for o in res.objects] == [0, None]


def test_symmetry_only_when_predicted_and_gt_labels_agree():
    gt = [obj(f"{TABLE}/two", sym="rot2"), obj(f"{TABLE}/four", t=(5, 0, 0), sym="rot4"),
          obj(f"{TABLE}/two", t=(9, 0, 0), sym="rot2")]
    agree = run(gt, [obj(f"{TABLE}/two", yaw=180, score=1.0)])
    assert agree.objects[0].pred_index == 0
    differ = run(gt, [obj(f"{TABLE}/four", yaw=180, score=1.0)])  # rot4 CAD on a rot2 label
    assert found(differ) == 0 and differ.objects[0].r_err == pytest.approx(180.0)


def test_predicted_cad_missing_from_the_scene_is_noted_not_fatal():
    res = run([obj(f"{CHAIR}/a")], [obj(f"{CHAIR}/zzz", score=1.0)])
    assert found(res) == 1 and "StopIteration" in res.notes[0]


def test_float32_predictions():
    """ROCA's poses pass through float32 (RV:613-617, RV:488-490) and the float32 distance is
    compared with 0.2 as a float64 (NumPy 1.x scalar rules): float32(0.2) > 0.2, so a
    prediction exactly 0.2 m away fails there and passes under vid2cad-fg."""
    gt = [obj(f"{CHAIR}/a", t=(0.2, 0, 0))]
    pred = [obj(f"{CHAIR}/a", t=(0, 0, 0))]
    assert found(run(gt, pred)) == 0
    assert found(evaluate_protocol([("s", Scene(gt), Scene(pred))], "vid2cad-fg")) == 1
    assert found(run(gt, [obj(f"{CHAIR}/a", t=(0.01, 0, 0))])) == 1


# --- numbers (RV:363-367, RV:388-428) --------------------------------------------------------

def test_bed_counts_in_category_not_in_benchmark():
    gt = [obj(f"{CHAIR}/a"), obj(f"{BED}/b", t=(4, 0, 0))]
    res = run(gt, [obj(f"{CHAIR}/a", score=1.0)])
    assert res.metrics == {"category": 50.0, "benchmark": 100.0, "instance (all)": 50.0,
                           "instance (benchmark)": 100.0}


def test_category_is_the_mean_of_per_class_values_rounded_first():
    res = EvalResult(classes=ROCA_CLASSES, n_gt={"chair": 16, "table": 16, "sofa": 16},
                     n_correct={"chair": 1, "table": 1, "sofa": 1})
    # 6.25 % rounds half to even to 6.2 per class; unrounded the mean would give 6.3
    assert roca_metrics(res)["category"] == 6.2
    assert round(100 * res.class_average() + 1e-9, 1) == 6.3


def test_scene_without_prediction_counts_only_classes_seen_elsewhere():
    a = Scene([obj(f"{CHAIR}/a")], "a")
    b = Scene([obj(f"{CHAIR}/a"), obj(f"{SOFA}/s")], "b")
    res = evaluate_vid2cad([("a", a, Scene([obj(f"{CHAIR}/a")])), ("b", b, None)])
    assert res.n_gt == {"chair": 2} and res.metrics["category"] == 50.0


def test_no_prediction_at_all_gives_nan_not_a_crash():
    res = evaluate_vid2cad([("a", Scene([obj(f"{CHAIR}/a")]), None)])
    assert math.isnan(res.metrics["category"]) and res.n_gt == {}


def test_table_lists_rocas_numbers():
    text = run([obj(f"{CHAIR}/a")], [obj(f"{CHAIR}/a")]).format_table("x")
    assert "category" in text and "instance (benchmark)" in text and "bed" in text
