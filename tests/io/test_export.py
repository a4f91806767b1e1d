"""alignments -> Scan2CAD submission CSV and ROCA files, read back as their scripts read them."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vid2cad_fg.core.geometry import matrix_to_quat, rot_y
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.eval.official import SubmissionRow, _State, appearances_of, evaluate_rows
from vid2cad_fg.eval.protocols import evaluate_protocol
from vid2cad_fg.eval.scan2cad import EvalResult
from vid2cad_fg.io.export import (
    ROCA_CSV_HEADER,
    scan2cad_csv_text,
    write_roca_csv,
    write_roca_json,
)
from vid2cad_fg.io.scene import scene_to_json

CHAIR = "03001627"


def obj(cad, t=(0, 0, 0), yaw=0.0, score=None, center=None, cls="chair") -> ObjectPose:
    return ObjectPose(cls, np.array(t, float), matrix_to_quat(rot_y(math.radians(yaw))),
                      np.array([1.0, 1.2, 0.9]), cad_id=cad, score=score,
                      extra={} if center is None else {"center": list(center)})


def gt_scene() -> Scene:
    return Scene([obj(f"{CHAIR}/a", (1, 0, 0), 30, center=(0, 0.28, 0.01)),
                  obj(f"{CHAIR}/a", (3, 0, 0), 80, center=(0, 0.28, 0.01)),
                  obj(f"{CHAIR}/b", (5, 1, 0), 10, center=(0.02, 0.3, 0))], scene="s")


def read_rows(text: str) -> list[SubmissionRow]:
    """What EvaluateBenchmark.py does with a CSV (EB:95, EB:106-125)."""
    rows = []
    for cells in csv.reader(text.splitlines()):
        v = np.asarray(cells[2:12], dtype=np.float64)
        rows.append(SubmissionRow(cells[0], cells[1], v[0:3], v[3:7], v[7:10], len(rows)))
    return rows


def test_submission_csv_read_back_scores_as_the_protocol():
    gt = gt_scene()
    pred = Scene([obj(f"{CHAIR}/b", (5.05, 1, 0), 12, score=0.4),
                  obj(f"{CHAIR}/a", (1, 0.1, 0), 25, score=0.9),
                  obj(f"{CHAIR}/a", (3, 0, 0), 200, score=0.8),
                  obj(None, score=1.0)], scene="s")
    centres = {(CHAIR, "a"): np.array([0, 0.28, 0.01]), (CHAIR, "b"): np.array([0.02, 0.3, 0])}
    text, rep = scan2cad_csv_text(pred, centres)
    assert rep.written == 3 and rep.left_out == ["objects[3]: no cad_id"] and rep.no_centre == 0
    lines = text.splitlines()
    assert [ln.split(",")[1] for ln in lines] == ["a", "a", "b"]          # descending score
    assert all(len(ln.split(",")) == 12 for ln in lines)
    state = _State(result=EvalResult(protocol="scan2cad"))
    state.cad_info = {(CHAIR, "a"): ("none",), (CHAIR, "b"): ("none",)}
    evaluate_rows(gt, read_rows(text), state, "s", appearances_of(gt))
    direct = evaluate_protocol([("s", gt, pred)], "scan2cad")
    assert state.result.n_correct == direct.n_correct == {"chair": 2}
    assert [o.t_err for o in state.result.objects] == [o.t_err for o in direct.objects]


def test_submission_translation_is_where_minus_center_lands():
    o = obj(f"{CHAIR}/a", (1, 2, 3), 90, center=(0.1, 0.2, 0.0))
    text, _ = scan2cad_csv_text(Scene([o]))
    t = np.array(text.split(",")[2:5], float)
    R = rot_y(math.radians(90))
    assert np.allclose(t, np.array([1, 2, 3]) - R @ (np.array([1.0, 1.2, 0.9]) * [0.1, 0.2, 0]))


def test_roca_csv_and_json(tmp_path):
    scenes = {"b": Scene([obj(f"{CHAIR}/x", score=0.3), obj(f"{CHAIR}/y", score=0.7),
                          obj("synth/lamp", cls="lamp")]),
              "a": Scene([obj("04379243/t", cls="table")])}
    rep = write_roca_csv(tmp_path / "raw.csv", scenes)
    assert rep.written == 3 and len(rep.left_out) == 1 and "lamp" in rep.left_out[0]
    rows = list(csv.DictReader((tmp_path / "raw.csv").open()))
    assert tuple(rows[0]) == ROCA_CSV_HEADER
    assert [(r["id_scan"], r["objectCategory"], r["alignedModelId"]) for r in rows] == [
        ("a", "4379243", "t"), ("b", "3001627", "y"), ("b", "3001627", "x")]
    assert float(rows[0]["object_score"]) == 1.0
    write_roca_json(tmp_path / "roca.json", scenes)
    doc = json.loads((tmp_path / "roca.json").read_text())
    assert [o["id_cad"] for o in doc["b"]] == ["y", "x"] and doc["a"][0]["catid_cad"] == 4379243
    assert set(doc["b"][0]) == {"id_cad", "catid_cad", "t", "q", "s", "score"}


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def test_export_command(tmp_path):
    (tmp_path / "al.json").write_text(json.dumps(scene_to_json(
        Scene([obj(f"{CHAIR}/a", center=(0, 0.3, 0), score=0.5)], scene="scene0001_00"))))
    out = run("export", "al.json", "--scan2cad-csv", "scene0001_00.csv", "--roca-csv", "r.csv",
              "--roca-json", "r.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr == "" and out.stdout.count("wrote 1 objects") == 3
    cells = (tmp_path / "scene0001_00.csv").read_text().strip().split(",")
    assert cells[:2] == [CHAIR, "a"] and float(cells[3]) == pytest.approx(-0.36)
    out = run("export", "al.json", "--scan2cad-csv", "subs", cwd=tmp_path)
    assert out.returncode == 0 and (tmp_path / "subs" / "scene0001_00.csv").is_file()


def test_export_bad_input(tmp_path):
    out = run("export", "al.json", cwd=tmp_path)
    assert out.returncode == 2 and "--scan2cad-csv" in out.stderr
    (tmp_path / "al.json").write_text(json.dumps({"format": "vid2cad-alignments", "version": 1,
                                                  "objects": [{"class": "chair"}]}))
    out = run("export", "al.json", "--roca-json", "r.json", cwd=tmp_path)
    assert out.returncode == 2 and "objects[0]" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "r.json").exists()


def test_centre_from_the_solvers_box_centre():
    o = obj(f"{CHAIR}/a", (1, 2, 3), 90)
    c = np.array([0.05, -0.2, 0.1])
    o.extra["box_centre"] = (o.t + rot_y(math.radians(90)) @ (o.s * c)).tolist()
    text, rep = scan2cad_csv_text(Scene([o]))
    assert rep.no_centre == 0
    assert np.allclose(np.array(text.split(",")[2:5], float), 2 * o.t - o.extra["box_centre"])
    with_gt, _ = scan2cad_csv_text(Scene([o]), {(CHAIR, "a"): np.zeros(3)})   # --gt wins
    assert np.allclose(np.array(with_gt.split(",")[2:5], float), o.t)
