"""The frame-at-once validation (io/plain_detections.py, Checker.matrix's float case) decides
nothing on its own: on every input, good or bad, parse_frame gives what the
detection-by-detection parser gives -- the same Frame bit for bit, or the same InputError."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from vid2cad_fg.core.errors import InputError
from vid2cad_fg.io import detections as det_mod
from vid2cad_fg.io import json_io
from vid2cad_fg.io.detections import parse_frame
from vid2cad_fg.kit.synth.simulate import generate


@pytest.fixture(scope="module")
def frame() -> dict:
    doc = generate(None, seed=2, n_objects=5, n_frames=3, profile="medium").detections
    f = doc["frames"][1]
    assert len(f["detections"]) >= 3 and "rotation" in f["detections"][0]
    return f


def _outcome(value: dict, boxes: str, plain: bool, monkeypatch) -> object:
    """The parsed frame's fields (arrays as bytes) or the error message."""
    with monkeypatch.context() as m:
        if not plain:
            m.setattr(det_mod, "plain_detections", lambda *a: None)
            m.setattr(json_io, "_plain_matrix", lambda *a: None)
        try:
            f = parse_frame(copy.deepcopy(value), 4, boxes, "f.json")
        except InputError as exc:
            return ("error", str(exc))
    out = [f.index, f.time, f.image, _arr(f.camera.K), f.camera.width, f.camera.height,
           _arr(f.camera.world_to_camera)]
    for d in f.detections:
        out += [d.cls, d.score, d.cad_id, d.track_id, type(d.track_id)]
        out += [_arr(getattr(d, k)) for k in ("box", "center", "rotation", "scale",
                                              "shape_code")]
    return out


def _arr(a):
    if a is None:
        return None
    a = np.asarray(a)
    return (a.dtype.str, a.shape, a.flags.c_contiguous, a.tobytes())


BAD_DETECTION_VALUES = {
    "score": [1.0, 0.0, -0.0, 1.0000001, -1e-12, math.nan, math.inf, True, 1, "0.5", None],
    "class": ["", 3, None, ["chair"]],
    "box": [[10.0, 10.0, 10.0, 50.0], [10.0, 10.0, 10.5, 50.0], [10.0, 10.0, 11.0, 11.0],
            [50.0, 10.0, 10.0, 50.0], [10.0, 10.0, 2e6, 50.0], [10, 10, 60, 50],
            [10.0, 10.0, 60.0], [-12960.0, 10.0, 60.0, 50.0], [-12961.0, 10.0, 60.0, 50.0],
            [-1.0, -1.0, 1297.0, 969.0], [-1.5, 10.0, 60.0, 50.0], [1.0, 1.0, 1297.5, 60.0],
            [math.nan, 10.0, 60.0, 50.0], (10.0, 10.0, 60.0, 50.0), None, [[10.0]] * 4],
    "center": [None, [30.0, 30.0], [30.0, 30.0, 1.0], [30, 30], [1e6, 30.0], [2e6, 30.0],
               [-12960.0, 30.0], [-12961.0, 30.0], [math.inf, 30.0], "30,30"],
    "rotation": [None, [1.0, 0.0, 0.0, 0.0], [1.019, 0.0, 0.0, 0.0], [1.021, 0.0, 0.0, 0.0],
                 [0.0, 0.0, 0.0, 0.0], [1, 0, 0, 0], [1.0, 0.0, 0.0],
                 [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                 [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]], [math.nan, 0.0, 0.0, 0.0],
                 [1e300, 0.0, 0.0, 0.0]],
    "scale": [None, [1.0, 1.0, 1.0], [0.0, 1.0, 1.0], [-1.0, 1.0, 1.0], [1e-3, 1.0, 1.0],
              [9.9e-4, 1.0, 1.0], [1e3, 1.0, 1.0], [1000.5, 1.0, 1.0], [1, 1, 1],
              [1.0, 1.0]],
    "shape_code": [None, [], [0.5], [0.5] * 4097, [0.5] * 4096, [math.inf], [2e6], [1, 2]],
    "cad_id": [None, "", "x", 5],
    "track_id": [None, 0, -3, 2 ** 63 - 1, 2 ** 63, -(2 ** 63), -(2 ** 63) - 1, 3.0, 3.5,
                 True, "", "a", [1]],
    "mask": [None, {"size": [2, 2], "counts": [4]}, {"size": [2, 2]}],
    "extra_key": [1.0],
}


@pytest.mark.parametrize("key", sorted(BAD_DETECTION_VALUES))
@pytest.mark.parametrize("boxes", ["amodal", "modal"])
def test_a_detection_value_gives_what_the_general_parser_gives(frame, key, boxes,
                                                               monkeypatch):
    for value in BAD_DETECTION_VALUES[key]:
        for j in (0, 2):
            f = copy.deepcopy(frame)
            if value is None:
                f["detections"][j].pop(key, None)
            else:
                f["detections"][j][key] = value
            want = _outcome(f, boxes, False, monkeypatch)
            assert _outcome(f, boxes, True, monkeypatch) == want, (key, value, j)


def test_the_usual_frame_takes_the_plain_path(frame, monkeypatch):
    calls = []
    real = det_mod.plain_detections
    monkeypatch.setattr(det_mod, "plain_detections",
                        lambda *a: calls.append(real(*a)) or calls[-1])
    parse_frame(copy.deepcopy(frame), 0, "amodal")
    assert calls and calls[0] is not None and len(calls[0]) == len(frame["detections"])


def test_odd_detection_lists_give_what_the_general_parser_gives(frame, monkeypatch):
    for dets in ([], None, "x", [None], [1.0], [frame["detections"][0], "x"],
                 [dict(frame["detections"][0], box=[1.0, 2.0])] * 2):
        f = dict(copy.deepcopy(frame), detections=dets)
        want = _outcome(f, "amodal", False, monkeypatch)
        assert _outcome(f, "amodal", True, monkeypatch) == want, dets


CAMERA_VALUES = {
    "K": [[[1169.6, 0.0, 646.3], [0.0, 1167.1, 489.9], [0.0, 0.0, 1.0]],
          [[1169, 0, 646], [0, 1167, 489], [0, 0, 1]],
          [[1169.6, 0.0, 646.3], [0.0, math.nan, 489.9], [0.0, 0.0, 1.0]],
          [[1169.6, 0.0, 646.3], [0.0, 1167.1, 489.9]],
          [[1169.6, 0.0, 646.3], [0.0, 1167.1, 489.9], [0.0, 0.0, 1.0, 0.0]],
          [[1169.6, 0.0, 646.3], [0.0, 1167.1, 489.9], [0.0, 0.0, 2.0]], "K"],
    "last_row": [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0 + 1e-9],
                 [0.0, 0.0, 0.0, 1.0 + 2e-9], [1e-9, 0.0, 0.0, 1.0], [0, 0, 0, 1],
                 [0.0, 0.0, 0.0, math.inf]],
    "R_scale": [1.0, 1.00003, 1.00004, (1 + 1e-4) ** (1 / 3), (1 - 1e-4) ** (1 / 3),
                1.0 + 4.9e-5, 0.99996, 1.1],
    "R_flip": [0, 2],
}


@pytest.mark.parametrize("key", sorted(CAMERA_VALUES))
def test_a_camera_value_gives_what_the_general_parser_gives(frame, key, monkeypatch):
    for value in CAMERA_VALUES[key]:
        f = copy.deepcopy(frame)
        if key == "K":
            f["K"] = value
        elif key == "R_scale":                   # s R: R R^T - I = s^2 - 1, det = s^3
            for row in f["camera_to_world"][:3]:
                row[:3] = [value * x for x in row[:3]]
        elif key == "R_flip":
            for row in f["camera_to_world"][:3]:
                row[value] = -row[value]
        else:
            f["camera_to_world"][3] = value
        want = _outcome(f, "amodal", False, monkeypatch)
        assert _outcome(f, "amodal", True, monkeypatch) == want, (key, value)
