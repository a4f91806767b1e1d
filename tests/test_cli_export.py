"""``vid2cad-fg export`` with ground truth of every kind, and nothing written on bad input."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]
CHAIR = "03001627"


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def write(path: Path, doc: object) -> Path:
    path.write_text(json.dumps(doc))
    return path


def entry(name: str, n: int) -> dict:
    """A Scan2CAD entry of ``n`` chairs along x (identity scan pose)."""
    ident = {"translation": [0, 0, 0], "rotation": [1, 0, 0, 0], "scale": [1, 1, 1]}
    models = [{"catid_cad": CHAIR, "id_cad": f"c{k}", "center": [0, 0.1, 0],
               "trs": {**ident, "translation": [float(k), 0, 2]}} for k in range(n)]
    return {"id_scan": name, "trs": ident, "aligned_models": models}


def al_doc(name: str | None, cad: str = f"{CHAIR}/c0") -> dict:
    obj = {"id": 0, "class": "chair", "cad_id": cad, "t": [0.0, 0.0, 2.0], "q": [1, 0, 0, 0],
           "s": [1, 1, 1], "score": 0.9}
    doc = {"format": "vid2cad-alignments", "version": 1, "objects": [obj]}
    return {**doc, "scene": name} if name else doc


def scene_json(center: object) -> dict:
    obj = {"class": "chair", "cad_id": f"{CHAIR}/c0", "t": [0, 0, 2], "q": [1, 0, 0, 0],
           "s": [1, 1, 1], "center": center}
    return {"format": "vid2cad-scene", "version": 1, "objects": [obj]}


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    write(tmp_path / "full.json", [entry("sA", 1), entry("sB", 2)])
    write(tmp_path / "al.json", al_doc(None))
    write(tmp_path / "alB.json", al_doc("sB"))
    return tmp_path


def test_glb_picks_the_scene_of_a_list(folder):
    out = run("export", "al.json", "--glb", "g.glb", "--gt", "full.json", "--scene", "sB",
              cwd=folder)
    assert out.returncode == 0, out.stderr
    assert "wrote 1 objects, 2 ground-truth objects to g.glb" in out.stdout
    nodes = trimesh.load(folder / "g.glb").graph.nodes_geometry
    assert len([n for n in nodes if n.startswith("gt_")]) == 2
    by_name = run("export", "alB.json", "--glb", "h.glb", "--gt", "full.json", cwd=folder)
    assert by_name.returncode == 0 and "2 ground-truth objects" in by_name.stdout
    neither = run("export", "al.json", "--glb", "k.glb", "--gt", "full.json", cwd=folder)
    assert neither.returncode == 2 and "to pick one of 2 entries" in neither.stderr
    assert not (folder / "k.glb").exists()


def test_tables_take_a_scene_json_and_its_centres(folder):
    write(folder / "scene.json", scene_json([0, 0.1, 0]))
    out = run("export", "al.json", "--roca-json", "r.json", "--scan2cad-csv", "al.csv",
              "--gt", "scene.json", cwd=folder)
    assert out.returncode == 0, out.stderr
    assert "no CAD centre" not in out.stderr
    roca = json.loads((folder / "r.json").read_text())
    assert roca["al"][0]["id_cad"] == "c0" and roca["al"][0]["t"] == [0.0, 0.0, 2.0]
    (row,) = csv.reader((folder / "al.csv").read_text().splitlines())
    assert row[:2] == [CHAIR, "c0"]
    np.testing.assert_allclose([float(v) for v in row[2:5]], [0.0, -0.1, 2.0])  # t - R s c


def test_bad_table_input_writes_no_glb(folder):
    write(folder / "bad.json", scene_json([0, "x", 0]))
    out = run("export", "al.json", "--glb", "g.glb", "--roca-json", "r.json", "--gt",
              "bad.json", cwd=folder)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert "bad.json: objects[0].center: expected 3 finite numbers" in lines[0]
    assert not (folder / "g.glb").exists() and not (folder / "r.json").exists()
    two = run("export", "al.json", "alB.json", "--roca-csv", "r.csv", "--scan2cad-csv",
              "one.csv", cwd=folder)
    assert two.returncode == 2 and "takes one scene" in two.stderr
    assert not (folder / "r.csv").exists()


def test_quiet_export_prints_no_warning(folder):
    write(folder / "nocentre.json", al_doc("sA", cad="synth/chair"))
    loud = run("export", "nocentre.json", "--scan2cad-csv", "x.csv", cwd=folder)
    assert loud.returncode == 0 and "warning" in loud.stderr and "wrote 1" in loud.stdout
    quiet = run("export", "nocentre.json", "--scan2cad-csv", "y.csv", "-q", cwd=folder)
    assert quiet.returncode == 0 and quiet.stdout == "" and quiet.stderr == ""
    assert (folder / "y.csv").is_file()
