"""Tiny contract ONNX models built directly with onnx.helper (no torch).

Each output is a constant ``(1, K, ...)`` array expanded to the batch size of the input;
``scores`` are multiplied by each image's mean input value, so different images give
different scores (a batching mix-up shows) while a uniform image of value 1 gives the
constants as they are.
"""

from __future__ import annotations

import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

CLASSES = ["chair", "table", "sofa"]
INPUT_HW = (64, 96)


def base_meta(changes: dict[str, str | None] | None = None) -> dict[str, str]:
    """Valid ``vid2cad.*`` metadata with ``changes``; a value of None removes the key."""
    changes = changes or {}
    meta = {
        "vid2cad.contract_version": "1",
        "vid2cad.classes": json.dumps(CLASSES),
        "vid2cad.input_size": json.dumps(list(INPUT_HW)),
        "vid2cad.boxes": "amodal",
        "vid2cad.nms": "false",
    }
    meta.update({k: v for k, v in changes.items() if v is not None})
    return {k: v for k, v in meta.items() if changes.get(k, "") is not None}


def constant_outputs(k: int = 3, code_dim: int | None = 4) -> dict[str, np.ndarray]:
    """Valid per-image outputs (K slots, without the batch axis)."""
    rng = np.random.default_rng(0)
    boxes = np.array([[10, 12, 40, 50], [11, 13, 41, 49], [60, 5, 90, 30]], float)[:k]
    out = {
        "boxes": boxes.astype(np.float32),
        "scores": np.linspace(0.9, 0.5, k).astype(np.float32),
        "classes": np.arange(k, dtype=np.int64) % len(CLASSES),
        "centers": ((boxes[:, :2] + boxes[:, 2:]) / 2).astype(np.float32),
        "rotations": np.tile([0.9, 0.1, 0.3, 0.0], (k, 1)).astype(np.float32),
        "scales": np.tile([0.5, 0.8, 0.6], (k, 1)).astype(np.float32),
    }
    if code_dim:
        out["shape_codes"] = rng.normal(size=(k, code_dim)).astype(np.float32)
    return out


def make_model(outputs: dict[str, np.ndarray] | None = None, meta: dict[str, str] | None = None,
               input_shape: list | None = None, input_name: str = "image",
               input_dtype: int = TensorProto.FLOAT, dynamic_k: bool = False) -> onnx.ModelProto:
    """A model whose outputs are ``outputs`` (per image) for every image of the batch."""
    outputs = constant_outputs() if outputs is None else outputs
    shape = input_shape or ["N", 3, *INPUT_HW]
    nodes = [helper.make_node("Shape", [input_name], ["in_shape"]),
             helper.make_node("Slice", ["in_shape", "zero", "one"], ["n"])]
    if input_dtype != TensorProto.FLOAT:
        nodes.append(helper.make_node("Cast", [input_name], ["x"], to=TensorProto.FLOAT))
    x = input_name if input_dtype == TensorProto.FLOAT else "x"
    nodes.append(helper.make_node("ReduceMean", [x], ["mean4"], axes=[1, 2, 3], keepdims=1))
    nodes.append(helper.make_node("Flatten", ["mean4"], ["mean"], axis=1))
    inits = [numpy_helper.from_array(np.array([0], np.int64), "zero"),
             numpy_helper.from_array(np.array([1], np.int64), "one")]
    graph_outputs = []
    for name, value in outputs.items():
        _add_output(name, value, nodes, inits, graph_outputs, dynamic_k)
    graph = helper.make_graph(nodes, "tiny", [helper.make_tensor_value_info(
        input_name, input_dtype, shape)], graph_outputs, initializer=inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    helper.set_model_props(model, base_meta() if meta is None else meta)
    return model


def _add_output(name: str, value: np.ndarray, nodes: list, inits: list, graph_outputs: list,
                dynamic_k: bool) -> None:
    """Expand the constant ``value`` (K, ...) to (N, K, ...) as graph output ``name``."""
    const = value[None]
    inits.append(numpy_helper.from_array(const, f"{name}_const"))
    inits.append(numpy_helper.from_array(np.array(const.shape[1:], np.int64), f"{name}_tail"))
    nodes.append(helper.make_node("Concat", ["n", f"{name}_tail"], [f"{name}_shape"], axis=0))
    src = f"{name}_const"
    if name == "scores":
        nodes.append(helper.make_node("Mul", [src, "mean"], ["scores_scaled"]))
        src = "scores_scaled"
    nodes.append(helper.make_node("Expand", [src, f"{name}_shape"], [name]))
    dtype = helper.np_dtype_to_tensor_dtype(value.dtype)
    dims = ["N", "K" if dynamic_k else value.shape[0], *value.shape[1:]]
    graph_outputs.append(helper.make_tensor_value_info(name, dtype, dims))


def save(model: onnx.ModelProto, path) -> str:
    onnx.save(model, str(path))
    return str(path)
