"""Ground-truth readers: scene.json, Scan2CAD entries, lists of entries, appearances, pairing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vid2cad_fg.core.errors import InputError
from vid2cad_fg.core.types import Scene
from vid2cad_fg.io.gt_files import (
    load_cad_appearances,
    load_entries,
    load_export_inputs,
    load_gt,
    pair_dirs,
    pair_files,
    pair_list,
)
from vid2cad_fg.io.scene import scene_to_json

TRS = {"translation": [0, 0, 0], "rotation": [1, 0, 0, 0], "scale": [1, 1, 1]}


def entry(name: str, n: int = 1) -> dict:
    model = {"catid_cad": "03001627", "id_cad": "abc", "sym": "__SYM_NONE",
             "center": [0, 0.1, 0], "trs": TRS}
    return {"id_scan": name, "trs": TRS, "aligned_models": [model] * n}


def write(path: Path, doc: object) -> Path:
    path.write_text(json.dumps(doc))
    return path


def alignments(path: Path, name: str | None) -> Path:
    return write(path, scene_to_json(Scene([], scene=name)))


def test_load_gt_kinds(tmp_path):
    assert load_gt(write(tmp_path / "e.json", entry("a", 2))).scene == "a"
    assert len(load_gt(write(tmp_path / "one.json", [entry("b", 3)]), "zzz").objects) == 3
    many = write(tmp_path / "many.json", [entry("a"), entry("b", 2)])
    assert len(load_gt(many, "b").objects) == 2
    with pytest.raises(InputError, match="scene name"):
        load_gt(many)
    with pytest.raises(InputError, match="'c'"):
        load_gt(many, "c")
    scene = write(tmp_path / "s.json", {"format": "vid2cad-scene", "version": 1, "objects": []})
    assert load_gt(scene).objects == []


def test_entries_need_unique_names(tmp_path):
    with pytest.raises(InputError, match=r"\[1\]\.id_scan"):
        load_entries(write(tmp_path / "d.json", [entry("a"), entry("a")]))
    assert list(load_entries(write(tmp_path / "ok.json", [entry("b"), entry("a")]))) == ["b", "a"]


def test_appearances(tmp_path):
    good = {"a": {"03001627_abc": 2}}
    assert load_cad_appearances(write(tmp_path / "a.json", good)) == good
    with pytest.raises(InputError, match="a.03001627_abc: expected a count"):
        load_cad_appearances(write(tmp_path / "b.json", {"a": {"03001627_abc": 1.5}}))


def test_pair_files_warns_on_name_mismatch(tmp_path):
    gt = write(tmp_path / "gt.json", entry("a"))
    out = pair_files(gt, alignments(tmp_path / "p.json", "b"))
    assert out.pairs[0][0] == "b" and "'a'" in out.warnings[0] and "'b'" in out.warnings[0]
    assert pair_files(gt, alignments(tmp_path / "q.json", "a")).warnings == []


def test_pair_dirs(tmp_path):
    (tmp_path / "gt").mkdir()
    (tmp_path / "pr").mkdir()
    write(tmp_path / "gt" / "a.json", [entry("a")])
    write(tmp_path / "gt" / "x.json", entry("b"))                 # found by its id_scan
    alignments(tmp_path / "pr" / "a.json", "a")
    alignments(tmp_path / "pr" / "b.json", "b")
    alignments(tmp_path / "pr" / "orphan.json", "o")
    out = pair_dirs(tmp_path / "gt", tmp_path / "pr")
    assert [(n, p is not None) for n, _, p in out.pairs] == [("a", True), ("x", True)]
    assert len(out.warnings) == 1 and "orphan.json" in out.warnings[0]


def test_pair_list(tmp_path):
    full = write(tmp_path / "full.json", [entry("a"), entry("b"), entry("c")])
    (tmp_path / "pr").mkdir()
    alignments(tmp_path / "pr" / "b.json", None)
    alignments(tmp_path / "pr" / "zz.json", None)
    out = pair_list(full, tmp_path / "pr")
    assert [n for n, _, _ in out.pairs] == ["b"] and "zz.json" in out.warnings[0]


def test_export_inputs(tmp_path):
    a = alignments(tmp_path / "a.json", "s1")
    b = alignments(tmp_path / "b.json", None)
    scenes, centres, warnings = load_export_inputs([a, b], write(tmp_path / "g.json",
                                                                 [entry("s1")]))
    assert list(scenes) == ["s1", "b"] and centres[("03001627", "abc")].tolist() == [0, 0.1, 0]
    assert warnings == [f"{tmp_path / 'g.json'} has no entry for scene 'b'"]
    with pytest.raises(InputError, match="scene"):
        load_export_inputs([a, a])


def test_pair_list_with_a_scene_list(tmp_path):
    full = write(tmp_path / "full.json", [entry("a"), entry("b"), entry("c")])
    (tmp_path / "pr").mkdir()
    alignments(tmp_path / "pr" / "b.json", None)
    (tmp_path / "val.txt").write_text("# val\na\nb\nmissing\n")
    out = pair_list(full, tmp_path / "pr", tmp_path / "val.txt")
    assert [(n, p is not None) for n, _, p in out.pairs] == [("b", True), ("a", False)]
    assert "missing" in out.warnings[0]
    (tmp_path / "empty.txt").write_text("\n")
    with pytest.raises(InputError, match="at least one scene id"):
        pair_list(full, tmp_path / "pr", tmp_path / "empty.txt")


def test_missing_or_empty_folders_are_errors(tmp_path):
    (tmp_path / "gt").mkdir()
    (tmp_path / "pr").mkdir()
    with pytest.raises(InputError, match="nosuch: .*an existing folder"):
        pair_dirs(tmp_path / "nosuch", tmp_path / "pr")
    with pytest.raises(InputError, match="nosuch: .*an existing folder"):
        pair_dirs(tmp_path / "gt", tmp_path / "nosuch")
    with pytest.raises(InputError, match="at least one <scene>.json ground-truth"):
        pair_dirs(tmp_path / "gt", tmp_path / "pr")
    full = write(tmp_path / "full.json", [entry("a")])
    with pytest.raises(InputError, match="nosuch: .*an existing folder"):
        pair_list(full, tmp_path / "nosuch")
    alignments(tmp_path / "pr" / "zz.json", None)          # a scene the list lacks
    with pytest.raises(InputError, match="at least one <scene>.json prediction"):
        pair_list(full, tmp_path / "pr")


def _scene_json(path: Path, center: object) -> Path:
    obj = {"class": "chair", "cad_id": "03001627/abc", "t": [0, 0, 0], "q": [1, 0, 0, 0],
           "s": [1, 1, 1], "center": center}
    return write(path, {"format": "vid2cad-scene", "version": 1, "scene": "s1",
                        "objects": [obj]})


def test_export_inputs_read_a_scene_json(tmp_path):
    a = alignments(tmp_path / "a.json", "s1")
    gt = _scene_json(tmp_path / "scene.json", [0, 0.2, 0])
    scenes, centres, warnings = load_export_inputs([a], gt)
    assert list(scenes) == ["s1"] and warnings == []
    assert centres[("03001627", "abc")].tolist() == [0, 0.2, 0]
    bad = _scene_json(tmp_path / "bad.json", [0, "x", 0])
    with pytest.raises(InputError, match=r"bad.json: objects\[0\].center: expected 3 finite"):
        load_export_inputs([a], bad)


def test_export_inputs_warn_about_a_scene_the_list_lacks(tmp_path):
    a = alignments(tmp_path / "a.json", "s9")
    full = write(tmp_path / "full.json", [entry("s1"), entry("s2")])
    _, centres, warnings = load_export_inputs([a], full)
    assert list(centres) == [("03001627", "abc")]
    assert warnings == [f"{full} has no entry for scene 's9'"]
