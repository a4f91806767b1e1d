"""Detector on constant-output ONNX models: pixel mapping, NMS, thresholds, batching."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("onnx")

from tests.tolerances import FLOAT32, ROUNDING
from vid2cad_fg.core.errors import ConfigError, InputError
from vid2cad_fg.detect.contract import ModelError
from vid2cad_fg.detect.preprocess import letterbox_transform, resize_transform
from vid2cad_fg.detect.runner import Detector, detections_frames, nms
from vid2cad_fg.io.detections import parse_detections

from .onnx_models import CLASSES, INPUT_HW, base_meta, constant_outputs, make_model, save


def _white(h: int, w: int) -> np.ndarray:
    """A uniform image of value 255: the test models then output their constants as is."""
    return np.full((h, w, 3), 255, np.uint8)


def _detector(tmp_path, outputs=None, meta=None, **kwargs) -> Detector:
    path = save(make_model(outputs=outputs, meta=meta), tmp_path / "det.onnx")
    kwargs.setdefault("score_threshold", 0.1)
    return Detector(path, **kwargs)


def _outputs(rows: list[tuple[list[float], float, int]]) -> dict[str, np.ndarray]:
    """Outputs with the given (box, score, class) slots, valid constants elsewhere."""
    out = constant_outputs(k=1)
    k = len(rows)
    out = {name: np.repeat(v, k, axis=0) for name, v in out.items()}
    out["boxes"] = np.array([r[0] for r in rows], np.float32)
    out["scores"] = np.array([r[1] for r in rows], np.float32)
    out["classes"] = np.array([r[2] for r in rows], np.int64)
    out["centers"] = ((out["boxes"][:, :2] + out["boxes"][:, 2:]) / 2).astype(np.float32)
    return out


@pytest.mark.parametrize("resize", ["letterbox", "stretch"])
@pytest.mark.parametrize("hw", [(480, 640), (968, 1296), (300, 100)])
def test_maps_back_to_original_pixels(tmp_path, resize, hw):
    meta = base_meta({"vid2cad.resize": resize})
    det = _detector(tmp_path, meta=meta, nms_iou=1.0)
    [dets] = det.detect([_white(*hw)])
    raw = constant_outputs()
    make = letterbox_transform if resize == "letterbox" else resize_transform
    tf = make(hw, INPUT_HW)
    assert len(dets) == 3
    for d, box, ctr, cls, code in zip(dets, raw["boxes"], raw["centers"], raw["classes"],
                                      raw["shape_codes"]):
        np.testing.assert_allclose(d["box"], tf.boxes_to_image(box), rtol=FLOAT32)
        np.testing.assert_allclose(d["center"], tf.points_to_image(ctr), rtol=FLOAT32)
        assert d["class"] == CLASSES[cls]
        np.testing.assert_allclose(d["shape_code"], code, rtol=FLOAT32)
        assert np.isclose(np.linalg.norm(d["rotation"]), 1.0, atol=ROUNDING)
        np.testing.assert_allclose(d["scale"], [0.5, 0.8, 0.6], rtol=FLOAT32)
    assert [d["score"] for d in dets] == sorted((d["score"] for d in dets), reverse=True)


def test_letterbox_centre_maps_exactly(tmp_path):
    # input 64x96; image 480x640 -> scale 2/15, content 64x85.33.. -> resized 85 wide, padded 5
    out = _outputs([([5.0, 0.0, 90.0, 64.0], 0.9, 0)])
    [dets] = _detector(tmp_path, outputs=out).detect([_white(480, 640)])
    np.testing.assert_allclose(dets[0]["box"], [0, 0, 640, 480], atol=1e-4)
    np.testing.assert_allclose(dets[0]["center"], [320, 240], atol=1e-4)


def test_nms_same_class_only(tmp_path):
    a = [10.0, 10.0, 40.0, 40.0]
    dup = [11.0, 11.0, 41.0, 41.0]     # IoU with a ~ 0.88
    out = _outputs([(a, 0.9, 0), (dup, 0.8, 0), (dup, 0.7, 1), ([60, 5, 90, 30], 0.6, 0)])
    [dets] = _detector(tmp_path, outputs=out, nms_iou=0.5).detect([_white(64, 96)])
    assert [(d["class"], round(d["score"], 3)) for d in dets] == [
        ("chair", 0.9), ("table", 0.7), ("chair", 0.6)]
    [dets] = _detector(tmp_path, outputs=out, nms_iou=0.95).detect([_white(64, 96)])
    assert len(dets) == 4


def test_model_side_nms_is_trusted(tmp_path):
    a = [10.0, 10.0, 40.0, 40.0]
    out = _outputs([(a, 0.9, 0), (a, 0.8, 0)])
    det = _detector(tmp_path, outputs=out, meta=base_meta({"vid2cad.nms": "true"}))
    assert len(det.detect([_white(64, 96)])[0]) == 2


def test_score_threshold_padding_and_max_detections(tmp_path):
    rows = [([10.0 + i, 10, 20 + i, 20], s, i % 3) for i, s in
            enumerate([0.9, 0.6, 0.35, 0.25, 0.0])]
    out = _outputs(rows)
    det = _detector(tmp_path, outputs=out, score_threshold=0.3, nms_iou=1.0)
    assert [round(d["score"], 2) for d in det.detect([_white(64, 96)])[0]] == [0.9, 0.6, 0.35]
    det = _detector(tmp_path, outputs=out, score_threshold=0.0, nms_iou=1.0)
    assert len(det.detect([_white(64, 96)])[0]) == 4          # score 0 = padding slot
    det = _detector(tmp_path, outputs=out, score_threshold=0.0, nms_iou=1.0,
                    max_detections=2)
    assert [round(d["score"], 2) for d in det.detect([_white(64, 96)])[0]] == [0.9, 0.6]


def test_degenerate_and_modal(tmp_path):
    out = _outputs([([10.0, 10, 5, 20], 0.9, 0), ([-30.0, -10, 50, 40], 0.8, 0),
                    ([200.0, 10, 250, 20], 0.7, 1)])
    meta = base_meta({"vid2cad.boxes": "modal"})
    [dets] = _detector(tmp_path, outputs=out, meta=meta).detect([_white(64, 96)])
    assert [d["box"] for d in dets] == [[0.0, 0.0, 50.0, 40.0]]   # x0>x1 and off-image dropped
    [dets] = _detector(tmp_path, outputs=out).detect([_white(64, 96)])
    assert [d["box"] for d in dets] == [[-30.0, -10.0, 50.0, 40.0], [200.0, 10.0, 250.0, 20.0]]


def test_batching_matches_one_by_one(tmp_path):
    rng = np.random.default_rng(3)
    sizes = [(480, 640), (968, 1296), (300, 100), (64, 96), (200, 200)]
    images = [rng.integers(100, 256, size=(*hw, 3), dtype=np.uint8) for hw in sizes]
    batched = _detector(tmp_path, batch_size=3).detect(images)
    single = _detector(tmp_path, batch_size=1)
    one_by_one = [single.detect([im])[0] for im in images]
    assert len(batched) == len(images)
    for a, b in zip(batched, one_by_one):
        assert [d["class"] for d in a] == [d["class"] for d in b]
        for da, db in zip(a, b):
            np.testing.assert_allclose(da["box"], db["box"], rtol=FLOAT32)
            assert da["score"] == pytest.approx(db["score"], rel=1e-5)
    scores = [a[0]["score"] for a in batched]
    assert len(set(np.round(scores, 4))) > 1                  # images really differ
    assert _detector(tmp_path).detect([]) == []


def test_frames_are_valid_detections_json(tmp_path):
    det = _detector(tmp_path, batch_size=2)
    K = [[500.0, 0, 320], [0, 500, 240], [0, 0, 1]]
    frames = [{"index": i, "image": _white(480, 640), "K": np.array(K), "image_name": f"{i}.jpg",
               "camera_to_world": np.eye(4), "time": i * 0.5} for i in range(3)]
    out = detections_frames(det, frames)
    doc = {"format": "vid2cad-detections", "version": 1, "boxes": det.box_kind,
           "cad_models": det.cad_models(), "frames": out}
    json.dumps(doc)
    ds = parse_detections(doc, file="det.json")
    assert len(ds.frames) == 3 and len(ds.frames[0].detections) == 3
    assert out[1]["image"] == "1.jpg" and out[1]["width"] == 640 and out[1]["K"] == K
    bad = dict(frames[0], width=100)
    with pytest.raises(InputError, match=r"frames\[0\]\.width: expected 640"):
        detections_frames(det, [bad])
    with pytest.raises(InputError, match=r"frames\[0\]\.camera_to_world: expected exactly one"):
        detections_frames(det, [dict(frames[0], world_to_camera=np.eye(4))])


def test_cad_models_from_metadata(tmp_path):
    codes = {"ids": ["m1"], "classes": ["chair"], "codes": [[0.0, 1.0, 2.0, 3.0]]}
    det = _detector(tmp_path, meta=base_meta({"vid2cad.cad_codes": json.dumps(codes)}))
    assert det.cad_models() == [{"id": "m1", "class": "chair", "code": [0.0, 1.0, 2.0, 3.0]}]


def test_broken_model_outputs(tmp_path):
    out = _outputs([([10.0, 10, 20, 20], 0.9, 7)])
    with pytest.raises(ModelError, match="output 'classes' holds index 7"):
        _detector(tmp_path, outputs=out).detect([_white(64, 96)])
    out = _outputs([([10.0, 10, 20, 20], 3.0, 0)])
    with pytest.raises(ModelError, match=r"output 'scores' holds 3, expected scores in \[0, 1\]"):
        _detector(tmp_path, outputs=out).detect([_white(64, 96)])


def test_bad_parameters_and_images(tmp_path):
    with pytest.raises(ConfigError, match="detect.batch_size: expected an integer >= 1"):
        _detector(tmp_path, batch_size=0)
    with pytest.raises(ConfigError, match="detect.nms_iou"):
        _detector(tmp_path, nms_iou=0)
    with pytest.raises(ConfigError, match="none of .*NoSuchExecutionProvider"):
        _detector(tmp_path, providers=["NoSuchExecutionProvider"])
    with pytest.raises(ConfigError, match="detect.model: no ONNX model given"):
        Detector.from_config({"model": None})
    with pytest.raises(InputError, match=r"images\[1\]: expected an \(h, w, 3\) uint8"):
        _detector(tmp_path).detect([_white(4, 4), np.zeros((4, 4), np.uint8)])
    with pytest.raises(ModelError, match="no such model file"):
        Detector(tmp_path / "missing.onnx")


def test_from_config(tmp_path):
    path = save(make_model(), tmp_path / "det.onnx")
    cfg = {"model": None, "providers": ["CPUExecutionProvider"], "intra_op_threads": 1,
           "batch_size": 2, "score_threshold": 0.6, "nms_iou": 0.5, "max_detections": 50}
    det = Detector.from_config(cfg, model_path=path)
    assert det.batch_size == 2 and det.score_threshold == 0.6
    assert len(det.detect([_white(64, 96)])[0]) == 2


def test_nms_function():
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [0, 0, 10, 10], [50, 50, 60, 60]], float)
    scores = np.array([0.5, 0.9, 0.8, 0.1])
    classes = np.array([0, 0, 1, 0])
    assert nms(boxes, scores, classes, 0.5).tolist() == [1, 2, 3]
    assert nms(boxes[:0], scores[:0], classes[:0], 0.5).tolist() == []
