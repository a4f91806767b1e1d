"""``vid2cad-fg synth``: options, one-line errors, the files it writes.

Run as a user would: ``python -m vid2cad_fg synth`` in a subprocess in a temporary folder.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vid2cad_fg.kit.synth import cli


def synth(argv: list[str], cwd: Path, _capsys=None) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``vid2cad-fg synth ARGV`` run in ``cwd``.

    ``rel:NAME`` arguments are paths relative to ``cwd``.
    """
    argv = [a.removeprefix("rel:") for a in argv]
    out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "synth", *argv], cwd=cwd,
                         capture_output=True, text=True, check=False)
    return out.returncode, out.stdout, out.stderr


def test_writes_documents_and_cads(tmp_path, capsys):
    status, out, err = synth(["--out", "rel:v", "--seed", "3", "--frames", "8",
                              "--objects", "4", "--profile", "high"], tmp_path, capsys)
    assert status == 0, err
    assert len(out.strip().splitlines()) == 1 and "detections.json" in out
    det = json.loads((tmp_path / "v/detections.json").read_text())
    scene = json.loads((tmp_path / "v/scene.json").read_text())
    assert len(det["frames"]) == 8 and len(scene["objects"]) == 4
    assert all((tmp_path / "v" / m["path"]).is_file() for m in det["cad_models"])


def test_is_deterministic(tmp_path, capsys):
    for name in ("x", "y"):
        assert synth(["--out", f"rel:{name}", "--seed", "7", "--frames", "6"], tmp_path,
                     capsys)[0] == 0
    assert (tmp_path / "x/detections.json").read_text() == \
        (tmp_path / "y/detections.json").read_text()


def test_options_reach_the_generator(tmp_path, capsys):
    status, _, err = synth(["--out", "rel:m", "--frames", "5", "--objects", "2",
                            "--intrinsics", "vga", "--boxes", "modal", "--profile", "clean"],
                           tmp_path, capsys)
    assert status == 0, err
    det = json.loads((tmp_path / "m/detections.json").read_text())
    assert det["boxes"] == "modal" and det["frames"][0]["width"] == 640


@pytest.mark.parametrize("argv, message", [
    (["--seed", "-1"], "--seed must be in 0-4294967295"),
    (["--seed", "abc"], "--seed must be an integer"),
    (["--objects", "0"], "--objects must be in 1-50"),
    (["--objects", "51"], "--objects must be in 1-50"),
    (["--frames", "0"], "--frames must be in 1-2000"),
    (["--frames", "2.5"], "--frames must be an integer"),
    (["--profile", "loud"], "--profile must be one of clean, low, medium, high"),
    (["--intrinsics", "kinect"], "--intrinsics must be one of scannet, vga"),
    (["--boxes", "tight"], "--boxes must be one of amodal, modal"),
    (["--cad-index", "missing.json"], "--cad-index missing.json: no such file"),
    (["--layout", "missing.json"], "--layout missing.json: no such file"),
])
def test_bad_options_fail_in_one_line(tmp_path, capsys, argv, message):
    status, _out, err = synth(["--out", "rel:bad", *argv], tmp_path, capsys)
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err and not (tmp_path / "bad" / "detections.json").exists()


def test_out_must_be_a_folder(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    status, _, err = synth(["--out", "rel:file"], tmp_path, capsys)
    assert status == 2 and "is not a folder" in err


def test_bad_layout_file_is_one_line(tmp_path, capsys):
    (tmp_path / "layout.json").write_text("[1, 2")
    status, _, err = synth(["--out", "rel:l", "--layout", "rel:layout.json"], tmp_path, capsys)
    assert status == 2 and "layout.json" in err and len(err.strip().splitlines()) == 1


def test_preset_names_match_the_camera_module():
    from vid2cad_fg.core.types import BOX_KINDS
    from vid2cad_fg.kit.synth.camera import INTRINSICS

    assert tuple(INTRINSICS) == cli.INTRINSICS and tuple(BOX_KINDS) == cli.BOX_KINDS
