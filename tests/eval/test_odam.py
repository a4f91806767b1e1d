"""3D box IoU and the ODAM precision / recall / F1, against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tolerances import NUMERIC
from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval.odam import aggregate_odam, box_iou, odam_metrics

CUBE = (np.full(3, -0.5), np.full(3, 0.5))     # unit cube


def pose(t=(0, 0, 0), yaw=0.0, s=(1, 1, 1), cls="chair", score=None) -> ObjectPose:
    return ObjectPose(cls=cls, t=np.asarray(t, float), q=matrix_to_quat(rot_y(yaw)),
                      s=np.asarray(s, float), score=score)


def test_identical_boxes_have_iou_one():
    assert box_iou(pose(), CUBE, pose(), CUBE) == pytest.approx(1.0)


def test_half_shifted_cube():
    # overlap 0.5 x 1 x 1 = 0.5, union 1.5
    assert box_iou(pose(), CUBE, pose(t=(0.5, 0, 0)), CUBE) == pytest.approx(1 / 3)


def test_rotated_square_about_its_axis():
    # a unit square rotated 45 deg inside itself: intersection is a regular octagon of
    # area 2 (sqrt 2 - 1) * 2 ... = 0.828427; height 1
    inter = 2 * (np.sqrt(2) - 1)
    expected = inter / (2 - inter)
    assert box_iou(pose(), CUBE, pose(yaw=np.pi / 4), CUBE) == pytest.approx(expected, rel=1e-6)


def test_scaled_and_disjoint():
    assert box_iou(pose(), CUBE, pose(s=(2, 1, 1)), CUBE) == pytest.approx(0.5)
    assert box_iou(pose(), CUBE, pose(t=(3, 0, 0)), CUBE) == 0.0
    assert box_iou(pose(), CUBE, pose(t=(1.0, 0, 0)), CUBE) == pytest.approx(0.0, abs=NUMERIC)


def test_metrics_one_to_one_by_score_and_class():
    gt = Scene([pose(), pose(t=(5, 0, 0), cls="table")])
    pred = Scene([pose(t=(0.1, 0, 0), score=0.9),           # TP at all thresholds (IoU .818)
                  pose(t=(0.05, 0, 0), score=0.5),          # duplicate: FP
                  pose(t=(5, 0, 0), cls="chair", score=0.8)])  # wrong class: FP
    m = odam_metrics(gt, pred, lambda _o: CUBE)
    assert m["0.7"]["tp"] == 1 and m["0.7"]["precision"] == pytest.approx(1 / 3)
    assert m["0.7"]["recall"] == pytest.approx(0.5)
    assert m["0.7"]["f1"] == pytest.approx(2 * (1 / 3) * 0.5 / (1 / 3 + 0.5))
    shifted = Scene([pose(t=(0.4, 0, 0), score=0.9)])        # IoU 0.6/1.4 = 0.4286
    m2 = odam_metrics(gt, shifted, lambda _o: CUBE)
    assert m2["0.25"]["tp"] == 1 and m2["0.5"]["tp"] == 0


def test_aggregate_sums_counts():
    a = {"0.5": {"tp": 1, "n_pred": 1, "n_gt": 1}}
    b = {"0.5": {"tp": 0, "n_pred": 3, "n_gt": 1}}
    out = aggregate_odam([a, b])["0.5"]
    assert out["precision"] == pytest.approx(0.25) and out["recall"] == pytest.approx(0.5)
