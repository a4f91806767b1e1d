"""``vid2cad-fg eval`` on real Scan2CAD files, as a user runs it (subprocess in a temp dir)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.real_data import DATA as REAL_DATA
from tests.tolerances import NUMERIC
from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.io.gt_files import load_gt
from vid2cad_fg.io.scene import scene_to_json

DATA = REAL_DATA / "scan2cad"
SCENES = ("scene0470_00", "scene0339_00")


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def entries() -> dict[str, Path]:
    paths = {s: DATA / s / "full_annotations_entry.json" for s in SCENES}
    if not all(p.is_file() for p in paths.values()):
        pytest.skip(f"real Scan2CAD entries not found under {DATA}")
    return paths


def exact_prediction(gt: Scene, name: str | None, shift: float = 0.0) -> dict:
    """alignments.json doc with every GT object at its GT pose (CAD origin), +x shift on #1."""
    objs = [ObjectPose(o.cls, o.t + (shift if i == 1 else 0.0) * np.array([1.0, 0, 0]), o.q,
                       o.s, o.symmetry, o.cad_id, score=1.0 - 0.01 * i)
            for i, o in enumerate(gt.objects)]
    return scene_to_json(Scene(objs, scene=name))


def write(path: Path, doc: object) -> Path:
    path.write_text(json.dumps(doc))
    return path


def summary(path: Path) -> dict:
    return json.loads(path.read_text())


@pytest.mark.parametrize("protocol", ["vid2cad-fg", "scan2cad", "vid2cad"])
def test_real_entry_exact_prediction_scores_full(entries, tmp_path, protocol):
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0470_00"))
    out = run("eval", "--gt", str(entries["scene0470_00"]), "--pred", "al.json",
              "--protocol", protocol, "--json", "ev.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = summary(tmp_path / "ev.json")
    assert doc["protocol"] == protocol and doc["global_average"] == 1.0
    assert [(o["gt_index"], o["matched"]) for o in doc["objects"]] == [(i, True) for i in range(7)]
    assert protocol in out.stdout


def test_scan2cad_protocol_counts_a_move_against_the_centre(entries, tmp_path):
    """A 0.15 m shift passes everywhere; the official script compares where -center lands, and
    the conversion moves prediction and GT alike, so it still passes there."""
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0470_00", shift=0.15))
    out = run("eval", "--gt", str(entries["scene0470_00"]), "--pred", "al.json",
              "--protocol", "scan2cad", "--json", "ev.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    obj = summary(tmp_path / "ev.json")["objects"][1]
    assert obj["matched"] and obj["t_err"] == pytest.approx(0.15, abs=NUMERIC)


def test_list_of_entries_picks_by_prediction_scene_or_flag(entries, tmp_path):
    listing = [json.loads(entries[s].read_text())[0] for s in SCENES]
    write(tmp_path / "full_annotations.json", listing)
    gt = load_gt(entries["scene0339_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0339_00"))
    out = run("eval", "--gt", "full_annotations.json", "--pred", "al.json", "--json", "a.json",
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert sum(v["n_gt"] for v in summary(tmp_path / "a.json")["per_class"].values()) == 6
    write(tmp_path / "anon.json", exact_prediction(gt, None))
    out = run("eval", "--gt", "full_annotations.json", "--pred", "anon.json", cwd=tmp_path)
    assert out.returncode == 2 and "--scene" in out.stderr and len(out.stderr.splitlines()) == 1
    out = run("eval", "--gt", "full_annotations.json", "--pred", "anon.json",
              "--scene", "scene0339_00", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    out = run("eval", "--gt", "full_annotations.json", "--pred", "anon.json",
              "--scene", "scene9999_00", cwd=tmp_path)
    assert out.returncode == 2 and "scene9999_00" in out.stderr


def test_scene_name_mismatch_warns(entries, tmp_path):
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0001_00"))
    out = run("eval", "--gt", str(entries["scene0470_00"]), "--pred", "al.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "warning" in out.stderr and "scene0001_00" in out.stderr


def test_list_with_pred_dir_and_orphan_warning(entries, tmp_path):
    write(tmp_path / "full.json", [json.loads(entries[s].read_text())[0] for s in SCENES])
    (tmp_path / "pred").mkdir()
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "pred" / "scene0470_00.json", exact_prediction(gt, "scene0470_00"))
    write(tmp_path / "pred" / "scene0001_00.json", exact_prediction(gt, "scene0001_00"))
    for protocol, n_gt in (("vid2cad-fg", 7), ("scan2cad", 7), ("vid2cad", 7)):
        out = run("eval", "--gt", "full.json", "--pred-dir", "pred", "--protocol", protocol,
                  "--json", "e.json", cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        assert "scene0001_00.json" in out.stderr and "without ground truth" in out.stderr
        per_class = summary(tmp_path / "e.json")["per_class"]
        assert sum(v["n_gt"] for v in per_class.values()) == n_gt


def test_gt_dir_of_entries(entries, tmp_path):
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    for s in SCENES:
        write(tmp_path / "gt" / f"{s}.json", json.loads(entries[s].read_text()))
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "pred" / "scene0470_00.json", exact_prediction(gt, "scene0470_00"))
    counts = {}
    for protocol in ("vid2cad-fg", "scan2cad", "vid2cad"):
        out = run("eval", "--gt-dir", "gt", "--pred-dir", "pred", "--protocol", protocol,
                  "--json", "e.json", cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        doc = summary(tmp_path / "e.json")
        counts[protocol] = (sum(v["n_gt"] for v in doc["per_class"].values()),
                            sum(v["n_correct"] for v in doc["per_class"].values()))
    # scene0339_00 has no prediction: missed (vid2cad-fg), ignored (scan2cad), missed for the
    # classes seen elsewhere only (vid2cad: its 2 tables, not its 4 sofas)
    assert counts == {"vid2cad-fg": (13, 7), "scan2cad": (7, 7), "vid2cad": (9, 7)}


def test_cad_appearances_file(entries, tmp_path):
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0470_00"))
    key = "03001627_" + gt.objects[2].cad_id.split("/")[1]            # appears twice
    write(tmp_path / "apps.json", {"scene0470_00": {key: 1}})
    out = run("eval", "--gt", str(entries["scene0470_00"]), "--pred", "al.json", "--protocol",
              "scan2cad", "--cad-appearances", "apps.json", "--json", "e.json", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    doc = summary(tmp_path / "e.json")
    assert [o["matched"] for o in doc["objects"]] == [False, False, True, False, False, False,
                                                       False]
    fates = [p["status"] for p in doc["predictions"]]
    assert fates.count("dropped: CAD not in the scan") == 5
    assert fates.count("dropped: over the CAD's appearances") == 1


@pytest.mark.parametrize("doc, path", [
    ([1], "$"),
    ({"scene0470_00": [1]}, "scene0470_00"),
    ({"scene0470_00": {"03001627_x": -1}}, "scene0470_00.03001627_x"),
    ({"scene0470_00": {"nounderscore": 1}}, "scene0470_00.nounderscore"),
    ({"scene0470_00": {"03001627_x": True}}, "scene0470_00.03001627_x"),
])
def test_bad_cad_appearances(entries, tmp_path, doc, path):
    gt = load_gt(entries["scene0470_00"])
    write(tmp_path / "al.json", exact_prediction(gt, "scene0470_00"))
    write(tmp_path / "apps.json", doc)
    out = run("eval", "--gt", str(entries["scene0470_00"]), "--pred", "al.json", "--protocol",
              "scan2cad", "--cad-appearances", "apps.json", "--json", "e.json", cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "apps.json" in lines[0] and f" {path}: expected" in lines[0]
    assert not (tmp_path / "e.json").exists()


TRS = {"translation": [0, 0, 0], "rotation": [1, 0, 0, 0], "scale": [1, 1, 1]}


@pytest.mark.parametrize("doc, path", [
    ([{"id_scan": "a", "trs": 1, "aligned_models": []}], "[0].trs"),
    ([{"trs": TRS, "aligned_models": []}], "[0].id_scan"),
    ([{"id_scan": "a", "trs": TRS, "aligned_models": []}, 5], "[1]"),
    ([{"id_scan": "a", "trs": TRS, "aligned_models": [{"catid_cad": "03001627"}]}],
     "[0].aligned_models[0].id_cad"),
])
def test_bad_entry_list(tmp_path, doc, path):
    write(tmp_path / "full.json", doc)
    write(tmp_path / "al.json", scene_to_json(Scene([], scene="a")))
    out = run("eval", "--gt", "full.json", "--pred", "al.json", "--json", "e.json", cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "full.json" in lines[0] and f" {path}: expected" in lines[0]
    assert not (tmp_path / "e.json").exists()


def test_usage_errors(tmp_path):
    out = run("eval", "--gt", "a.json", "--pred", "b.json", "--scenes", "val.txt", cwd=tmp_path)
    assert out.returncode == 2 and "--scenes goes with --gt LIST --pred-dir" in out.stderr
    out = run("eval", "--gt", "a.json", "--pred-dir", "p", "--scene", "x", cwd=tmp_path)
    assert out.returncode == 2 and "--scene" in out.stderr
    out = run("eval", "--gt", "a.json", "--pred", "b.json", "--protocol", "roca", cwd=tmp_path)
    assert out.returncode == 2 and "invalid choice" in out.stderr


def test_missing_or_empty_folders_are_usage_errors(tmp_path):
    write(tmp_path / "full.json", [{"id_scan": "a", "trs": TRS, "aligned_models": []}])
    for args, message in ((["--gt-dir", "nosuch", "--pred-dir", "nosuch2"],
                           "--gt-dir nosuch: no such folder"),
                          (["--gt", "full.json", "--pred-dir", "nosuch"],
                           "--pred-dir nosuch: no such folder")):
        out = run("eval", *args, "--json", "e.json", cwd=tmp_path)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr
        assert out.stdout == "" and not (tmp_path / "e.json").exists()
    (tmp_path / "gt").mkdir()
    (tmp_path / "pr").mkdir()
    out = run("eval", "--gt-dir", "gt", "--pred-dir", "pr", "--json", "e.json", cwd=tmp_path)
    assert out.returncode == 2 and "at least one <scene>.json ground-truth" in out.stderr
    write(tmp_path / "pr" / "zz.json", scene_to_json(Scene([], scene="zz")))
    out = run("eval", "--gt", "full.json", "--pred-dir", "pr", "--json", "e.json", cwd=tmp_path)
    assert out.returncode == 2 and "at least one <scene>.json prediction" in out.stderr
    assert not (tmp_path / "e.json").exists()


def test_quiet_eval_prints_no_warning_or_note(tmp_path):
    entry = {"id_scan": "a", "trs": TRS, "aligned_models": []}
    write(tmp_path / "gt.json", entry)
    write(tmp_path / "al.json", scene_to_json(Scene([], scene="b")))     # name mismatch
    loud = run("eval", "--gt", "gt.json", "--pred", "al.json", cwd=tmp_path)
    assert loud.returncode == 0 and "warning" in loud.stderr, loud.stderr
    quiet = run("eval", "--gt", "gt.json", "--pred", "al.json", "-q", "--json", "e.json",
                cwd=tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
    assert json.loads((tmp_path / "e.json").read_text())["protocol"] == "vid2cad-fg"
