"""Input / configuration hashes and the record beside each output."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vid2cad_fg.batch.jobs import Job
from vid2cad_fg.batch.records import (
    RECORD_FILE,
    clear_outputs,
    config_digest,
    input_digest,
    input_files,
    is_up_to_date,
    remove_stale_tmp,
    write_outputs,
)
from vid2cad_fg.core.config import default_config
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.io.video_reader import open_video, video_options


def _video(tmp_path):
    folder = tmp_path / "v"
    (folder / "cads").mkdir(parents=True)
    (folder / "cads" / "m.obj").write_text("v 0 0 0\n")
    doc = {"format": "vid2cad-detections", "version": 1, "frames": [],
           "cad_models": [{"id": "m", "class": "chair", "path": "cads/m.obj"}]}
    (folder / "detections.json").write_text(json.dumps(doc))
    return Job("v", "detections", folder / "detections.json")


def _digest(job):
    return input_digest(input_files(job, default_config(), None))


def test_input_hash_follows_detections_and_cad_bytes(tmp_path):
    job = _video(tmp_path)
    first = _digest(job)
    (job.path.parent / "notes.txt").write_text("unrelated")
    assert _digest(job) == first
    (job.path.parent / "cads" / "m.obj").write_text("v 0 0 1\n")
    second = _digest(job)
    assert second != first
    job.path.write_text(job.path.read_text() + " ")
    assert _digest(job) not in (first, second)


def test_config_hash_follows_every_key():
    cfg = default_config()
    other = default_config()
    other["solver"]["max_iterations"] += 1
    assert config_digest(cfg) == config_digest(default_config())
    assert config_digest(cfg) != config_digest(other)


def test_config_hash_leaves_the_model_to_scene_folders_input_hash():
    cfg = default_config()
    other = default_config()
    other["detect"]["model"] = "/elsewhere/m.onnx"
    assert config_digest(cfg) == config_digest(other)
    assert cfg["detect"]["model"] != other["detect"]["model"]      # the input is untouched


def test_record_matches_only_unchanged_outputs(tmp_path):
    out = tmp_path / "out" / "v"
    write_outputs(out, {"alignments.json": {"objects": []}}, {"input_sha256": "i",
                                                             "config_sha256": "c"})
    assert is_up_to_date(out, "i", "c")
    assert not is_up_to_date(out, "j", "c") and not is_up_to_date(out, "i", "d")
    (out / "alignments.json").write_text('{"objects": [1]}')
    assert not is_up_to_date(out, "i", "c")
    clear_outputs(out, ["alignments.json"])
    assert not (out / RECORD_FILE).exists() and not (out / "alignments.json").exists()
    assert not is_up_to_date(out, "i", "c")


def test_stale_tmp_files_of_dead_processes_go(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = tmp_path / f".alignments.json.{dead.stdout.strip()}.0123456789ab.tmp"
    mine = tmp_path / f".alignments.json.{os.getpid()}.0123456789ab.tmp"
    for path in (stale, mine, tmp_path / "alignments.json"):
        path.write_text("{")
    assert remove_stale_tmp(tmp_path) == [stale]
    assert mine.exists() and (tmp_path / "alignments.json").exists()


def test_a_scene_folder_hashes_its_selected_frames_poses_cads_and_model(tmp_path):
    example = Path(__file__).resolve().parents[2] / "examples" / "rendered_room"
    cfg = default_config()
    cfg["input"]["frames"] = 5
    model = tmp_path / "m.onnx"
    model.write_bytes(b"onnx")
    roles = [role for role, _ in input_files(Job("r", "scene", example), cfg, model)]
    assert sum(r.startswith("image:color/") for r in roles) == 5
    assert sum(r.startswith("pose:") for r in roles) == len(list((example / "pose").glob("*")))
    assert "cad_models.json" in roles and roles[-1] == "model"
    n_cads = len(json.loads((example / "cad_models.json").read_text()))
    assert sum(r.startswith("cad:") for r in roles) == n_cads
    first = input_digest(input_files(Job("r", "scene", example), cfg, model))
    model.write_bytes(b"onnx2")
    assert input_digest(input_files(Job("r", "scene", example), cfg, model)) != first


def test_a_scene_folder_is_opened_for_hashing_as_detection_opens_it(tmp_path, caplog):
    from tests.test_cli_viz import scannet_folder

    scene = scannet_folder(tmp_path / "s", n=4)
    np.savetxt(scene / "pose" / "1.txt", np.full((4, 4), -np.inf))    # lost tracking
    cfg, job = default_config(), Job("s", "scene", scene)
    with caplog.at_level(logging.WARNING):
        detected = open_video(scene, **video_options(cfg["input"]))   # as detection does
        assert len(caplog.records) == 1 and "non-finite pose" in caplog.text
        caplog.clear()
        images = [r for r, _ in input_files(job, cfg, None) if r.startswith("image:")]
    assert images == [f"image:color/{Path(f.image_path).name}" for f in detected]
    assert images == ["image:color/0.png", "image:color/2.png", "image:color/3.png"]
    assert caplog.records == []                    # the worker that detects warns, once
    cfg["input"]["strict_poses"] = True
    with pytest.raises(InputError, match="1.txt"):
        open_video(scene, **video_options(cfg["input"]))
    with pytest.raises(InputError, match="1.txt"):  # hashing fails as detection would
        input_files(job, cfg, None)
