"""run_batch: outputs, failures, resumption, --force."""

from __future__ import annotations

import json

import pytest

from vid2cad_fg.batch import BatchSettings, discover, run_batch
from vid2cad_fg.batch.records import RECORD_FILE
from vid2cad_fg.io import load_detections
from vid2cad_fg.pipeline import solve

from .videos import assert_same_alignments, make_videos


@pytest.fixture(scope="module")
def six(tmp_path_factory):
    """Six videos, v03 with a truncated detections.json."""
    return make_videos(tmp_path_factory.mktemp("six"), 6, seed=40, corrupt=3)


def _mtimes(out):
    return {p: p.stat().st_mtime_ns for p in out.rglob("*.json") if p.name != "failures.json"}


def test_six_videos_one_corrupt(six, tmp_path):
    out = tmp_path / "out"
    report = run_batch(discover(six), BatchSettings(out_dir=out), workers=2)
    assert report.exit_status == 1
    assert sorted(report.solved) == ["v00", "v01", "v02", "v04", "v05"]
    assert sorted(p.parent.name for p in out.glob("*/alignments.json")) == sorted(report.solved)
    failures = json.loads((out / "failures.json").read_text())
    assert [f["name"] for f in failures] == ["v03"]
    assert failures[0]["input"] == str((six / "v03" / "detections.json").resolve())
    assert "detections.json: $: expected a JSON document" in failures[0]["error"]
    assert not (out / "v03").exists() or not any((out / "v03").iterdir())
    for name in report.solved:                    # what `solve` gives, to 1e-9
        doc = json.loads((out / name / "alignments.json").read_text())
        assert_same_alignments(doc, solve(load_detections(six / name / "detections.json"))
                               .to_json())

    again = run_batch(discover(six), BatchSettings(out_dir=out), workers=2)
    assert again.solved == [] and sorted(again.skipped) == sorted(report.solved)
    assert [f["name"] for f in again.failures] == ["v03"] and again.exit_status == 1


def test_second_run_does_nothing_and_force_redoes_all(six, tmp_path):
    out = tmp_path / "out"
    plan = discover(six)
    run_batch(plan, BatchSettings(out_dir=out))
    before = _mtimes(out)
    docs = {p: json.loads(p.read_text()) for p in out.glob("*/alignments.json")}
    again = run_batch(plan, BatchSettings(out_dir=out))
    assert again.solved == [] and len(again.skipped) == 5
    assert [o.name for o in again.outcomes] == ["v03"]     # only the failed one is retried
    assert _mtimes(out) == before                          # not one output rewritten
    forced = run_batch(plan, BatchSettings(out_dir=out), force=True)
    assert len(forced.solved) == 5 and forced.skipped == []
    assert _mtimes(out) != before
    for path, doc in docs.items():
        assert_same_alignments(json.loads(path.read_text()), doc)


def test_changed_inputs_and_config_are_redone(tmp_path):
    src = make_videos(tmp_path / "in", 3, seed=60)
    out = tmp_path / "out"
    run_batch(discover(src), BatchSettings(out_dir=out))
    cad = min((src / "v01" / "cads").glob("*.obj"))
    cad.write_text(cad.read_text() + "\n# touched\n")            # a CAD file of v01 only
    report = run_batch(discover(src), BatchSettings(out_dir=out))
    assert report.solved == ["v01"] and report.skipped == ["v00", "v02"]
    report = run_batch(discover(src), BatchSettings(out_dir=out,
                                                    overrides=("solver.max_iterations=40",)))
    assert report.solved == ["v00", "v01", "v02"]
    doc = json.loads((out / "v00" / "alignments.json").read_text())
    assert doc["config"]["solver"]["max_iterations"] == 40


def test_another_model_does_not_redo_detections_only_videos(tmp_path):
    src = make_videos(tmp_path / "in", 2, seed=65)
    out = tmp_path / "out"
    for name in ("a.onnx", "b.onnx"):
        (tmp_path / name).write_bytes(name.encode())
    first = run_batch(discover(src), BatchSettings(out_dir=out, model=tmp_path / "a.onnx"))
    assert first.solved == ["v00", "v01"]
    for model in (tmp_path / "b.onnx", None):          # they never use a detector
        again = run_batch(discover(src), BatchSettings(out_dir=out, model=model))
        assert again.solved == [] and again.skipped == ["v00", "v01"]
    report = run_batch(discover(src), BatchSettings(out_dir=out, overrides=(
        "detect.model=" + str(tmp_path / "b.onnx"),)))
    assert report.solved == [] and report.skipped == ["v00", "v01"]


def test_a_video_that_breaks_loses_its_old_outputs(tmp_path):
    src = make_videos(tmp_path / "in", 2, seed=70)
    out = tmp_path / "out"
    run_batch(discover(src), BatchSettings(out_dir=out))
    (src / "v01" / "detections.json").write_text("[]")
    report = run_batch(discover(src), BatchSettings(out_dir=out))
    assert report.skipped == ["v00"] and [f["name"] for f in report.failures] == ["v01"]
    assert not (out / "v01" / "alignments.json").exists()
    assert not (out / "v01" / RECORD_FILE).exists()
    (src / "v01" / "detections.json").unlink()
    make_videos(tmp_path / "fix", 2, seed=70)
    (src / "v01" / "detections.json").write_text(
        (tmp_path / "fix" / "v01" / "detections.json").read_text())
    report = run_batch(discover(src), BatchSettings(out_dir=out))
    assert report.solved == ["v01"] and report.exit_status == 0
    assert json.loads((out / "failures.json").read_text()) == []
