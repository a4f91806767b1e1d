"""tools/export_onnx.py as a user runs it: a real export, contract breaches, bad options."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "export_onnx.py"
CLASSES = "chair,table,sofa"
needs_torch = pytest.mark.skipif(
    importlib.util.find_spec("torch") is None or importlib.util.find_spec("onnx") is None,
    reason="needs torch and onnx (pip install 'vid2cad-fg[export]')")


def _run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get(
        "PYTHONPATH", "")]))
    return subprocess.run([sys.executable, str(TOOL), *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, check=False)


def _export(tmp_path: Path, cls: str, *extra: str, out: str = "model.onnx"):
    return _run(tmp_path, "--module", f"tests.tools.tiny_net:{cls}", "--classes", CLASSES,
                "--input-size", "64x96", "-o", str(tmp_path / out), *extra)


def _assert_error(proc: subprocess.CompletedProcess, match: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("export_onnx: error: ") and match in lines[0], lines[0]


@needs_torch
def test_export_check_and_run(tmp_path):
    proc = _export(tmp_path, "TinyNet", "--boxes", "modal", "--mean", "0.5,0.5,0.5",
                   "--std", "0.25,0.25,0.25")
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and proc.stderr.strip() == ""
    path = tmp_path / "model.onnx"
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == ["model.onnx"]

    import onnx

    from vid2cad_fg.detect.contract import check_model
    from vid2cad_fg.detect.runner import Detector

    onnx.checker.check_model(onnx.load(str(path)), full_check=True)
    info = check_model(path)
    assert info.classes == ("chair", "table", "sofa") and info.input_hw == (64, 96)
    assert info.box_kind == "modal" and info.mean == (0.5, 0.5, 0.5) and info.code_dim == 8
    assert info.batch is None and not info.nms
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
              for h, w in [(480, 640), (100, 300), (64, 96)]]
    det = Detector(path, score_threshold=0.0, batch_size=2)
    results = det.detect(images)
    assert len(results) == 3 and all(len(r) >= 1 for r in results)
    for (h, w), dets in zip([(480, 640), (100, 300), (64, 96)], results):
        for d in dets:
            x0, y0, x1, y1 = d["box"]
            assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h   # modal: clipped to the image
            assert d["class"] in info.classes and len(d["shape_code"]) == 8


@needs_torch
def test_export_with_nms_flag_and_cad_codes(tmp_path):
    table = tmp_path / "codes.json"
    table.write_text('{"ids": ["m1", "m2"], "classes": ["chair", "sofa"], '
                     '"codes": [[0, 1, 2, 3, 4, 5, 6, 7], [1, 1, 1, 1, 1, 1, 1, 1]]}')
    proc = _export(tmp_path, "TinyNet", "--nms", "--cad-codes", str(table), "--opset", "18",
                   "--solver-config", '{"weights": {"sb": 2.5}}')
    assert proc.returncode == 0, proc.stderr
    from vid2cad_fg.detect.contract import check_model

    info = check_model(tmp_path / "model.onnx")
    assert info.nms and info.cad_codes.ids == ("m1", "m2")
    assert info.solver_config == {"weights": {"sb": 2.5}}
    bad = tmp_path / "bad_codes.json"
    bad.write_text('{"ids": ["m1"], "classes": ["bed"], "codes": [[0]]}')
    _assert_error(_export(tmp_path, "TinyNet", "--cad-codes", str(bad), out="x.onnx"),
                  "--cad-codes")
    assert not (tmp_path / "x.onnx").exists()


@needs_torch
def test_dynamo_exporter(tmp_path):
    if importlib.util.find_spec("onnxscript") is None:
        proc = _export(tmp_path, "TinyNet", "--exporter", "dynamo")
        _assert_error(proc, "the dynamo exporter needs onnxscript")
        return
    proc = _export(tmp_path, "TinyNet", "--exporter", "dynamo")
    assert proc.returncode == 0, proc.stderr
    from vid2cad_fg.detect.contract import check_model

    assert check_model(tmp_path / "model.onnx").batch is None


@needs_torch
@pytest.mark.parametrize("cls, match", [
    ("ThreeDofRotations", ("forward() output 'rotations' has shape [2, 5, 3], expected "
                           "[N, K, 4]")),
    ("FloatClasses", "forward() output 'classes' has dtype torch.float32"),
    ("TupleOutput", "forward() must return a dict of tensors, got tuple"),
    ("NeedsArgs", "--module: NeedsArgs() failed"),
    ("Missing", "is not a torch.nn.Module class"),
    ("NoisyScores", "parity check: output 'scores' differs by up to"),
    ("FixedBatch", "contract check: "),
])
def test_contract_breaking_module_writes_nothing(tmp_path, cls, match):
    proc = _export(tmp_path, cls)
    _assert_error(proc, match)
    assert list(tmp_path.iterdir()) == []


@needs_torch
def test_checkpoint(tmp_path):
    import torch

    from .tiny_net import TinyNet

    net = TinyNet()
    torch.save(net.state_dict(), tmp_path / "w.pt")
    assert _export(tmp_path, "TinyNet", "--checkpoint", str(tmp_path / "w.pt")).returncode == 0
    torch.save({"junk": torch.zeros(1)}, tmp_path / "bad.pt")
    _assert_error(_export(tmp_path, "TinyNet", "--checkpoint", str(tmp_path / "bad.pt"),
                          out="y.onnx"), "--checkpoint: cannot load")
    assert not (tmp_path / "y.onnx").exists()


@pytest.mark.parametrize("args, match", [
    (["--input-size", "0x0"], "--input-size: expected HxW with each side in 32..4096"),
    (["--input-size", "64"], "--input-size"),
    (["--input-size", "8192x64"], "--input-size"),
    (["--classes", ""], "--classes: expected comma-separated non-empty names"),
    (["--classes", "a,,b"], "--classes"),
    (["--classes", "a,b,a"], "--classes: names must be unique, repeated: a"),
    (["--opset", "3"], "--opset: 3 is outside 13..20"),
    (["--opset", "17", "--exporter", "dynamo"], "--opset: 17 is outside 18..23"),
    (["--module", "no_colon"], "--module: expected PKG.MOD:CLASS"),
    (["--mean", "1,2"], "--mean: expected three numbers"),
    (["--std", "1,0,1"], "--std: expected three positive numbers"),
    (["--boxes", "visible"], "argument --boxes: invalid choice"),
    (["--checkpoint", "missing.pt"], "--checkpoint: no such file"),
    (["--pad-value", "300"], "--pad-value"),
    (["--solver-config", "[1]"], "--solver-config: expected a JSON object"),
    (["--solver-config", "{bad"], "--solver-config: not JSON"),
    (["--solver-config", '{"weights": {"zz": 1}}'], "--solver-config: unknown config key"),
])
def test_bad_options(tmp_path, args, match):
    base = {"--module": "tests.tools.tiny_net:TinyNet", "--classes": CLASSES,
            "--input-size": "64x96", "-o": str(tmp_path / "m.onnx")}
    argv = [x for k, v in base.items() if k not in args for x in (k, v)] + args
    _assert_error(_run(tmp_path, *argv), match)
    assert not (tmp_path / "m.onnx").exists()


def test_missing_required_and_help(tmp_path):
    _assert_error(_run(tmp_path, "--classes", "a"), "the following arguments are required")
    proc = _run(tmp_path, "--help")
    assert proc.returncode == 0 and "--input-size" in proc.stdout
