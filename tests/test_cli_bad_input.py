"""Every malformed input of the core issue, through the CLI: one line, exit 2, no file."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from vid2cad_fg.kit.synth.simulate import synth_video

NAME = "bad_detections.json"


@pytest.fixture(scope="module")
def good_folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("good")


@pytest.fixture(scope="module")
def good(good_folder) -> dict:
    det, _ = synth_video(good_folder, seed=2, n_objects=2, n_frames=6, profile="clean")
    for cad in det["cad_models"]:   # absolute, so the copy can live elsewhere (--cad-root)
        cad["path"] = str(good_folder / cad["path"])
    return det


def first_det(doc: dict) -> dict:
    return next(f for f in doc["frames"] if f["detections"])["detections"][0]


def first_det_path(doc: dict) -> str:
    i = next(i for i, f in enumerate(doc["frames"]) if f["detections"])
    return f"frames[{i}].detections[0]"


def _set(key, value):
    def edit(doc):
        doc[key] = value
    return edit


def _frame(key, value):
    def edit(doc):
        if value is _DELETE:
            del doc["frames"][0][key]
        else:
            doc["frames"][0][key] = value
    return edit


def _det(key, value):
    def edit(doc):
        first_det(doc)[key] = value
    return edit


_DELETE = object()
NOT_RIGID = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
WITH_NAN = [[1, 0, 0, math.nan], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def _both_poses(doc):
    doc["frames"][0]["world_to_camera"] = doc["frames"][0]["camera_to_world"]


def _duplicate_index(doc):
    doc["frames"][1]["index"] = doc["frames"][0]["index"]


def _missing_cad(doc):
    doc["cad_models"][0]["path"] = "no/such/model.obj"


CASES = {
    "format": (_set("format", "vid2cad-scene"), "format"),
    "version": (_set("version", 2), "version"),
    "missing K": (_frame("K", _DELETE), "frames[0].K"),
    "K not 3x3": (_frame("K", [[1, 0], [0, 1]]), "frames[0].K"),
    "pose not rigid": (_frame("camera_to_world", NOT_RIGID), "frames[0].camera_to_world"),
    "pose NaN": (_frame("camera_to_world", WITH_NAN), "frames[0].camera_to_world"),
    "both poses": (_both_poses, "frames[0]"),
    "neither pose": (_frame("camera_to_world", _DELETE), "frames[0]"),
    "box x0 >= x1": (_det("box", [300, 10, 200, 50]), "DET.box"),
    "score > 1": (_det("score", 1.5), "DET.score"),
    "score < 0": (_det("score", -0.1), "DET.score"),
    "rotation length": (_det("rotation", [1, 0, 0]), "DET.rotation"),
    "rotation not unit": (_det("rotation", [2, 0, 0, 0]), "DET.rotation"),
    "scale not positive": (_det("scale", [1, 0, 1]), "DET.scale"),
    "cad path missing": (_missing_cad, "cad_models[0].path"),
    "empty frames": (_set("frames", []), "frames"),
    "duplicate index": (_duplicate_index, "frames[1].index"),
}


def run_solve(tmp: Path, cad_root: Path | None = None) -> subprocess.CompletedProcess:
    extra = ["--cad-root", str(cad_root)] if cad_root is not None else []
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", "solve", NAME, "-o", "out.json",
                           *extra], check=False, cwd=tmp, capture_output=True, text=True)


def assert_one_line_error(out: subprocess.CompletedProcess, tmp: Path, path: str) -> None:
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1 and "Traceback" not in out.stderr
    assert NAME in lines[0] and path in lines[0] and "expected" in lines[0]
    assert not (tmp / "out.json").exists()
    assert not [p for p in tmp.iterdir() if p.name.startswith("out.json")]


@pytest.mark.parametrize("case", list(CASES))
def test_bad_detections(good, good_folder, tmp_path, case):
    edit, path = CASES[case]
    doc = copy.deepcopy(good)
    path = path.replace("DET", first_det_path(doc))
    edit(doc)
    (tmp_path / NAME).write_text(json.dumps(doc))
    assert_one_line_error(run_solve(tmp_path, good_folder), tmp_path, path)


def test_not_json(tmp_path):
    (tmp_path / NAME).write_text("{ this is not json")
    assert_one_line_error(run_solve(tmp_path), tmp_path, "$")


def test_missing_file(tmp_path):
    out = run_solve(tmp_path)
    assert out.returncode == 2 and NAME in out.stderr and "Traceback" not in out.stderr


def test_existing_output_survives_a_failed_run(good, tmp_path):
    (tmp_path / "out.json").write_text("previous result")
    doc = copy.deepcopy(good)
    doc["frames"] = []
    (tmp_path / NAME).write_text(json.dumps(doc))
    out = run_solve(tmp_path)
    assert out.returncode == 2
    assert (tmp_path / "out.json").read_text() == "previous result"


@pytest.mark.parametrize("frames, status", [(1, "single-frame"), ("static", "static-camera")])
def test_degenerate_video_is_solved_with_a_status(good, good_folder, tmp_path, frames, status):
    doc = copy.deepcopy(good)
    first = next(f for f in doc["frames"] if f["detections"])
    count = 1 if frames == 1 else 5
    doc["frames"] = [dict(copy.deepcopy(first), index=i, time=i * 0.1) for i in range(count)]
    (tmp_path / NAME).write_text(json.dumps(doc))
    out = run_solve(tmp_path, good_folder)
    assert out.returncode == 0, out.stderr
    objects = json.loads((tmp_path / "out.json").read_text())["objects"]
    assert objects and all(o["status"] == status for o in objects)
    assert all(math.isfinite(v) for o in objects for v in o["t"] + o["q"] + o["s"])


# --- hostile inputs (issue 20): one test per mechanism, as a user meets it ---------------------

def _relative_cads(doc: dict, tmp: Path) -> None:
    """Copy the CADs next to the detections (the default: no --cad-root needed)."""
    (tmp / "cads").mkdir(exist_ok=True)
    for cad in doc["cad_models"]:
        src = Path(cad["path"])
        (tmp / "cads" / src.name).write_bytes(src.read_bytes())
        cad["path"] = f"cads/{src.name}"


HOSTILE = {
    "huge int index": (lambda d: d["frames"][0].update(index=10**400), "frames[0].index"),
    "tiny focal": (lambda d: d["frames"][0]["K"][0].__setitem__(0, 1e-308), "frames[0].K[0][0]"),
    "1 px image": (lambda d: d["frames"][0].update(width=1), "frames[0].width"),
    "recommended negative weight": (lambda d: d.update(solver_config={"weights": {"t": -1}}),
                                "solver_config"),
    "recommended workers": (lambda d: d.update(solver_config={"solver": {"workers": -3}}),
                            "solver_config"),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_values_are_one_line_errors(good, tmp_path, case):
    edit, path = HOSTILE[case]
    doc = copy.deepcopy(good)
    _relative_cads(doc, tmp_path)
    edit(doc)
    (tmp_path / NAME).write_text(json.dumps(doc))
    assert_one_line_error(run_solve(tmp_path), tmp_path, path)


def test_deep_nesting_is_a_one_line_error(good, tmp_path):
    doc = copy.deepcopy(good)
    _relative_cads(doc, tmp_path)
    text = json.dumps(doc)[:-1] + ', "junk": ' + "[" * 3000 + "]" * 3000 + "}"
    (tmp_path / NAME).write_text(text)
    assert_one_line_error(run_solve(tmp_path), tmp_path, "$")


@pytest.mark.parametrize("exists", [True, False])
def test_cad_outside_the_input_folder_is_refused_alike(good, tmp_path, exists):
    doc = copy.deepcopy(good)
    secret = tmp_path.parent / f"{tmp_path.name}-secret.obj"
    if exists:
        secret.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (tmp_path / "in").mkdir()
    doc["cad_models"][0]["path"] = f"../../{secret.name}"
    (tmp_path / "in" / NAME).write_text(json.dumps(doc))
    out = run_solve(tmp_path / "in")
    assert_one_line_error(out, tmp_path / "in", "cad_models[0].path")
    assert "--cad-root" in out.stderr and str(tmp_path.parent) not in out.stderr


def test_cad_root_admits_a_folder_named_on_the_command_line(good, good_folder, tmp_path):
    (tmp_path / NAME).write_text(json.dumps(good))      # absolute paths into good_folder
    assert run_solve(tmp_path).returncode == 2
    out = run_solve(tmp_path, good_folder)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "out.json").is_file()


@pytest.mark.parametrize("content, word", [
    (b"v 1e200 0 0\nv 0 1 0\nv 0 0 1\nv 1 1 1\n", "coordinates beyond"),
    (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n# caf\xe9\n", None),     # latin-1: fine
])
def test_cad_contents_are_checked_and_named_by_json_path(good, tmp_path, content, word):
    doc = copy.deepcopy(good)
    _relative_cads(doc, tmp_path)
    for cad in doc["cad_models"]:
        (tmp_path / cad["path"]).write_bytes(content)
    (tmp_path / NAME).write_text(json.dumps(doc))
    out = run_solve(tmp_path)
    if word is None:
        assert out.returncode == 0, out.stderr
        return
    assert_one_line_error(out, tmp_path, "cad_models[")
    assert word in out.stderr and str(tmp_path / "cads") not in out.stderr


@pytest.mark.parametrize("setting", ["robust.t=0", "solver.lambda_initial=-1",
                                     "solver.max_iterations=.inf", "floor.classes=chair"])
def test_out_of_range_settings_are_one_line_errors(good, tmp_path, setting):
    doc = copy.deepcopy(good)
    _relative_cads(doc, tmp_path)
    (tmp_path / NAME).write_text(json.dumps(doc))
    out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "solve", NAME, "-o", "out.json",
                          "--set", setting], check=False, cwd=tmp_path, capture_output=True,
                         text=True)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert f"config key '{setting.split('=')[0]}' must be" in out.stderr
    assert not (tmp_path / "out.json").exists()


def test_a_killed_run_s_temp_file_is_cleaned_by_the_next(good, tmp_path):
    doc = copy.deepcopy(good)
    _relative_cads(doc, tmp_path)
    (tmp_path / NAME).write_text(json.dumps(doc))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    orphan = tmp_path / f".out.json.{dead}.0123456789ab.tmp"
    orphan.write_text('{"partial')
    out = run_solve(tmp_path)
    assert out.returncode == 0, out.stderr
    assert not orphan.exists() and json.loads((tmp_path / "out.json").read_text())["objects"]
