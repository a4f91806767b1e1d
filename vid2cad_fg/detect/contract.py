"""The ONNX detector contract (docs/onnx_contract.md) and its checker.

A detector model has one input ``image`` float32 ``[N, 3, H, W]`` and the outputs of
:data:`OUTPUTS` (``shape_codes`` optional), plus ``vid2cad.*`` metadata_props. The checker
reads everything through onnxruntime (the ``onnx`` package is not needed) and raises
:class:`ModelError` with one line naming the model and the first problem found.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import Vid2CadError

__all__ = [
    "CONTRACT_VERSION", "INPUT_NAME", "META", "OPTIONAL_OUTPUTS", "OUTPUTS", "CadCodes",
    "ModelError", "ModelInfo", "cad_codes_from_json", "cad_codes_to_json", "check_model",
    "open_session", "parse_metadata",
]

CONTRACT_VERSION = 1
"""The contract version this code reads and writes (metadata ``vid2cad.contract_version``)."""
INPUT_NAME = "image"

# name -> (ONNX element type, expected shape); "N" batch, "K" detection slots, "D" code size.
OUTPUTS: dict[str, tuple[str, tuple[Any, ...]]] = {
    "boxes": ("tensor(float)", ("N", "K", 4)),
    "scores": ("tensor(float)", ("N", "K")),
    "classes": ("tensor(int64)", ("N", "K")),
    "centers": ("tensor(float)", ("N", "K", 2)),
    "rotations": ("tensor(float)", ("N", "K", 4)),
    "scales": ("tensor(float)", ("N", "K", 3)),
}
OPTIONAL_OUTPUTS: dict[str, tuple[str, tuple[Any, ...]]] = {
    "shape_codes": ("tensor(float)", ("N", "K", "D")),
}
ALL_OUTPUTS = {**OUTPUTS, **OPTIONAL_OUTPUTS}

META = {
    "contract_version": "vid2cad.contract_version",  # "1"
    "classes": "vid2cad.classes",            # JSON list of unique non-empty strings
    "input_size": "vid2cad.input_size",      # JSON [H, W]
    "boxes": "vid2cad.boxes",                # amodal | modal
    "nms": "vid2cad.nms",                    # true | false
    "mean": "vid2cad.mean",                  # optional JSON [r, g, b], default [0, 0, 0]
    "std": "vid2cad.std",                    # optional JSON [r, g, b], default [1, 1, 1]
    "resize": "vid2cad.resize",              # optional letterbox | stretch, default letterbox
    "pad_value": "vid2cad.pad_value",        # optional JSON number 0..255, default 0
    "cad_codes": "vid2cad.cad_codes",        # optional JSON {"ids", "classes", "codes"}
    "solver_config": "vid2cad.solver_config",  # optional JSON object: config overrides
}
MAX_INPUT_SIDE = 16384
BOX_KINDS = ("amodal", "modal")
RESIZE_MODES = ("letterbox", "stretch")
_DTYPE_NAMES = {"tensor(float)": "float32", "tensor(double)": "float64",
                "tensor(float16)": "float16", "tensor(int64)": "int64",
                "tensor(int32)": "int32", "tensor(bool)": "bool", "tensor(uint8)": "uint8"}


class ModelError(Vid2CadError):
    """An ONNX model that cannot be loaded or breaks the detector contract."""


@dataclass(frozen=True)
class CadCodes:
    """A CAD code table embedded in the model (``vid2cad.cad_codes``).

    Attributes:
        ids: (M,) CAD model ids (``cad_models[].id`` of detections.json).
        classes: (M,) class name of each model.
        codes: (M, D) float64 shape codes, comparable with the ``shape_codes`` output.
    """

    ids: tuple[str, ...]
    classes: tuple[str, ...]
    codes: np.ndarray


@dataclass(frozen=True)
class ModelInfo:
    """What :func:`check_model` learnt about a valid detector model.

    Attributes:
        name: the model file (or ``<model>``) as used in messages.
        classes: class names; ``classes`` output values index into this.
        input_hw: (H, W) the model's input size in pixels.
        mean, std: per-channel RGB normalisation, ``(rgb / 255 - mean) / std``.
        box_kind: ``amodal`` or ``modal``.
        nms: True when the model already applies NMS.
        resize: ``letterbox`` or ``stretch``.
        pad_value: raw 0..255 value of letterbox padding, before normalisation.
        cad_codes: the embedded CAD code table, or None.
        solver_config: configuration overrides the model recommends for solving its
            detections (configs/default.yaml keys, e.g. ``{"weights": {"sb": 3.0}}``).
        outputs: the contract outputs the model has, in contract order.
        code_dim: D of ``shape_codes``, None without it.
        batch: None for a dynamic batch dimension, else its fixed size (1).
        contract_version: the metadata's contract version.
    """

    name: str
    classes: tuple[str, ...]
    input_hw: tuple[int, int]
    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (1.0, 1.0, 1.0)
    box_kind: str = "amodal"
    nms: bool = False
    resize: str = "letterbox"
    pad_value: float = 0.0
    cad_codes: CadCodes | None = None
    solver_config: dict = field(default_factory=dict)
    outputs: tuple[str, ...] = tuple(OUTPUTS)
    code_dim: int | None = None
    batch: int | None = None
    contract_version: int = CONTRACT_VERSION


# --- entry points ----------------------------------------------------------------------------

def check_model(model: Any, name: str | None = None) -> ModelInfo:
    """Check that ``model`` follows the detector contract and return what it declares.

    Parameters:
        model: path of an ``.onnx`` file, an ``onnx.ModelProto`` or an
            ``onnxruntime.InferenceSession``.
        name: how to call the model in messages (default: its path, else ``<model>``).

    Raises:
        ModelError: one line, ``"<name>: <what is wrong>"``.
    """
    session, name = _as_session(model, name)
    _check_input(session, name)
    outputs, code_dim = _check_outputs(session, name)
    meta = session.get_modelmeta().custom_metadata_map
    info = parse_metadata(meta, name)
    _check_cross(session, info, name, code_dim)
    batch = _batch_dim(session, name)
    return replace(info, outputs=outputs, code_dim=code_dim, batch=batch)


def open_session(path: str | Path, providers: list[str] | tuple[str, ...] | None = None,
                 intra_op_threads: int = 0) -> Any:
    """An ``onnxruntime.InferenceSession`` of the file at ``path``.

    Raises:
        ModelError: the file is missing or onnxruntime cannot load it.
    """
    import onnxruntime as ort

    name = str(path)
    if not Path(path).is_file():
        raise ModelError(f"{name}: no such model file")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(intra_op_threads)
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(name, sess_options=opts,
                                    providers=list(providers or ["CPUExecutionProvider"]))
    except Exception as exc:  # noqa: BLE001 -- onnxruntime raises Fail, InvalidGraph, ...
        raise ModelError(f"{name}: onnxruntime cannot load the model ({_first_line(exc)})") \
            from None


def parse_metadata(meta: dict[str, str], name: str = "<model>") -> ModelInfo:
    """The :class:`ModelInfo` fields held by ``vid2cad.*`` metadata_props (outputs unset).

    Raises:
        ModelError: a required key is missing or a value is malformed.
    """
    version = _meta_version(meta, name)
    classes = _meta_classes(meta, name)
    hw = _meta_input_size(meta, name)
    mean = _meta_vec3(meta, "mean", name, (0.0, 0.0, 0.0), positive=False)
    std = _meta_vec3(meta, "std", name, (1.0, 1.0, 1.0), positive=True)
    kind = _meta_word(meta, "boxes", name, BOX_KINDS, None)
    nms = _meta_word(meta, "nms", name, ("true", "false"), None) == "true"
    resize = _meta_word(meta, "resize", name, RESIZE_MODES, "letterbox")
    pad = _meta_pad(meta, name)
    codes = _meta_cad_codes(meta, name, classes)
    return ModelInfo(name=name, classes=classes, input_hw=hw, mean=mean, std=std,
                     box_kind=kind, nms=nms, resize=resize, pad_value=pad, cad_codes=codes,
                     solver_config=_meta_solver_config(meta, name), contract_version=version)


# --- sessions --------------------------------------------------------------------------------

def _as_session(model: Any, name: str | None) -> tuple[Any, str]:
    """(session, name) for a path, a ModelProto or a session."""
    if hasattr(model, "get_modelmeta"):
        return model, name or getattr(model, "_model_path", None) or "<model>"
    if hasattr(model, "SerializeToString"):
        import onnxruntime as ort

        label = name or "<model>"
        try:
            return ort.InferenceSession(model.SerializeToString(),
                                        providers=["CPUExecutionProvider"]), label
        except Exception as exc:  # noqa: BLE001 -- onnxruntime raises its own types
            raise ModelError(f"{label}: onnxruntime cannot load the model "
                             f"({_first_line(exc)})") from None
    if isinstance(model, (str, Path)):
        return open_session(model), name or str(model)
    raise ModelError(f"{name or '<model>'}: expected a model path, an onnx.ModelProto or an "
                     f"onnxruntime.InferenceSession, got {type(model).__name__}")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


# --- inputs and outputs ----------------------------------------------------------------------

def _check_input(session: Any, name: str) -> None:
    """Exactly one input, ``image`` float32 of rank 4 with 3 channels."""
    inputs = session.get_inputs()
    names = [i.name for i in inputs]
    if names != [INPUT_NAME]:
        raise ModelError(f"{name}: inputs are {names}, expected exactly one input "
                         f"'{INPUT_NAME}'")
    arg = inputs[0]
    _check_dtype(arg, "input", "tensor(float)", name)
    shape = list(arg.shape or [])
    if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
        raise ModelError(f"{name}: input '{INPUT_NAME}' has shape {_fmt(shape, 'NCHW')}, "
                         f"expected [N, 3, H, W]")


def _check_outputs(session: Any, name: str) -> tuple[tuple[str, ...], int | None]:
    """(contract outputs present, in contract order; D of shape_codes or None)."""
    args = {o.name: o for o in session.get_outputs()}
    for out in OUTPUTS:
        if out not in args:
            raise ModelError(f"{name}: output '{out}' is missing (outputs are "
                             f"{sorted(args)}, expected {list(OUTPUTS)})")
    present = tuple(o for o in ALL_OUTPUTS if o in args)
    ks = set()
    for out in present:
        shape = _check_output(args[out], out, name)
        if isinstance(shape[1], int):
            ks.add(shape[1])
    if len(ks) > 1:
        raise ModelError(f"{name}: outputs disagree on the number of detection slots K "
                         f"({sorted(ks)})")
    code_dim = args["shape_codes"].shape[2] if "shape_codes" in args else None
    return present, code_dim


def _check_output(arg: Any, out: str, name: str) -> list:
    """Dtype, rank and fixed dims of one output; returns its shape."""
    dtype, expected = ALL_OUTPUTS[out]
    _check_dtype(arg, f"output '{out}'", dtype, name)
    shape = list(arg.shape or [])
    bad = len(shape) != len(expected)
    for dim, want in zip(shape, expected):
        if isinstance(want, int) and dim != want:
            bad = True
        if want == "D" and not (isinstance(dim, int) and dim >= 1):
            bad = True
    if bad:
        want = "[N, K, D] with a static D >= 1" if out == "shape_codes" else _fmt(expected)
        raise ModelError(f"{name}: output '{out}' has shape {_fmt(shape)}, expected {want}")
    return shape


def _check_dtype(arg: Any, what: str, dtype: str, name: str) -> None:
    if arg.type != dtype:
        got = _DTYPE_NAMES.get(arg.type, arg.type)
        raise ModelError(f"{name}: {what} has dtype {got}, expected {_DTYPE_NAMES[dtype]}")


def _batch_dim(session: Any, name: str) -> int | None:
    """None when the batch dimension is dynamic, else 1; a fixed batch > 1 is refused."""
    dims = [session.get_inputs()[0].shape[0]]
    dims += [o.shape[0] for o in session.get_outputs() if o.name in ALL_OUTPUTS]
    fixed = {d for d in dims if isinstance(d, int)}
    if not fixed:
        return None
    if fixed != {1}:
        raise ModelError(f"{name}: fixed batch dimension {sorted(fixed)}, expected a dynamic "
                         f"N (or a fixed 1)")
    return 1


def _check_cross(session: Any, info: ModelInfo, name: str, code_dim: int | None) -> None:
    """Static H, W of the input agree with ``vid2cad.input_size``; code sizes agree."""
    h, w = session.get_inputs()[0].shape[2:4]
    for got, want, axis in ((h, info.input_hw[0], "H"), (w, info.input_hw[1], "W")):
        if isinstance(got, int) and got != want:
            raise ModelError(f"{name}: input '{INPUT_NAME}' has {axis} = {got} but "
                             f"{META['input_size']} says {want}")
    codes = info.cad_codes
    if codes is not None and code_dim is not None and codes.codes.shape[1] != code_dim:
        raise ModelError(f"{name}: {META['cad_codes']} codes have {codes.codes.shape[1]} "
                         f"values, output 'shape_codes' has D = {code_dim}")


def _fmt(shape: list | tuple, names: str = "NK") -> str:
    """``[N, K, 3]``: dynamic dims by their role letter, static ones by value."""
    parts = []
    for i, d in enumerate(shape):
        if isinstance(d, int):
            parts.append(str(d))
        else:
            parts.append(names[i] if i < len(names) else (str(d) if d else "?"))
    return "[" + ", ".join(parts) + "]"


# --- metadata --------------------------------------------------------------------------------

def _meta_raw(meta: dict[str, str], field: str, name: str, required: bool, what: str) -> Any:
    key = META[field]
    if key not in meta:
        if required:
            raise ModelError(f"{name}: metadata '{key}' is missing (expected {what})")
        return None
    return meta[key]


def _meta_json(meta: dict[str, str], field: str, name: str, required: bool, what: str) -> Any:
    raw = _meta_raw(meta, field, name, required, what)
    if raw is None:
        return None
    try:
        return json.loads(raw)
    except json.JSONDecodeError:
        raise ModelError(f"{name}: metadata '{META[field]}' is not JSON (expected {what}), "
                         f"got {raw[:60]!r}") from None


def _bad(name: str, field: str, what: str, got: object) -> ModelError:
    text = repr(got)
    text = text if len(text) <= 60 else text[:57] + "..."
    return ModelError(f"{name}: metadata '{META[field]}' must be {what}, got {text}")


def _meta_version(meta: dict[str, str], name: str) -> int:
    raw = _meta_raw(meta, "contract_version", name, True, f'"{CONTRACT_VERSION}"')
    if raw.strip() != str(CONTRACT_VERSION):
        raise ModelError(f"{name}: contract version {raw!r} is not supported (this "
                         f"vid2cad-fg reads version {CONTRACT_VERSION})")
    return CONTRACT_VERSION


def _meta_classes(meta: dict[str, str], name: str) -> tuple[str, ...]:
    what = "a JSON list of unique non-empty class names"
    value = _meta_json(meta, "classes", name, True, what)
    ok = isinstance(value, list) and value and all(isinstance(c, str) and c for c in value)
    if not ok or len(set(value)) != len(value):
        raise _bad(name, "classes", what, value)
    return tuple(value)


def _meta_input_size(meta: dict[str, str], name: str) -> tuple[int, int]:
    what = f"JSON [H, W], two integers in 1..{MAX_INPUT_SIDE}"
    value = _meta_json(meta, "input_size", name, True, what)
    ok = isinstance(value, list) and len(value) == 2
    ok = ok and all(isinstance(v, int) and not isinstance(v, bool)
                    and 1 <= v <= MAX_INPUT_SIDE for v in value)
    if not ok:
        raise _bad(name, "input_size", what, value)
    return int(value[0]), int(value[1])


def _meta_vec3(meta: dict[str, str], field: str, name: str, default: tuple,
               positive: bool) -> tuple[float, float, float]:
    what = "JSON [r, g, b] of " + ("positive " if positive else "") + "finite numbers"
    value = _meta_json(meta, field, name, False, what)
    if value is None:
        return default
    ok = isinstance(value, list) and len(value) == 3 and all(_is_num(v) for v in value)
    if not ok or (positive and min(value) <= 0):
        raise _bad(name, field, what, value)
    return tuple(float(v) for v in value)


def _meta_word(meta: dict[str, str], field: str, name: str, allowed: tuple[str, ...],
               default: str | None) -> str:
    what = " or ".join(allowed)
    raw = _meta_raw(meta, field, name, default is None, what)
    if raw is None:
        return default
    if raw.strip() not in allowed:
        raise _bad(name, field, what, raw)
    return raw.strip()


def _meta_pad(meta: dict[str, str], name: str) -> float:
    what = "a JSON number in 0..255"
    value = _meta_json(meta, "pad_value", name, False, what)
    if value is None:
        return 0.0
    if not (_is_num(value) and 0 <= value <= 255):
        raise _bad(name, "pad_value", what, value)
    return float(value)


def _meta_cad_codes(meta: dict[str, str], name: str,
                    classes: tuple[str, ...]) -> CadCodes | None:
    what = 'JSON {"ids": [M strings], "classes": [M class names], "codes": [M lists of D numbers]}'
    value = _meta_json(meta, "cad_codes", name, False, what)
    if value is None:
        return None
    try:
        return cad_codes_from_json(value, classes)
    except ValueError as exc:
        raise ModelError(f"{name}: metadata '{META['cad_codes']}': {exc}") from None


def _meta_solver_config(meta: dict[str, str], name: str) -> dict:
    what = "a JSON object of configuration overrides"
    value = _meta_json(meta, "solver_config", name, False, what)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise _bad(name, "solver_config", what, value)
    from ..core.config import check_recommendation
    from ..core.errors import ConfigError

    try:
        check_recommendation(value)
    except ConfigError as exc:
        raise _bad(name, "solver_config", f"{what} a detector may recommend ({exc})",
                   value) from None
    return value


def cad_codes_from_json(value: object, classes: tuple[str, ...] | list[str]) -> CadCodes:
    """Parse a CAD code table; ``classes`` are the model's class names.

    Raises:
        ValueError: a one-line description of what is wrong.
    """
    if not isinstance(value, dict) or not {"ids", "classes", "codes"} <= set(value):
        raise ValueError('expected an object with keys "ids", "classes", "codes"')
    ids, cls, codes = value["ids"], value["classes"], value["codes"]
    if not (isinstance(ids, list) and ids and all(isinstance(i, str) and i for i in ids)):
        raise ValueError("ids must be a non-empty list of non-empty strings")
    if len(set(ids)) != len(ids):
        raise ValueError("ids must be unique")
    if not isinstance(cls, list) or len(cls) != len(ids) or any(c not in classes for c in cls):
        raise ValueError(f"classes must list one of the model's classes {list(classes)} "
                         f"per id")
    rows = codes if isinstance(codes, list) and len(codes) == len(ids) else None
    ok = rows is not None and all(isinstance(r, list) and r and all(_is_num(v) for v in r)
                                  for r in rows)
    if not ok or len({len(r) for r in rows}) != 1:
        raise ValueError("codes must hold one list of D finite numbers per id (same D)")
    return CadCodes(ids=tuple(ids), classes=tuple(cls), codes=np.asarray(rows, dtype=float))


def cad_codes_to_json(codes: CadCodes) -> str:
    """The ``vid2cad.cad_codes`` metadata value of ``codes``."""
    return json.dumps({"ids": list(codes.ids), "classes": list(codes.classes),
                       "codes": codes.codes.tolist()})


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
