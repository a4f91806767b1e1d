"""One video as a batch worker processes it."""

from __future__ import annotations

import pytest

from vid2cad_fg.batch.jobs import Job
from vid2cad_fg.batch.work import BatchSettings, error_line, process_job
from vid2cad_fg.core.config import load_config
from vid2cad_fg.core.errors import InputError
from vid2cad_fg.io import load_detections
from vid2cad_fg.pipeline import solve

from .videos import assert_same_alignments, make_video


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    folder = make_video(tmp_path_factory.mktemp("work") / "v", seed=3, objects=3, frames=10)
    return Job("v", "detections", folder / "detections.json")


def test_same_alignments_as_solve(video, tmp_path):
    outcome = process_job(video, BatchSettings(out_dir=tmp_path))
    assert outcome.error is None and list(outcome.docs) == ["alignments.json"]
    expected = solve(load_detections(video.path), load_config()).to_json()
    assert_same_alignments(outcome.docs["alignments.json"], expected)
    assert outcome.seconds > 0 and outcome.peak_rss_mb > 10


def test_in_process_objects_match_the_object_pool(video, tmp_path):
    """Batch workers solve objects in-process; ``solve`` above parallel_min_frames uses a
    pool: the objects, and the written config, are the same."""
    overrides = ("solver.parallel_min_frames=1", "solver.workers=2")
    outcome = process_job(video, BatchSettings(out_dir=tmp_path, overrides=overrides,
                                               inprocess_objects=True))
    pooled = solve(load_detections(video.path), load_config(None, list(overrides))).to_json()
    assert pooled["config"]["solver"]["workers"] == 2
    assert_same_alignments(outcome.docs["alignments.json"], pooled)


def test_a_bad_video_is_one_error_line(tmp_path):
    bad = tmp_path / "detections.json"
    bad.write_text('{"format": "vid2cad-detections", "version": 2}')
    outcome = process_job(Job("bad", "detections", bad), BatchSettings(out_dir=tmp_path))
    assert outcome.docs == {}
    assert outcome.error == f"{bad}: version: expected version 1, got 2"


def test_error_line():
    assert error_line(InputError("f.json", "frames", "a list")) == \
        "f.json: frames: expected a list"
    assert error_line(ZeroDivisionError("division by zero\nmore")) == \
        "ZeroDivisionError: division by zero"
    assert error_line(RuntimeError()) == "RuntimeError"
