"""The shipped default detector (models/default_detector.onnx): it follows the contract and
finds the objects of a held-out rendered scene."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vid2cad_fg.detect.contract import check_model
from vid2cad_fg.detect.runner import Detector

MODEL = Path(__file__).resolve().parents[2] / "models" / "default_detector.onnx"
HELD_OUT_SEED = 4000          # training uses seeds >= 100000

pytestmark = pytest.mark.skipif(not MODEL.is_file(), reason=f"{MODEL} is absent")


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    lo, hi = np.maximum(a[:2], b[:, :2]), np.minimum(a[2:], b[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
    union = np.prod(a[2:] - a[:2]) + np.prod(b[:, 2:] - b[:, :2], axis=1) - inter
    return inter / union


def test_default_model_follows_the_contract():
    info = check_model(MODEL)
    assert info.box_kind == "amodal"
    assert {"chair", "table", "sofa", "cabinet"} <= set(info.classes)
    assert info.code_dim == 8 and info.cad_codes is not None
    assert MODEL.stat().st_size < 25 * 2 ** 20


def test_default_model_finds_the_objects_of_a_held_out_scene(tmp_path):
    from vid2cad_fg.kit.synth.render import render_frames
    from vid2cad_fg.kit.synth.simulate import generate

    video = generate(tmp_path, seed=HELD_OUT_SEED, n_objects=6, n_frames=3, profile="clean",
                     intrinsics="vga")
    images = render_frames(video)
    found = Detector(MODEL).detect(images)
    hits = total = 0
    for k, (frame, preds) in enumerate(zip(video.detections["frames"], found)):
        vis = video.visibility[k]
        for g in frame["detections"]:
            box = np.array(g["box"])
            if vis.visible[g["track_id"]] < 0.5 or min(box[2:] - box[:2]) < 40:
                continue                                   # only clearly visible objects
            total += 1
            same = np.array([p["box"] for p in preds if p["class"] == g["class"]])
            hits += bool(len(same)) and _iou(box, same).max() > 0.5
    assert total >= 3
    assert hits >= 0.6 * total, f"{hits} of {total} visible objects found"
    for p in (d for frame in found for d in frame):
        assert np.isclose(np.linalg.norm(p["rotation"]), 1.0) and min(p["scale"]) > 0
