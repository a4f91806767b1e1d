"""``vid2cad-fg view --save``: a rerun recording of frames, cameras, boxes and objects."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tests.test_cli_viz import alignments, scannet_folder
from tests.viz.scenes import H, W, camera
from vid2cad_fg.core.errors import InputError

HAVE_RERUN = importlib.util.find_spec("rerun") is not None


def run(*args: str, cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True, env=env)


def detections(path: Path, n: int) -> Path:
    frames = [{"index": k, "width": 320, "height": 240, "image": f"scene/color/{k}.png",
               "K": [[250, 0, 160], [0, 250, 120], [0, 0, 1]],
               "camera_to_world": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
               "detections": [{"class": "chair", "score": 0.8, "box": [120, 80, 200, 160]}]}
              for k in range(n)]
    path.write_text(json.dumps({"format": "vid2cad-detections", "version": 1,
                                "frames": frames}))
    return path


@pytest.mark.skipif(not HAVE_RERUN, reason="rerun-sdk not installed (the viewer extra)")
def test_view_saves_a_recording(tmp_path: Path) -> None:
    scene = scannet_folder(tmp_path / "scene", n=3)
    alignments(tmp_path / "al.json")
    detections(tmp_path / "detections.json", 3)
    out = run("view", str(scene), "al.json", "--save", "rec/v.rrd", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "wrote 3 frames and 1 objects to rec/v.rrd" in out.stdout
    dump = subprocess.run([sys.executable, "-m", "rerun", "rrd", "print", "rec/v.rrd"],
                          check=True, cwd=tmp_path, capture_output=True, text=True).stdout
    rows: Counter = Counter()              # an entity's rows may come in several chunks
    for m in re.finditer(r"with (\d+) rows? \([^)]*\) - (/\S+) - data columns: \[(\S+)", dump):
        rows[m.group(2), m.group(3).split(":")[0]] += int(m.group(1))
    assert rows["/world/camera", "Transform3D"] == 3
    assert rows["/world/camera/image/detections", "Boxes2D"] == 3
    assert rows["/world/camera/image", "EncodedImage"] == 3
    assert rows["/world/objects/0_chair", "Mesh3D"] == 1


def test_view_without_rerun_is_one_line(tmp_path: Path) -> None:
    fake = tmp_path / "fake"
    (fake / "rerun").mkdir(parents=True)
    (fake / "rerun" / "__init__.py").write_text("raise ImportError('no rerun')\n")
    scene = scannet_folder(tmp_path / "scene", n=1)
    alignments(tmp_path / "al.json")
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fake), root])}
    out = run("view", str(scene), "al.json", "--save", "v.rrd", cwd=tmp_path, env=env)
    assert out.returncode == 2
    assert out.stderr.strip() == ('vid2cad-fg: error: view needs rerun: pip install -e '
                                  '".[viewer]" (rerun-sdk)')
    assert not (tmp_path / "v.rrd").exists()


def _frames(n: int, then_fail: bool = False):
    """``n`` grey frames, then (``then_fail``) the error an unreadable frame raises."""
    from vid2cad_fg.viz.overlay import OverlayFrame

    for k in range(n):
        yield OverlayFrame(k, np.full((H, W, 3), 90, np.uint8), camera())
    if then_fail:
        raise InputError("color/9.png", "$", "a readable image", "truncated file")


@pytest.mark.skipif(not HAVE_RERUN, reason="rerun-sdk not installed (the viewer extra)")
def test_a_recording_appears_whole_on_close_and_never_partially(tmp_path: Path) -> None:
    from vid2cad_fg.viz.rerun_view import close, log_frames, recording, saved_recording

    save = tmp_path / "rec" / "v.rrd"
    rec = recording(save)
    assert log_frames(rec, _frames(2)) == 2
    assert not save.exists()                              # streaming into a temporary file
    close(rec)
    assert save.is_file() and [p.name for p in save.parent.iterdir()] == ["v.rrd"]
    with pytest.raises(InputError, match="truncated"), \
            saved_recording(tmp_path / "bad" / "v.rrd") as bad:
        log_frames(bad, _frames(2, then_fail=True))
    assert list((tmp_path / "bad").iterdir()) == []     # no partial .rrd, no temporary file


@pytest.mark.skipif(not HAVE_RERUN, reason="rerun-sdk not installed (the viewer extra)")
def test_view_with_an_unreadable_frame_leaves_no_recording(tmp_path: Path) -> None:
    scene = scannet_folder(tmp_path / "scene", n=3)
    (scene / "color" / "2.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    alignments(tmp_path / "al.json")
    (tmp_path / "rec").mkdir()
    out = run("view", str(scene), "al.json", "--save", "rec/v.rrd", cwd=tmp_path)
    assert out.returncode == 2 and "2.png" in out.stderr, out.stderr
    assert list((tmp_path / "rec").iterdir()) == []
