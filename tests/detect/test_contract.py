"""check_model: a valid model passes, each kind of contract breach gives one clear line."""

from __future__ import annotations

import json

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")

from vid2cad_fg.core.errors import Vid2CadError
from vid2cad_fg.detect.contract import ModelError, ModelInfo, check_model

from .onnx_models import CLASSES, INPUT_HW, base_meta, constant_outputs, make_model, save


def _raises(model, match: str, tmp_path) -> str:
    path = save(model, tmp_path / "model.onnx")
    with pytest.raises(ModelError) as exc:
        check_model(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: "), msg
    assert match in msg, msg
    assert "\n" not in msg
    return msg


def test_valid_model_from_path_proto_and_session(tmp_path):
    import onnxruntime as ort

    model = make_model()
    path = save(model, tmp_path / "ok.onnx")
    info = check_model(path)
    assert isinstance(info, ModelInfo)
    assert info.name == path
    assert info.classes == tuple(CLASSES) and info.input_hw == INPUT_HW
    assert info.box_kind == "amodal" and info.nms is False and info.resize == "letterbox"
    assert info.mean == (0.0, 0.0, 0.0) and info.std == (1.0, 1.0, 1.0)
    assert info.outputs[-1] == "shape_codes" and info.code_dim == 4
    assert info.batch is None and info.cad_codes is None
    assert check_model(model).classes == tuple(CLASSES)
    session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    assert check_model(session, name="x.onnx").name == "x.onnx"


def test_optional_metadata_and_outputs(tmp_path):
    codes = {"ids": ["a", "b"], "classes": ["chair", "sofa"], "codes": [[0, 1, 2, 3], [1, 1, 1, 1]]}
    meta = base_meta({"vid2cad.mean": "[0.485, 0.456, 0.406]",
                      "vid2cad.std": "[0.229, 0.224, 0.225]", "vid2cad.boxes": "modal",
                      "vid2cad.nms": "true", "vid2cad.resize": "stretch",
                      "vid2cad.pad_value": "114", "vid2cad.cad_codes": json.dumps(codes),
                      "vid2cad.solver_config": '{"weights": {"sb": 3.0}}'})
    info = check_model(make_model(meta=meta, dynamic_k=True))
    assert info.solver_config == {"weights": {"sb": 3.0}}
    assert info.mean == (0.485, 0.456, 0.406) and info.std[2] == 0.225
    assert info.box_kind == "modal" and info.nms and info.resize == "stretch"
    assert info.pad_value == 114.0
    assert info.cad_codes.ids == ("a", "b") and info.cad_codes.codes.shape == (2, 4)
    out = constant_outputs(code_dim=None)
    info = check_model(make_model(outputs=out))
    assert "shape_codes" not in info.outputs and info.code_dim is None


def test_fixed_input_size_and_batch_one(tmp_path):
    info = check_model(make_model(input_shape=[1, 3, *INPUT_HW]))
    assert info.batch == 1
    with pytest.raises(ModelError, match=r"has H = 32 but vid2cad.input_size says 64"):
        check_model(make_model(input_shape=["N", 3, 32, INPUT_HW[1]]))


def test_missing_output(tmp_path):
    out = constant_outputs()
    del out["centers"]
    _raises(make_model(outputs=out), "output 'centers' is missing", tmp_path)


def test_wrong_last_dim(tmp_path):
    out = constant_outputs()
    out["rotations"] = out["rotations"][:, :3].copy()
    msg = _raises(make_model(outputs=out), "output 'rotations'", tmp_path)
    assert msg.endswith("output 'rotations' has shape [N, 3, 3], expected [N, K, 4]")


def test_wrong_rank(tmp_path):
    out = constant_outputs()
    out["scores"] = out["scores"][:, None].copy()
    _raises(make_model(outputs=out), "output 'scores' has shape [N, 3, 1], expected [N, K]",
            tmp_path)


def test_wrong_dtype(tmp_path):
    out = constant_outputs()
    out["classes"] = out["classes"].astype(np.float32)
    _raises(make_model(outputs=out), "output 'classes' has dtype float32, expected int64",
            tmp_path)
    out = constant_outputs()
    out["boxes"] = out["boxes"].astype(np.float64)
    _raises(make_model(outputs=out), "output 'boxes' has dtype float64, expected float32",
            tmp_path)


def test_inconsistent_k(tmp_path):
    out = constant_outputs()
    out["scales"] = np.concatenate([out["scales"], out["scales"]])
    _raises(make_model(outputs=out), "disagree on the number of detection slots K", tmp_path)


def test_bad_input(tmp_path):
    _raises(make_model(input_name="images"), "expected exactly one input 'image'", tmp_path)
    _raises(make_model(input_dtype=onnx.TensorProto.UINT8), "input has dtype uint8", tmp_path)
    _raises(make_model(input_shape=["N", 4, *INPUT_HW]),
            "input 'image' has shape [N, 4, 64, 96], expected [N, 3, H, W]", tmp_path)


@pytest.mark.parametrize("key", ["vid2cad.classes", "vid2cad.input_size", "vid2cad.boxes",
                                 "vid2cad.nms", "vid2cad.contract_version"])
def test_missing_metadata(tmp_path, key):
    _raises(make_model(meta=base_meta({key: None})), f"metadata '{key}' is missing", tmp_path)


@pytest.mark.parametrize("key, value, match", [
    ("vid2cad.classes", "chair", "is not JSON"),
    ("vid2cad.classes", "[]", "must be a JSON list of unique non-empty class names"),
    ("vid2cad.classes", '["a", "a"]', "must be a JSON list of unique"),
    ("vid2cad.input_size", "64x96", "is not JSON"),
    ("vid2cad.input_size", "[64]", "must be JSON [H, W]"),
    ("vid2cad.input_size", "[0, 64]", "must be JSON [H, W]"),
    ("vid2cad.boxes", "visible", "must be amodal or modal"),
    ("vid2cad.nms", "yes", "must be true or false"),
    ("vid2cad.std", "[1, 0, 1]", "must be JSON [r, g, b] of positive finite numbers"),
    ("vid2cad.mean", "[0.5, 0.5]", "must be JSON [r, g, b]"),
    ("vid2cad.resize", "crop", "must be letterbox or stretch"),
    ("vid2cad.pad_value", "300", "must be a JSON number in 0..255"),
    ("vid2cad.cad_codes", '{"ids": ["a"], "classes": ["bed"], "codes": [[1, 2, 3, 4]]}',
     "classes must list one of the model's classes"),
    ("vid2cad.cad_codes", '{"ids": ["a"], "classes": ["chair"], "codes": [[1, 2]]}',
     "codes have 2 values, output 'shape_codes' has D = 4"),
    ("vid2cad.contract_version", "2", "contract version '2' is not supported"),
    ("vid2cad.solver_config", "[1]", "must be a JSON object of configuration overrides"),
    ("vid2cad.solver_config", "sb=3", "is not JSON"),
])
def test_bad_metadata(tmp_path, key, value, match):
    _raises(make_model(meta=base_meta({key: value})), match, tmp_path)


def test_missing_and_corrupt_file(tmp_path):
    with pytest.raises(ModelError, match="nope.onnx: no such model file"):
        check_model(tmp_path / "nope.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ModelError, match="bad.onnx: onnxruntime cannot load the model"):
        check_model(bad)
    with pytest.raises(ModelError, match="expected a model path"):
        check_model(42)


def test_model_error_is_a_vid2cad_error():
    assert issubclass(ModelError, Vid2CadError)
