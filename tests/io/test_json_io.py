"""read_json / write_json_atomic."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.io.helpers import raises_naming
from vid2cad_fg.core.errors import InputError, OutputError
from vid2cad_fg.io import read_json, write_json_atomic


def test_write_then_read(tmp_path: Path) -> None:
    obj = {"a": [1, 2.5, None, True], "b": {"c": "é"}}
    out = write_json_atomic(tmp_path / "x.json", obj)
    assert out == tmp_path / "x.json"
    assert read_json(out) == obj
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


def test_numpy_is_converted(tmp_path: Path) -> None:
    obj = {"m": np.eye(2), "i": np.int32(3), "f": np.float32(0.5), "b": np.bool_(True),
           "v": [np.float64(1.25), np.arange(2)]}
    back = read_json(write_json_atomic(tmp_path / "n.json", obj))
    assert back == {"m": [[1.0, 0.0], [0.0, 1.0]], "i": 3, "f": 0.5, "b": True,
                    "v": [1.25, [0, 1]]}


def test_full_float_precision(tmp_path: Path) -> None:
    values = np.random.default_rng(1).normal(size=50) * 10.0 ** np.arange(-25, 25)
    values = np.append(values, [0.1, 1 / 3, 2**-1074, 1.7976931348623157e308])
    back = read_json(write_json_atomic(tmp_path / "f.json", {"v": values}))["v"]
    np.testing.assert_array_equal(np.array(back), values)  # bit-exact


def test_overwrites_existing_file(tmp_path: Path) -> None:
    path = tmp_path / "x.json"
    path.write_text("old")
    write_json_atomic(path, {"new": 1})
    assert read_json(path) == {"new": 1}


@pytest.mark.parametrize("bad", [{"x": object()}, {"x": {1, 2}}, {"x": float("nan")},
                                 {"x": np.array([np.inf])}])
def test_failed_serialisation_leaves_nothing(tmp_path: Path, bad: dict) -> None:
    path = tmp_path / "out.json"
    with pytest.raises((TypeError, ValueError)):
        write_json_atomic(path, bad)
    assert list(tmp_path.iterdir()) == []


def test_failed_serialisation_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    path.write_text('{"old": 1}')
    with pytest.raises(TypeError):
        write_json_atomic(path, {"x": object()})
    assert read_json(path) == {"old": 1}
    assert list(tmp_path.iterdir()) == [path]


def test_failed_replace_removes_the_temp_file(tmp_path: Path, monkeypatch) -> None:
    def broken_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OutputError, match="disk on fire"):
        write_json_atomic(tmp_path / "out.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_failed_write_removes_the_temp_file(tmp_path: Path, monkeypatch) -> None:
    def broken_fsync(fd):
        raise OSError("fsync failed")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OutputError, match="fsync failed"):
        write_json_atomic(tmp_path / "out.json", {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_missing_directories_are_created(tmp_path: Path) -> None:
    path = write_json_atomic(tmp_path / "a" / "b" / "x.json", {"k": 1})
    assert json.loads(path.read_text()) == {"k": 1}


def test_unwritable_place_is_an_output_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="cannot write"):
        write_json_atomic(tmp_path / "file" / "x.json", {})


def test_file_mode_follows_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        path = write_json_atomic(tmp_path / "m.json", {})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("text", ["", "{", "{'a': 1}", "[1,]", "nul"])
def test_read_json_not_json(tmp_path: Path, text: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        read_json(path)
    assert str(exc.value).startswith(f"{path}: $: expected a JSON document, got ")
    assert exc.value.path == "$"


def test_read_json_unreadable(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"\$: expected a JSON document"):
        read_json(tmp_path / "missing.json")
    with pytest.raises(InputError, match=r"\$: expected a JSON document"):
        read_json(tmp_path)  # a directory


def test_read_json_reads_utf8(tmp_path: Path) -> None:
    path = tmp_path / "u.json"
    path.write_bytes(json.dumps({"class": "Stuhl-ä"}, ensure_ascii=False).encode("utf-8"))
    assert read_json(path) == {"class": "Stuhl-ä"}


# --- hostile documents (issue 20) -------------------------------------------------------------

def test_deep_nesting_is_a_clean_error_even_under_an_unknown_key(tmp_path: Path) -> None:
    from vid2cad_fg.io.json_io import MAX_DEPTH

    path = tmp_path / "deep.json"
    path.write_text('{"format": "x", "junk": ' + "[" * 2000 + "]" * 2000 + "}")
    with raises_naming(path, "$", f"at most {MAX_DEPTH} levels", "2001 levels"):
        read_json(path)


def test_nesting_depth_ignores_brackets_inside_strings() -> None:
    from vid2cad_fg.io.json_io import nesting_depth

    assert nesting_depth('{"a": "[[[[{{{\\"[[[", "b": [[1]]}') == 3
    assert nesting_depth("12") == 0


def test_nesting_at_the_limit_still_parses(tmp_path: Path) -> None:
    from vid2cad_fg.io.json_io import MAX_DEPTH

    path = tmp_path / "ok.json"
    path.write_text("[" * MAX_DEPTH + "]" * MAX_DEPTH)
    assert read_json(path) is not None


@pytest.mark.parametrize("digits", [19, 400, 5000])
def test_huge_integers_read_as_floats_not_errors(tmp_path: Path, digits: int) -> None:
    path = tmp_path / "big.json"
    path.write_text('{"n": ' + "9" * digits + ', "m": -12}')
    doc = read_json(path)
    assert isinstance(doc["n"], float) and doc["m"] == -12
    assert (doc["n"] == float("inf")) == (digits > 308)


def test_is_finite_number_of_an_int_too_large_for_a_float() -> None:
    from vid2cad_fg.io.json_io import is_finite_number

    assert not is_finite_number(10**400)
    assert is_finite_number(10**300)


def _dead_pid() -> int:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    return int(proc.stdout)


def test_orphan_temp_files_of_dead_writers_are_removed(tmp_path: Path) -> None:
    out = tmp_path / "alignments.json"
    dead = tmp_path / f".alignments.json.{_dead_pid()}.0123456789ab.tmp"
    live = tmp_path / f".alignments.json.{os.getpid()}.ba9876543210.tmp"
    other = tmp_path / f".other.json.{_dead_pid()}.0123456789ab.tmp"
    for f in (dead, live, other):
        f.write_text("partial")
    write_json_atomic(out, {"a": 1})
    assert not dead.exists() and live.exists() and other.exists()
    assert json.loads(out.read_text()) == {"a": 1}


def test_a_group_write_killed_midway_never_pairs_files_of_two_writes(tmp_path: Path,
                                                                      monkeypatch) -> None:
    from vid2cad_fg.io import json_io

    scene, det = tmp_path / "scene.json", tmp_path / "detections.json"
    json_io.write_json_group_atomic([(scene, {"seed": 1}), (det, {"seed": 1})])
    commit, calls = json_io._commit, []

    def killed_at_second_commit(tmp, path):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        commit(tmp, path)

    monkeypatch.setattr(json_io, "_commit", killed_at_second_commit)
    with pytest.raises(KeyboardInterrupt):
        json_io.write_json_group_atomic([(scene, {"seed": 2}), (det, {"seed": 2})])
    assert json.loads(scene.read_text()) == {"seed": 2} and not det.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["scene.json"]     # no temp file left
    monkeypatch.setattr(json_io, "_commit", commit)
    json_io.write_json_group_atomic([(scene, {"seed": 3}), (det, {"seed": 3})])
    assert json.loads(det.read_text()) == json.loads(scene.read_text()) == {"seed": 3}


def test_atomic_output_renames_on_success_and_removes_on_error(tmp_path: Path) -> None:
    from vid2cad_fg.io.json_io import atomic_output

    out = tmp_path / "sub" / "clip.mp4"
    stale = tmp_path / "sub" / f".clip.mp4.{_dead_pid()}.0123456789ab.tmp.mp4"
    stale.parent.mkdir()
    stale.write_bytes(b"partial")                 # a killed writer's, with the suffix
    with atomic_output(out, suffix=".mp4") as tmp:
        assert tmp.parent == out.parent and tmp.name.endswith(".tmp.mp4")
        assert not stale.exists()                 # orphans go first
        tmp.write_bytes(b"whole")
        assert not out.exists()
    assert out.read_bytes() == b"whole" and sorted(out.parent.iterdir()) == [out]
    with pytest.raises(RuntimeError, match="frame 3"), atomic_output(out, ".mp4") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("frame 3")
    assert out.read_bytes() == b"whole" and sorted(out.parent.iterdir()) == [out]
    with pytest.raises(OutputError, match="produced no file"), atomic_output(out):
        pass


def test_write_bytes_atomic(tmp_path: Path) -> None:
    from vid2cad_fg.io.json_io import write_bytes_atomic

    out = write_bytes_atomic(tmp_path / "a.png", b"\x89PNG\r\n")
    assert out.read_bytes() == b"\x89PNG\r\n" and sorted(tmp_path.iterdir()) == [out]
