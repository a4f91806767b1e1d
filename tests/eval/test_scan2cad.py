"""Hand-computed cases of the Scan2CAD accuracy (FORMATS.md)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval import (
    BENCHMARK_CLASSES,
    EvalResult,
    aggregate,
    benchmark_class,
    evaluate,
    evaluate_dirs,
    object_errors,
)


def rot_x(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def obj(cls="chair", t=(0, 0, 0), R=None, s=(1, 1, 1), sym="none", score=None) -> ObjectPose:
    q = matrix_to_quat(np.eye(3) if R is None else R)
    return ObjectPose(cls=cls, t=np.array(t, float), q=q, s=np.array(s, float),
                      symmetry=sym, score=score)


def deg_y(d: float) -> np.ndarray:
    return rot_y(math.radians(d))


# --- benchmark classes -------------------------------------------------------------------------

@pytest.mark.parametrize("name, cls", [
    ("03001627", "chair"), ("03001627/2c03bcb2a133ce28bb6caad47eee6580", "chair"),
    ("2747177", "trashbin"), ("02747177", "trashbin"), ("bin", "trashbin"),
    ("trash bin", "trashbin"), ("Trash_Bin", "trashbin"), ("trashbin", "trashbin"),
    ("bookcase", "bookshelf"), ("04379243", "table"), ("02818832", "other"), ("bed", "other"),
    ("lamp", "other"), ("Sofa", "sofa"), ("display", "display"), ("02808440", "bathtub"),
])
def test_benchmark_class(name, cls):
    assert benchmark_class(name) == cls


def test_benchmark_class_list():
    assert BENCHMARK_CLASSES[-1] == "other" and len(BENCHMARK_CLASSES) == 9


# --- object errors -----------------------------------------------------------------------------

@pytest.mark.parametrize("sym, R, expected", [
    ("rot2", deg_y(185.0), 5.0),
    ("rot4", deg_y(93.0), 3.0),
    ("rot4", deg_y(270.0), 0.0),
    ("inf", deg_y(137.0), 0.0),
    ("inf", deg_y(137.0) @ rot_x(7.0), 7.0),
    ("none", deg_y(185.0), 175.0),
])
def test_symmetric_rotation_error(sym, R, expected):
    gt = obj(sym=sym, R=deg_y(30.0))
    pred = obj(R=deg_y(30.0) @ R)
    _, r, _ = object_errors(pred, gt)
    assert r == pytest.approx(expected, abs=1e-6)


def test_symmetric_prediction_matches():
    for sym, d in (("rot2", 180.0), ("rot4", 90.0), ("inf", 123.0)):
        res = evaluate(Scene([obj(sym=sym)]), Scene([obj(R=deg_y(d), t=(0.05, 0, 0))]))
        assert res.n_correct == {"chair": 1}, sym
        res = evaluate(Scene([obj(sym="none")]), Scene([obj(R=deg_y(d), t=(0.05, 0, 0))]))
        assert res.n_correct == {"chair": 0}, sym


def test_25_degrees_off_fails():
    gt = obj(sym="rot4")
    pred = obj(R=rot_x(25.0))
    assert object_errors(pred, gt)[1] == pytest.approx(25.0)
    assert evaluate(Scene([gt]), Scene([pred])).global_average() == 0.0
    assert evaluate(Scene([gt]), Scene([obj(R=rot_x(19.0))])).global_average() == 1.0


def test_translation_error_uses_origins():
    gt = obj(t=(1.0, 2.0, 3.0))
    pred = obj(t=(1.12, 2.16, 3.0))
    assert object_errors(pred, gt)[0] == pytest.approx(0.2)
    assert evaluate(Scene([gt]), Scene([obj(t=(1.0, 2.21, 3.0))])).global_average() == 0.0


def test_scale_error_is_mean_of_ratios():
    gt = obj()
    assert object_errors(obj(s=(1.3, 1.0, 0.8)), gt)[2] == pytest.approx(0.1 / 3)
    assert evaluate(Scene([gt]), Scene([obj(s=(1.3, 1.0, 0.8))])).global_average() == 1.0
    # max ratio 1.35 (35 % off on one axis) fails a max-ratio test; the mean 1.1167 passes
    assert object_errors(obj(s=(1.35, 1.0, 1.0)), gt)[2] == pytest.approx(0.35 / 3)
    assert evaluate(Scene([gt]), Scene([obj(s=(1.35, 1.0, 1.0))])).global_average() == 1.0
    assert evaluate(Scene([gt]), Scene([obj(s=(1.25, 1.25, 1.25))])).global_average() == 0.0
    gt2 = obj(s=(2.0, 1.0, 0.5))
    assert object_errors(obj(s=(2.2, 1.1, 0.55)), gt2)[2] == pytest.approx(0.1)


# --- matching ----------------------------------------------------------------------------------

def test_greedy_one_to_one_by_score():
    gts = [obj(t=(0, 0, 0)), obj(t=(1.0, 0, 0))]
    # listed first but lower score and closer: the higher-score one still takes GT 0
    low = obj(t=(0.01, 0, 0), score=0.5)
    high = obj(t=(0.15, 0, 0), score=0.9)
    res = evaluate(Scene(gts), Scene([low, high]))
    assert res.n_correct == {"chair": 1} and res.n_gt == {"chair": 2}
    assert res.objects[0].pred_index == 1
    assert res.objects[1].pred_index is None
    # the loser cannot take GT 1 (0.99 m away); GT 1's record shows its closest prediction
    assert res.objects[1].t_err == pytest.approx(0.85)


def test_prediction_takes_best_fitting_gt():
    gts = [obj(t=(0, 0, 0)), obj(t=(0.2, 0, 0))]
    preds = [obj(t=(0.15, 0, 0), score=0.9), obj(t=(0.05, 0, 0), score=0.8)]
    res = evaluate(Scene(gts), Scene(preds))
    assert [o.pred_index for o in res.objects] == [1, 0]
    assert res.global_average() == 1.0


def test_none_score_counts_as_zero():
    gts = [obj()]
    preds = [obj(t=(0.01, 0, 0)), obj(t=(0.1, 0, 0), score=0.1)]
    assert evaluate(Scene(gts), Scene(preds)).objects[0].pred_index == 1


def test_class_must_agree():
    gt = obj(cls="chair")
    assert evaluate(Scene([gt]), Scene([obj(cls="sofa")])).global_average() == 0.0
    res = evaluate(Scene([gt]), Scene([obj(cls="03001627/abc")]))
    assert res.global_average() == 1.0
    res = evaluate(Scene([gt]), Scene([obj(cls="sofa")]))
    assert res.objects[0].t_err is None and res.objects[0].pred_index is None


def test_class_average_skips_absent_classes():
    gts = [obj("chair"), obj("chair", t=(3, 0, 0)), obj("table", t=(0, 3, 0))]
    preds = [obj("chair", t=(0.05, 0, 0)), obj("table", t=(0, 3.1, 0))]
    res = evaluate(Scene(gts), Scene(preds))
    assert res.per_class() == {"chair": 0.5, "table": 1.0}
    assert res.class_average() == pytest.approx(0.75)
    assert res.global_average() == pytest.approx(2 / 3)


def test_thresholds_are_parameters():
    gt, pred = obj(), obj(t=(0.25, 0, 0))
    assert evaluate(Scene([gt]), Scene([pred])).global_average() == 0.0
    res = evaluate(Scene([gt]), Scene([pred]), t_thr=0.3)
    assert res.global_average() == 1.0 and res.to_json()["thresholds"]["t"] == 0.3


# --- aggregation and output --------------------------------------------------------------------

def _scene_with(n_gt: int, n_found: int, name: str) -> EvalResult:
    gts = [obj(t=(2.0 * i, 0, 0)) for i in range(n_gt)]
    preds = [obj(t=(2.0 * i + 0.05, 0, 0)) for i in range(n_found)]
    return evaluate(Scene(gts, scene=name), Scene(preds))


def test_aggregate_sums_counts_first():
    a, b = _scene_with(1, 1, "s1"), _scene_with(3, 1, "s2")
    assert a.global_average() == 1.0 and b.global_average() == pytest.approx(1 / 3)
    total = aggregate([a, b])
    assert total.global_average() == pytest.approx(0.5)
    assert total.class_average() == pytest.approx(0.5)
    assert total.n_gt == {"chair": 4} and total.n_correct == {"chair": 2}
    assert [o.scene for o in total.objects] == ["s1", "s2", "s2", "s2"]


def test_aggregate_rejects_mixed_thresholds():
    a = evaluate(Scene([obj()]), Scene([]))
    b = evaluate(Scene([obj()]), Scene([]), t_thr=0.1)
    with pytest.raises(ValueError):
        aggregate([a, b])


def test_to_json_fractions():
    gts = [obj("chair"), obj("chair", t=(3, 0, 0)), obj("table", t=(0, 3, 0))]
    res = evaluate(Scene(gts), Scene([obj("chair", t=(0.05, 0, 0), score=0.7)]))
    out = json.loads(json.dumps(res.to_json()))
    assert set(out) >= {"class_average", "global_average", "per_class", "objects", "thresholds"}
    assert out["global_average"] == pytest.approx(1 / 3)
    assert out["class_average"] == pytest.approx(0.25)
    assert out["per_class"]["chair"] == {"n_gt": 2, "n_correct": 1, "accuracy": 0.5}
    assert out["per_class"]["table"]["accuracy"] == 0.0
    assert 0.0 <= out["class_average"] <= 1.0
    assert out["objects"][0]["matched"] and out["objects"][0]["pred_index"] == 0
    assert out["objects"][2]["t_err"] is None
    assert out["thresholds"] == {"t": 0.2, "r_deg": 20.0, "s": 0.2}


def test_empty_ground_truth():
    res = evaluate(Scene([]), Scene([obj()]))
    assert math.isnan(res.global_average()) and math.isnan(res.class_average())
    assert res.to_json()["global_average"] is None


def test_format_table():
    res = evaluate(Scene([obj("chair"), obj("table", t=(3, 0, 0))]),
                   Scene([obj("chair", t=(0.05, 0, 0))]))
    table = res.format_table("ours")
    lines = table.splitlines()
    assert "class avg." in lines[0] and "global avg." in lines[0] and "trash bin" in lines[0]
    row = [c.strip() for c in lines[2].split("|")]
    assert row[0] == "ours"
    assert row[1:] == ["-", "-", "-", "100.0", "-", "-", "0.0", "-", "-", "50.0", "50.0"]


def test_evaluate_dirs(tmp_path):
    gt_dir, pred_dir = tmp_path / "gt", tmp_path / "pred"
    gt_dir.mkdir()
    pred_dir.mkdir()
    (gt_dir / "a.json").write_text(json.dumps([0.0]))
    (gt_dir / "b.json").write_text(json.dumps([0.0, 5.0]))
    (pred_dir / "a.json").write_text(json.dumps([0.05]))
    (pred_dir / "c.json").write_text(json.dumps([0.0]))

    def load(path):
        return Scene([obj(t=(x, 0, 0)) for x in json.loads(path.read_text())])

    res = evaluate_dirs(gt_dir, pred_dir, load)
    assert res.n_gt == {"chair": 3} and res.n_correct == {"chair": 1}
    assert [o.scene for o in res.objects] == ["a", "b", "b"]
    assert res.global_average() == pytest.approx(1 / 3)
