"""Protocol ``scan2cad``: each rule of the official EvaluateBenchmark.py pinned by a small case."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval.official import (
    SubmissionRow,
    _State,
    appearances_of,
    centre_offset,
    evaluate_rows,
    evaluate_scan2cad,
    script_rotation_diff,
    submission_rows,
)
from vid2cad_fg.eval.protocols import evaluate_protocol
from vid2cad_fg.eval.scan2cad import EvalResult

CHAIR, TABLE, BED, LAMP = "03001627", "04379243", "02818832", "03636649"
CLASS = {CHAIR: "chair", TABLE: "table", BED: "other", LAMP: "other"}


def obj(cad: str, t=(0, 0, 0), yaw=0.0, s=(1, 1, 1), sym="none", score=None,
        center=None) -> ObjectPose:
    syn = cad.split("/")[0]
    extra = {} if center is None else {"center": list(center)}
    return ObjectPose(cls=CLASS.get(syn, "chair"), t=np.array(t, float),
                      q=matrix_to_quat(rot_y(math.radians(yaw))), s=np.array(s, float),
                      symmetry=sym, cad_id=cad, score=score, extra=extra)


def run(gt: list[ObjectPose], pred: list[ObjectPose] | None, **kw) -> EvalResult:
    return evaluate_scan2cad([("s", Scene(gt, "s"), None if pred is None else Scene(pred, "s"))],
                             **kw)


def found(res: EvalResult) -> int:
    return sum(res.n_correct.values())


def rows_of(*objs: ObjectPose) -> list[SubmissionRow]:
    """Rows written verbatim (origin convention, file order), as a naive submitter would."""
    return [SubmissionRow(*o.cad_id.split("/"), np.asarray(o.t, float), o.q, o.s, k)
            for k, o in enumerate(objs)]


def score_rows(gt: list[ObjectPose], rows: list[SubmissionRow], apps=None) -> EvalResult:
    state = _State(result=EvalResult(protocol="scan2cad"))
    state.cad_info = {tuple(o.cad_id.split("/")): (o.symmetry,) for o in gt}
    g = Scene(gt, "s")
    evaluate_rows(g, rows, state, "s", apps or appearances_of(g))
    return state.result


# --- centre convention (EB:135) --------------------------------------------------------------

def test_centre_offset_is_where_minus_center_lands():
    o = obj(f"{CHAIR}/a", t=(1, 2, 3), yaw=90, s=(2, 2, 2))
    # R_y(90) maps +x to -z: -R S c for c = (0.1, 0.2, 0) is -(0, 0.4, -0.2)
    assert np.allclose(centre_offset(o, [0.1, 0.2, 0.0]), [1, 1.6, 3.2])


def test_exact_prediction_passes_once_converted_and_fails_written_raw():
    gt = [obj(f"{CHAIR}/a", t=(1, 1, 0.5), center=(0, 0.27, 0.02))]
    pred = [obj(f"{CHAIR}/a", t=(1, 1, 0.5), score=0.9)]      # its CAD's centre from the GT
    assert found(run(gt, pred)) == 1
    raw = score_rows(gt, rows_of(*pred))                       # origin t written verbatim
    assert found(raw) == 0
    assert raw.objects[0].t_err == pytest.approx(math.hypot(0.27, 0.02))


def test_prediction_centre_is_its_own_cad():
    """A different CAD of the same synset is shifted by its own centre, not the GT's."""
    gt = [obj(f"{CHAIR}/a", center=(0, 0.3, 0)), obj(f"{CHAIR}/b", t=(5, 0, 0), center=(0, 0, 0))]
    pred = [obj(f"{CHAIR}/b", score=1.0)]                      # CAD b at CAD a's origin
    res = run(gt, pred)
    assert res.objects[0].t_err == pytest.approx(0.3) and found(res) == 0


# --- no scores, file order (EB:103) -----------------------------------------------------------

def test_rows_are_taken_in_file_order_and_a_failed_row_uses_an_appearance():
    gt = [obj(f"{CHAIR}/a")]
    bad, good = obj(f"{CHAIR}/a", t=(1, 0, 0)), obj(f"{CHAIR}/a")
    assert found(score_rows(gt, rows_of(bad, good))) == 0     # cap 1 spent by the bad row
    assert found(score_rows(gt, rows_of(good, bad))) == 1
    assert found(score_rows(gt, rows_of(bad, good), {f"{CHAIR}_a": 2})) == 1


def test_submission_rows_are_written_in_descending_score():
    pred = Scene([obj(f"{CHAIR}/a", score=0.2), obj(f"{CHAIR}/b", score=0.9),
                  obj(f"{CHAIR}/c"), obj("nocad", score=1.0)])
    pred.objects[3].cad_id = None
    rows, skipped = submission_rows(pred)
    assert [r.index for r in rows] == [1, 0, 2] and skipped == [3]


# --- CAD not in the scan, cap by appearances (EB:110-118) -----------------------------------

def test_prediction_whose_cad_is_not_in_the_scan_is_dropped():
    gt = [obj(f"{CHAIR}/a")]
    pred = [obj(f"{CHAIR}/zzz", score=1.0)]                    # exact pose, other chair CAD
    res = run(gt, pred)
    assert found(res) == 0 and res.predictions[0]["status"] == "dropped: CAD not in the scan"
    assert found(evaluate_protocol([("s", Scene(gt), Scene(pred))], "vid2cad-fg")) == 1


def test_each_cad_counts_at_most_its_appearances():
    gt = [obj(f"{CHAIR}/a"), obj(f"{CHAIR}/a", t=(2, 0, 0))]
    pred = [obj(f"{CHAIR}/a", score=1.0), obj(f"{CHAIR}/a", t=(2, 0, 0), score=0.9)]
    assert found(run(gt, pred)) == 2
    capped = run(gt, pred, appearances={"s": {f"{CHAIR}_a": 1}})
    assert found(capped) == 1
    assert capped.predictions[1]["status"] == "dropped: over the CAD's appearances"


def test_scan_missing_from_the_appearances_file_is_noted():
    res = run([obj(f"{CHAIR}/a")], [obj(f"{CHAIR}/a")], appearances={"other": {}})
    assert found(res) == 1 and "KeyError" in res.notes[0]


# --- matching within the synset, first passing GT in annotation order (EB:128-172) ----------

def test_first_passing_gt_in_annotation_order_not_the_closest():
    gt = [obj(f"{CHAIR}/a", t=(0.15, 0, 0)), obj(f"{CHAIR}/a", t=(0.01, 0, 0))]
    res = run(gt, [obj(f"{CHAIR}/a", score=1.0)])
    assert [o.pred_index for o in res.objects] == [0, None]
    fg = evaluate_protocol([("s", Scene(gt), Scene([obj(f"{CHAIR}/a", score=1.0)]))])
    assert [o.pred_index for o in fg.objects] == [None, 0]    # vid2cad-fg: the closest


def test_any_cad_of_the_synset_can_match():
    gt = [obj(f"{CHAIR}/a"), obj(f"{CHAIR}/b", t=(3, 0, 0))]
    res = run(gt, [obj(f"{CHAIR}/a", t=(3, 0, 0), score=1.0)])
    assert [o.pred_index for o in res.objects] == [None, 0]


def test_other_class_matches_within_its_synset_only():
    gt = [obj(f"{BED}/bed"), obj(f"{LAMP}/lamp", t=(4, 0, 0))]
    pred = [obj(f"{LAMP}/lamp", score=1.0)]                   # the lamp CAD put on the bed
    assert found(run(gt, pred)) == 0
    assert found(evaluate_protocol([("s", Scene(gt), Scene(pred))], "vid2cad-fg")) == 1


# --- symmetry: the predicted CAD's label, inf as 36 rotations (EB:121, EB:142-156) ----------

def test_symmetry_is_the_predicted_cads():
    gt = [obj(f"{TABLE}/plain", sym="none"), obj(f"{TABLE}/round", t=(5, 0, 0), sym="rot2")]
    pred = [obj(f"{TABLE}/round", yaw=180, score=1.0)]        # a rot2 CAD turned on 'plain'
    assert found(run(gt, pred)) == 1
    assert found(evaluate_protocol([("s", Scene(gt), Scene(pred))], "vid2cad-fg")) == 0


def test_symmetry_label_of_a_cad_is_the_last_annotated_across_scans():
    a = Scene([obj(f"{TABLE}/t", sym="none")], "a")
    b = Scene([obj(f"{TABLE}/t", sym="rot2")], "b")
    pred = Scene([obj(f"{TABLE}/t", yaw=180, score=1.0)])
    res = evaluate_scan2cad([("a", a, pred), ("b", b, Scene([]))])
    assert res.n_correct["table"] == 1


@pytest.mark.parametrize("sym, yaw, expected", [
    ("inf", 5.0, 5.0), ("inf", 10.0, 0.0), ("inf", 95.0, 5.0), ("rot4", 95.0, 5.0),
    ("rot2", 185.0, 5.0), ("none", 30.0, 30.0),
])
def test_script_rotation_diff(sym, yaw, expected):
    q = matrix_to_quat(rot_y(math.radians(yaw)))
    assert script_rotation_diff(q, np.array([1.0, 0, 0, 0]), sym) == pytest.approx(expected,
                                                                                 abs=1e-6)


def test_rotation_diff_of_a_dot_above_one_is_zero():
    q = matrix_to_quat(rot_y(math.radians(30)))
    assert script_rotation_diff(2 * q, q) == 0.0                # the script's except branch


def test_inf_is_sampled_so_an_off_grid_yaw_keeps_an_error():
    gt = [obj(f"{TABLE}/r", sym="inf")]
    res = run(gt, [obj(f"{TABLE}/r", yaw=5.0, score=1.0)])
    assert res.objects[0].r_err == pytest.approx(5.0)
    fg = evaluate_protocol([("s", Scene(gt), Scene([obj(f"{TABLE}/r", yaw=5.0)]))])
    assert fg.objects[0].r_err == pytest.approx(0.0, abs=1e-6)


def test_scale_threshold_in_percent():
    gt = [obj(f"{CHAIR}/a")]
    assert found(run(gt, [obj(f"{CHAIR}/a", s=(1.19, 1.19, 1.19))])) == 1
    assert found(run(gt, [obj(f"{CHAIR}/a", s=(1.21, 1.21, 1.21))])) == 0


# --- scans without a prediction, class mean over the classes present (EB:66-75, EB:177-193) -

def test_scans_without_prediction_are_ignored():
    a = Scene([obj(f"{CHAIR}/a")], "a")
    b = Scene([obj(f"{CHAIR}/a"), obj(f"{TABLE}/t")], "b")
    pairs = [("a", a, Scene([obj(f"{CHAIR}/a")])), ("b", b, None)]
    res = evaluate_protocol(pairs, "scan2cad")
    assert res.n_gt == {"chair": 1} and res.global_average() == 1.0
    assert "ignored" in res.notes[0]
    fg = evaluate_protocol(pairs, "vid2cad-fg")
    assert sum(fg.n_gt.values()) == 3 and fg.global_average() == pytest.approx(1 / 3)


def test_empty_prediction_file_counts_its_scan():
    res = run([obj(f"{CHAIR}/a")], [])
    assert res.n_gt == {"chair": 1} and found(res) == 0


def test_class_mean_includes_other():
    gt = [obj(f"{CHAIR}/a"), obj(f"{BED}/b", t=(3, 0, 0))]
    res = run(gt, [obj(f"{CHAIR}/a")])
    assert res.per_class() == {"chair": 1.0, "other": 0.0} and res.class_average() == 0.5


def test_json_keeps_gt_index_matched_and_each_prediction_fate():
    gt = [obj(f"{CHAIR}/a"), obj(f"{CHAIR}/a", t=(3, 0, 0))]
    doc = run(gt, [obj(f"{CHAIR}/a", score=0.5), obj(f"{CHAIR}/x", score=0.9)]).to_json()
    assert doc["protocol"] == "scan2cad"
    assert [(o["gt_index"], o["matched"]) for o in doc["objects"]] == [(0, True), (1, False)]
    assert [p["status"] for p in doc["predictions"]] == ["matched",
                                                         "dropped: CAD not in the scan"]
