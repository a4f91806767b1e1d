"""Export a PyTorch detector to a contract ONNX model (docs/onnx_contract.md).

    python tools/export_onnx.py --module pkg.mod:ClassName [--checkpoint FILE] \\
        --classes chair,table --input-size 480x640 -o model.onnx \\
        [--boxes amodal|modal] [--mean r,g,b --std r,g,b] [--opset N] [--nms]

The class is built with no arguments (weights from ``--checkpoint``, a state_dict read with
``torch.load(weights_only=True)``); ``forward(image)`` takes float32 ``[N, 3, H, W]`` and
returns a dict with the contract's outputs. The model is exported with a dynamic batch
dimension and the ``vid2cad.*`` metadata, then checked three ways: ``onnx.checker``
(full_check), vid2cad's contract checker, and torch vs onnxruntime on a random batch of
another size. Only a model that passes all three is renamed onto ``-o``; nothing is written
there otherwise. Every known failure is one line ``export_onnx: error: ...``, exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

try:
    from vid2cad_fg.core.errors import Vid2CadError
except ImportError:  # run from a checkout that is not installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from vid2cad_fg.core.errors import Vid2CadError

PROG = "export_onnx"
INSTALL_HINT = "pip install 'vid2cad-fg[export]'"
MIN_SIDE, MAX_SIDE = 32, 4096          # --input-size bounds, pixels per side
OPSETS = {"torchscript": (13, 20), "dynamo": (18, 23)}   # --opset range per exporter
DEFAULT_OPSET = {"torchscript": 17, "dynamo": 18}
TRACE_BATCH, CHECK_BATCH = 2, 3        # batch sizes of the trace and of the parity check
FLOAT_OUTPUTS = ("boxes", "scores", "centers", "rotations", "scales", "shape_codes")


class ExportError(Exception):
    """A known failure: printed as one line, exit status 2."""


@dataclass(frozen=True)
class Options:
    """Validated command-line options."""

    module: str
    attr: str
    checkpoint: Path | None
    classes: list[str]
    input_hw: tuple[int, int]
    output: Path
    boxes: str
    mean: list[float]
    std: list[float]
    resize: str
    pad_value: float
    opset: int
    nms: bool
    exporter: str
    cad_codes: Path | None
    solver_config: dict
    atol: float
    rtol: float
    seed: int


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, no usage block
        raise ExportError(message)


# --- options ---------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Export a PyTorch detector to a vid2cad contract "
                "ONNX model, check it, and write it only if every check passes.")
    p.add_argument("--module", required=True, metavar="PKG.MOD:CLASS",
                   help="the nn.Module class (importable from the current directory)")
    p.add_argument("--checkpoint", type=Path, help="state_dict file (torch.save)")
    p.add_argument("--classes", required=True, help="comma-separated unique class names")
    p.add_argument("--input-size", required=True, metavar="HxW",
                   help=f"model input size, each side in {MIN_SIDE}..{MAX_SIDE}")
    p.add_argument("-o", "--output", required=True, type=Path, help="the .onnx file to write")
    p.add_argument("--boxes", choices=("amodal", "modal"), default="amodal",
                   help="what the boxes output means (default amodal)")
    p.add_argument("--mean", default="0,0,0", help="RGB mean of (rgb / 255) (default 0,0,0)")
    p.add_argument("--std", default="1,1,1", help="RGB std of (rgb / 255) (default 1,1,1)")
    p.add_argument("--resize", choices=("letterbox", "stretch"), default="letterbox",
                   help="how the runner fits an image to the input (default letterbox)")
    p.add_argument("--pad-value", type=float, default=0.0,
                   help="raw 0..255 value of letterbox padding (default 0)")
    p.add_argument("--opset", type=int, help="ONNX opset (torchscript 13..20, default 17; "
                   "dynamo 18..23, default 18)")
    p.add_argument("--nms", action="store_true", help="the model already applies NMS")
    p.add_argument("--exporter", choices=tuple(OPSETS), default="torchscript",
                   help="torch.onnx exporter: torchscript (dynamo=False, default, needs only "
                        "torch + onnx) or dynamo (needs onnxscript)")
    p.add_argument("--cad-codes", type=Path, metavar="JSON",
                   help='CAD code table {"ids": [...], "classes": [...], "codes": [[...]]}')
    p.add_argument("--solver-config", metavar="JSON",
                   help='configuration overrides recommended for solving this model\'s '
                        'detections, a JSON object, e.g. \'{"weights": {"sb": 3.0}}\'')
    p.add_argument("--atol", type=float, default=1e-4, help="parity tolerance (default 1e-4)")
    p.add_argument("--rtol", type=float, default=1e-4,
                   help="relative parity tolerance, for pixel-sized outputs (default 1e-4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random check inputs")
    return p


def parse_options(argv: list[str] | None) -> Options:
    """Parse and bound every option (no torch needed); ExportError on the first bad one."""
    a = build_parser().parse_args(argv)
    module, _, attr = a.module.partition(":")
    if not module or not attr or not all(p.isidentifier() for p in module.split(".")) \
            or not attr.isidentifier():
        raise ExportError(f"--module: expected PKG.MOD:CLASS, got {a.module!r}")
    exporter = a.exporter
    opset = DEFAULT_OPSET[exporter] if a.opset is None else a.opset
    lo, hi = OPSETS[exporter]
    if not lo <= opset <= hi:
        raise ExportError(f"--opset: {opset} is outside {lo}..{hi} (the {exporter} exporter)")
    if not 0 <= a.pad_value <= 255:
        raise ExportError(f"--pad-value: expected a number in 0..255, got {a.pad_value:g}")
    if not (0 <= a.atol <= 1 and 0 <= a.rtol <= 1):
        raise ExportError("--atol/--rtol: expected numbers in 0..1")
    return Options(module=module, attr=attr, checkpoint=_existing(a.checkpoint, "--checkpoint"),
                   classes=_classes(a.classes), input_hw=_input_size(a.input_size),
                   output=a.output, boxes=a.boxes, mean=_vec3(a.mean, "--mean", False),
                   std=_vec3(a.std, "--std", True), resize=a.resize, pad_value=a.pad_value,
                   opset=opset, nms=a.nms, exporter=exporter,
                   cad_codes=_existing(a.cad_codes, "--cad-codes"),
                   solver_config=_solver_config(a.solver_config), atol=a.atol, rtol=a.rtol,
                   seed=a.seed)


def _solver_config(text: str | None) -> dict:
    """The --solver-config object, checked against configs/default.yaml's keys."""
    if text is None:
        return {}
    from vid2cad_fg.core.config import check_overrides
    from vid2cad_fg.core.errors import ConfigError

    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise ExportError(f"--solver-config: not JSON: {text[:60]!r}") from None
    if not isinstance(value, dict):
        raise ExportError(f"--solver-config: expected a JSON object, got {text[:60]!r}")
    try:
        check_overrides(value)
    except ConfigError as exc:
        raise ExportError(f"--solver-config: {exc}") from None
    return value


def _classes(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",")]
    if not text.strip() or any(not c for c in names):
        raise ExportError(f"--classes: expected comma-separated non-empty names, got {text!r}")
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise ExportError(f"--classes: names must be unique, repeated: {','.join(dup)}")
    return names


def _input_size(text: str) -> tuple[int, int]:
    parts = text.lower().split("x")
    ok = len(parts) == 2 and all(p.strip().isdigit() for p in parts)
    hw = tuple(int(p) for p in parts) if ok else ()
    if not ok or not all(MIN_SIDE <= v <= MAX_SIDE for v in hw):
        raise ExportError(f"--input-size: expected HxW with each side in {MIN_SIDE}..{MAX_SIDE}"
                          f", got {text!r}")
    return hw


def _vec3(text: str, flag: str, positive: bool) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    ok = len(values) == 3 and all(np.isfinite(values)) and (not positive or min(values) > 0)
    if not ok:
        kind = "positive " if positive else ""
        raise ExportError(f"{flag}: expected three {kind}numbers r,g,b, got {text!r}")
    return values


def _existing(path: Path | None, flag: str) -> Path | None:
    if path is not None and not path.is_file():
        raise ExportError(f"{flag}: no such file {str(path)!r}")
    return path


# --- the PyTorch side ------------------------------------------------------------------------

def _import_torch() -> tuple[Any, Any]:
    try:
        import onnx
        import torch
    except ImportError as exc:
        raise ExportError(f"{exc.name} is not installed: {INSTALL_HINT}") from None
    return torch, onnx


def load_module(opts: Options, torch: Any) -> Any:
    """The user's nn.Module in eval mode, weights loaded from the checkpoint if any."""
    sys.path.insert(0, os.getcwd())
    try:
        mod = importlib.import_module(opts.module)
    except Exception as exc:  # noqa: BLE001 -- user code may raise anything
        raise ExportError(f"--module: cannot import {opts.module!r} ({_line(exc)})") from None
    cls = getattr(mod, opts.attr, None)
    if not (isinstance(cls, type) and issubclass(cls, torch.nn.Module)):
        raise ExportError(f"--module: {opts.module}:{opts.attr} is not a torch.nn.Module class")
    try:
        net = cls()
    except Exception as exc:  # noqa: BLE001 -- user code may raise anything
        raise ExportError(f"--module: {opts.attr}() failed ({_line(exc)})") from None
    if opts.checkpoint is not None:
        _load_checkpoint(net, opts.checkpoint, torch)
    return net.eval()


def _load_checkpoint(net: Any, path: Path, torch: Any) -> None:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
            state = state["state_dict"]
        net.load_state_dict(state)
    except Exception as exc:  # noqa: BLE001 -- torch.load / load_state_dict raise many types
        raise ExportError(f"--checkpoint: cannot load {str(path)!r} ({_line(exc)})") from None


def run_torch(net: Any, image: Any, opts: Options, torch: Any) -> dict[str, Any]:
    """forward(image) as a checked dict of tensors (contract names, dtypes and shapes)."""
    from vid2cad_fg.detect.contract import ALL_OUTPUTS, OUTPUTS

    with torch.no_grad():
        try:
            out = net(image)
        except Exception as exc:  # noqa: BLE001 -- user code may raise anything
            raise ExportError(f"forward() failed on a [{image.shape[0]}, 3, "
                              f"{opts.input_hw[0]}, {opts.input_hw[1]}] input ({_line(exc)})") \
                from None
    if not isinstance(out, dict):
        raise ExportError(f"forward() must return a dict of tensors, got {type(out).__name__}")
    extra = sorted(set(out) - set(ALL_OUTPUTS))
    missing = [k for k in OUTPUTS if k not in out]
    if extra or missing:
        what = f"unknown output {extra[0]!r}" if extra else f"no output {missing[0]!r}"
        raise ExportError(f"forward() returned {what} (the contract has {list(ALL_OUTPUTS)})")
    for name, t in out.items():
        if not isinstance(t, torch.Tensor):
            raise ExportError(f"forward() output {name!r} is a {type(t).__name__}, not a "
                              f"tensor")
    k = out["scores"].shape[1] if out["scores"].ndim == 2 else None
    return {name: _check_tensor(name, out[name], image.shape[0], k, torch)
            for name in ALL_OUTPUTS if name in out}


def _check_tensor(name: str, t: Any, n: int, k: int | None, torch: Any) -> Any:
    """``t`` cast to its contract dtype; ExportError on a bad shape or dtype kind."""
    from vid2cad_fg.detect.contract import ALL_OUTPUTS

    expected = ALL_OUTPUTS[name][1]
    dims_ok = t.ndim == len(expected) and t.shape[0] == n and t.shape[1] == k
    dims_ok = dims_ok and all(not isinstance(e, int) or s == e for s, e in zip(t.shape, expected))
    if not dims_ok:
        want = "[" + ", ".join(str(e) for e in expected) + "]"
        raise ExportError(f"forward() output {name!r} has shape {list(t.shape)}, expected "
                          f"{want} with N = {n}, K = {k}")
    if name == "classes" and (t.dtype.is_floating_point or t.dtype == torch.bool):
        raise ExportError(f"forward() output 'classes' has dtype {t.dtype}, expected an integer "
                          f"dtype (int64)")
    if name != "classes" and not t.dtype.is_floating_point:
        raise ExportError(f"forward() output {name!r} has dtype {t.dtype}, expected float32")
    return t.to(torch.int64 if name == "classes" else torch.float32)


def _wrapper(net: Any, names: list[str], torch: Any) -> Any:
    """A module returning the outputs as a tuple in contract order, with contract dtypes."""

    class ContractWrapper(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, image):
            out = self.net(image)
            return tuple(out[k].to(torch.int64 if k == "classes" else torch.float32)
                         for k in names)

    return ContractWrapper().eval()


# --- export and checks -----------------------------------------------------------------------

def export_proto(net: Any, names: list[str], opts: Options, torch: Any, onnx: Any) -> Any:
    """The exported ``onnx.ModelProto`` (dynamic batch dimension ``N``)."""
    wrapper = _wrapper(net, names, torch)
    image = _random_image(TRACE_BATCH, opts, torch)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if opts.exporter == "torchscript":
                return _export_torchscript(wrapper, image, names, opts, torch, onnx)
            return _export_dynamo(wrapper, image, names, opts, torch)
    except ExportError:
        raise
    except Exception as exc:  # noqa: BLE001 -- the exporters raise many types
        raise ExportError(f"torch.onnx.export ({opts.exporter}) failed: {_line(exc)}") from None


def _export_torchscript(wrapper: Any, image: Any, names: list[str], opts: Options,
                        torch: Any, onnx: Any) -> Any:
    import io

    buf = io.BytesIO()
    axes = {k: {0: "N"} for k in ["image", *names]}
    torch.onnx.export(wrapper, (image,), buf, dynamo=False, input_names=["image"],
                      output_names=names, dynamic_axes=axes, opset_version=opts.opset)
    return onnx.load_from_string(buf.getvalue())


def _export_dynamo(wrapper: Any, image: Any, names: list[str], opts: Options,
                   torch: Any) -> Any:
    try:
        import onnxscript  # noqa: F401
    except ImportError:
        raise ExportError("the dynamo exporter needs onnxscript: pip install onnxscript "
                          "(or use --exporter torchscript)") from None
    import logging

    logging.getLogger("torch.onnx").setLevel(logging.ERROR)   # "torchvision not installed"
    shapes = {"image": {0: torch.export.Dim("N", min=1, max=1024)}}
    program = torch.onnx.export(wrapper, (image,), dynamo=True, input_names=["image"],
                                output_names=names, dynamic_shapes=shapes, verbose=False,
                                opset_version=opts.opset, external_data=False)
    return program.model_proto


def metadata(opts: Options) -> dict[str, str]:
    """The ``vid2cad.*`` metadata_props of the exported model."""
    from vid2cad_fg.detect.contract import CONTRACT_VERSION, META

    meta = {META["contract_version"]: str(CONTRACT_VERSION),
            META["classes"]: json.dumps(opts.classes),
            META["input_size"]: json.dumps(list(opts.input_hw)),
            META["boxes"]: opts.boxes, META["nms"]: "true" if opts.nms else "false",
            META["mean"]: json.dumps(opts.mean), META["std"]: json.dumps(opts.std),
            META["resize"]: opts.resize, META["pad_value"]: json.dumps(opts.pad_value)}
    if opts.cad_codes is not None:
        meta[META["cad_codes"]] = _cad_codes(opts)
    if opts.solver_config:
        meta[META["solver_config"]] = json.dumps(opts.solver_config)
    return meta


def _cad_codes(opts: Options) -> str:
    from vid2cad_fg.detect.contract import cad_codes_from_json, cad_codes_to_json

    try:
        value = json.loads(opts.cad_codes.read_text(encoding="utf-8"))
        return cad_codes_to_json(cad_codes_from_json(value, opts.classes))
    except (OSError, ValueError) as exc:
        raise ExportError(f"--cad-codes: {opts.cad_codes}: {_line(exc)}") from None


def set_metadata(proto: Any, meta: dict[str, str]) -> None:
    keep = [p for p in proto.metadata_props if p.key not in meta]
    del proto.metadata_props[:]
    proto.metadata_props.extend(keep)
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value


def onnx_check(proto: Any, onnx: Any) -> None:
    try:
        onnx.checker.check_model(proto, full_check=True)
    except Exception as exc:  # noqa: BLE001 -- checker and shape inference raise several types
        raise ExportError(f"onnx.checker rejected the exported model: {_line(exc)}") from None


def parity(path: Path, net: Any, opts: Options, torch: Any) -> float:
    """Largest |torch - onnxruntime| over every output on a random batch; ExportError if off."""
    from vid2cad_fg.detect.contract import open_session

    image = _random_image(CHECK_BATCH, opts, torch)
    ref = run_torch(net, image, opts, torch)
    session = open_session(path)
    try:
        got = session.run(list(ref), {"image": image.numpy()})
    except Exception as exc:  # noqa: BLE001 -- onnxruntime raises its own types
        raise ExportError(f"parity check: onnxruntime failed on a batch of {CHECK_BATCH} "
                          f"(is the batch dimension dynamic?): {_line(exc)}") from None
    worst = 0.0
    for (name, want), have in zip(ref.items(), got):
        worst = max(worst, _compare(name, want.numpy(), have, opts))
    return worst


def _compare(name: str, want: np.ndarray, have: np.ndarray, opts: Options) -> float:
    if want.shape != have.shape:
        raise ExportError(f"parity check: output {name!r} has shape {list(have.shape)} in "
                          f"onnxruntime, {list(want.shape)} in torch")
    if name == "classes":
        if not np.array_equal(want, have):
            raise ExportError("parity check: output 'classes' differs between torch and "
                              "onnxruntime")
        return 0.0
    err = np.abs(want.astype(float) - have.astype(float))
    bad = err > opts.atol + opts.rtol * np.abs(want)
    if bad.any() or not np.isfinite(have).all():
        raise ExportError(f"parity check: output {name!r} differs by up to "
                          f"{float(np.nanmax(err)):.3g} (atol {opts.atol:g}, rtol {opts.rtol:g})")
    return float(err.max()) if err.size else 0.0


def _random_image(n: int, opts: Options, torch: Any) -> Any:
    g = torch.Generator().manual_seed(opts.seed + n)
    x = torch.rand((n, 3, *opts.input_hw), generator=g)
    mean = torch.tensor(opts.mean).view(1, 3, 1, 1)
    std = torch.tensor(opts.std).view(1, 3, 1, 1)
    return ((x - mean) / std).float()


# --- main ------------------------------------------------------------------------------------

def export(opts: Options) -> str:
    """Export, check, and rename onto ``opts.output``; returns a one-line summary."""
    torch, onnx = _import_torch()
    from vid2cad_fg.detect.contract import check_model

    net = load_module(opts, torch)
    names = list(run_torch(net, _random_image(TRACE_BATCH, opts, torch), opts, torch))
    proto = export_proto(net, names, opts, torch, onnx)
    set_metadata(proto, metadata(opts))
    onnx_check(proto, onnx)
    tmp = opts.output.parent / f".{opts.output.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        _save(proto, tmp, onnx)
        try:
            info = check_model(tmp, name=str(opts.output))
        except Vid2CadError as exc:
            raise ExportError(f"contract check: {exc}") from None
        worst = parity(tmp, net, opts, torch)
        os.replace(tmp, opts.output)
    finally:
        tmp.unlink(missing_ok=True)
    return (f"wrote {opts.output} ({len(info.classes)} classes, input "
            f"{opts.input_hw[0]}x{opts.input_hw[1]}, outputs {','.join(info.outputs)}, "
            f"opset {opts.opset}, max |torch - onnxruntime| {worst:.2g})")


def _save(proto: Any, path: Path, onnx: Any) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        onnx.save(proto, str(path))
    except (OSError, ValueError) as exc:
        raise ExportError(f"-o: cannot write {str(path.parent)!r} ({_line(exc)})") from None


def _line(exc: BaseException) -> str:
    lines = [s for s in str(exc).strip().splitlines() if s.strip()]
    return lines[0].strip() if lines else type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    try:
        opts = parse_options(argv)
        print(f"{PROG}: {export(opts)}")
    except (ExportError, Vid2CadError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
