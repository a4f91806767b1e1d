"""Options checked before any work, -q, and messages said once: the CLI as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.batch.videos import make_video
from tests.io.test_camera_frame import predictions_doc
from tests.test_cli_viz import alignments, scannet_folder

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def one_error(out: subprocess.CompletedProcess, *words: str) -> None:
    """Exit 2 and a single ``vid2cad-fg: error:`` line holding ``words``."""
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert lines[0].startswith("vid2cad-fg: error: ")
    for word in words:
        assert word in lines[0], lines[0]


@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    """A folder of one small simulated video, and a sub-folder that holds none."""
    root = tmp_path_factory.mktemp("videos")
    make_video(root / "v00", seed=31, objects=2, frames=8)
    (root / "notes").mkdir()
    return root


def test_batch_takes_a_packaged_config_and_says_skipped_once(video, tmp_path):
    out = run("batch", str(video), "-o", "out", "--workers", "1", "--config", "paper",
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr.count("sub-folders without a video: notes") == 1, out.stderr
    assert out.stderr.count("notes") == 1
    doc = json.loads((tmp_path / "out" / "v00" / "alignments.json").read_text())
    assert doc["config"]["weights"]["t"] == 20.0            # configs/paper.yaml's a_t
    assert doc["config"]["manhattan"]["enabled"] is False
    quiet = run("batch", str(video), "-o", "out", "--workers", "1", "-q", cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
    bad = run("batch", str(video), "-o", "out2", "--config", "nosuch", cwd=tmp_path)
    one_error(bad, "nosuch", "packaged config")
    assert not (tmp_path / "out2").exists()
    help_text = run("batch", "--help", cwd=tmp_path).stdout
    assert "packaged" in " ".join(help_text.split())


@pytest.mark.parametrize("fps", ["0", "-1", "nan", "241"])
def test_overlay_fps_is_checked_before_any_frame(tmp_path, fps):
    scene = scannet_folder(tmp_path / "scene")
    al = alignments(tmp_path / "al.json")
    out = run("overlay", str(scene), str(al), "-o", "ov", "--video", "--fps", fps,
              cwd=tmp_path)
    one_error(out, "--fps must be above 0 and at most 240")
    assert not (tmp_path / "ov").exists()


def test_overlay_help_names_the_files_it_writes(tmp_path):
    text = " ".join(run("overlay", "--help", cwd=tmp_path).stdout.split())
    assert "NNNNNN.png, the frame index zero-padded to 6 digits" in text
    assert "<frame index>.png" not in text


def test_variant_with_real_layouts_is_a_usage_error(tmp_path):
    (tmp_path / "layout.json").write_text("{}")
    out = run("synth", "--out", "s", "--layout", "layout.json", "--variant", "stacked",
              cwd=tmp_path)
    one_error(out, "--variant", "--layout")
    assert not (tmp_path / "s").exists()
    out = run("bench", "--layouts", "layout.json", "--variant", "unaligned", "--no-plots",
              "--out", "b", cwd=tmp_path)
    one_error(out, "--variant", "--layouts")
    assert not (tmp_path / "b").exists()


def test_unwritable_output_fails_before_the_work(tmp_path):
    det = ROOT / "examples" / "synth_room" / "detections.json"
    (tmp_path / "afile").write_text("x")
    for out_path, why in (("/proc/nope/a.json", "cannot write in /proc"),
                          ("afile/a.json", "cannot write in afile")):
        out = run("solve", str(det), "-o", out_path, cwd=tmp_path)
        one_error(out, f"-o {out_path}: {why}")
        assert out.stdout == ""                              # no summary: nothing was solved
    out = run("run", str(ROOT / "examples" / "rendered_room"), "-o", "afile", cwd=tmp_path)
    one_error(out, "-o afile: exists and is not a folder")
    out = run("run", str(ROOT / "examples" / "rendered_room"), "-o", "/proc/nope/out",
              cwd=tmp_path)
    one_error(out, "cannot write in /proc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]   # no probe file left


def test_quiet_prints_nothing(tmp_path):
    (tmp_path / "p.json").write_text(json.dumps(predictions_doc()))
    for args in (["import", "camera-frame", "p.json", "-o", "d1.json", "-q"],
                 ["import", "-q", "camera-frame", "p.json", "-o", "d2.json"],
                 ["synth", "--out", "s", "--frames", "4", "--objects", "2", "-q"]):
        out = run(*args, cwd=tmp_path)
        assert out.returncode == 0 and out.stdout == "" and out.stderr == "", (args, out)
    assert (tmp_path / "d1.json").is_file() and (tmp_path / "d2.json").is_file()
    assert (tmp_path / "s" / "detections.json").is_file()
    loud = run("import", "camera-frame", "p.json", "-o", "d3.json", cwd=tmp_path)
    assert "wrote 16 detections" in loud.stdout


def test_quiet_overlay_prints_nothing(tmp_path):
    scene = scannet_folder(tmp_path / "scene")
    al = alignments(tmp_path / "al.json")
    out = run("overlay", str(scene), str(al), "-o", "ov", "-q", cwd=tmp_path)
    assert out.returncode == 0 and out.stdout == "" and out.stderr == "", out
    assert len(list((tmp_path / "ov").glob("*.png"))) == 3
