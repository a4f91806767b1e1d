"""``vid2cad-fg batch`` as a user runs it: exit codes, files, resumption after kill -9."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from vid2cad_fg.batch.work import HOLD_ENV

from .batch.videos import assert_same_alignments, make_videos
from .waiting import wait_until

ROOT = Path(__file__).resolve().parents[1]
DONE_BEFORE_KILL = 3   # videos v00-v02 finish; the workers block on the others until killed


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vid2cad_fg", *args], check=False, cwd=cwd,
                          capture_output=True, text=True)


def _docs(out: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted(out.glob("*/alignments.json"))}


@pytest.fixture(scope="module")
def six(tmp_path_factory) -> Path:
    """Six simulated videos (with scene.json ground truth), v03 corrupt."""
    return make_videos(tmp_path_factory.mktemp("cli_six"), 6, seed=80, corrupt=3)


def test_one_corrupt_video_of_six(six, tmp_path):
    out = run("batch", str(six), "-o", "out", "--workers", "2", "--gt-dir", str(six),
              cwd=tmp_path)
    assert out.returncode == 1, out.stderr
    assert "5 solved, 0 up to date, 1 failed" in out.stdout
    assert "failed: v03: " in out.stderr and "expected a JSON document" in out.stderr
    assert sorted(_docs(tmp_path / "out")) == ["v00", "v01", "v02", "v04", "v05"]
    failures = json.loads((tmp_path / "out" / "failures.json").read_text())
    assert [f["name"] for f in failures] == ["v03"] and "\n" not in failures[0]["error"]
    ev = json.loads((tmp_path / "out" / "eval.json").read_text())
    assert ev["scenes"] == [f"v{i:02d}" for i in range(6)] and ev["no_gt"] == []
    assert ev["no_prediction"] == ["v03"]          # its objects count as missed
    n_gt = sum(len(json.loads((six / f"v{i:02d}" / "scene.json").read_text())["objects"])
               for i in range(6))
    assert sum(c["n_gt"] for c in ev["per_class"].values()) == n_gt
    assert "class avg." in out.stdout and "eval.json" in out.stdout

    again = run("batch", str(six), "-o", "out", "--workers", "2", cwd=tmp_path)
    assert again.returncode == 1
    assert "0 solved, 5 up to date, 1 failed" in again.stdout


def test_solve_and_every_local_engine_agree(six, tmp_path):
    (tmp_path / "list.txt").write_text("".join(f"{six}/v{i:02d}\n" for i in (0, 1, 2)))
    runs = {}
    for workers in ("1", "2"):
        out = run("batch", "list.txt", "-o", f"w{workers}", "--workers", workers, "--quiet",
                  cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        assert out.stdout == ""
        runs[workers] = _docs(tmp_path / f"w{workers}")
    assert sorted(runs["1"]) == sorted(runs["2"]) == ["v00", "v01", "v02"]
    for name in runs["1"]:
        assert_same_alignments(runs["1"][name], runs["2"][name])
    solved = run("solve", str(six / "v01" / "detections.json"), "-o", "v01.json", "--quiet",
                 cwd=tmp_path)
    assert solved.returncode == 0, solved.stderr
    assert_same_alignments(runs["2"]["v01"], json.loads((tmp_path / "v01.json").read_text()))


@pytest.mark.parametrize("args, message", [
    (["nowhere"], "nowhere: $: expected a folder of videos"),
    (["IN", "--workers", "0"], "--workers must be in 1-1024, got 0"),
    (["IN", "--address", "auto"], "--address goes with --engine ray"),
    (["IN", "--gt-dir", "nowhere"], "--gt-dir nowhere: no such folder"),
    (["IN", "--set", "solver.nothing=1"], "unknown config key 'solver.nothing'"),
])
def test_bad_arguments_exit_2_and_write_nothing(six, tmp_path, args, message):
    args = [str(six) if a == "IN" else a for a in args]
    out = run("batch", *args, "-o", "out", cwd=tmp_path)
    assert out.returncode == 2
    assert out.stderr.startswith("vid2cad-fg: error: ") and message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_kill_9_mid_batch_then_resume(tmp_path):
    src = make_videos(tmp_path / "in", 8, seed=90, frames=16)
    out = tmp_path / "out"
    held = [f"v{i:02d}" for i in range(DONE_BEFORE_KILL, 8)]   # workers block on these
    env = {**os.environ, HOLD_ENV: ",".join(held)}
    proc = subprocess.Popen([sys.executable, "-m", "vid2cad_fg", "batch", str(src), "-o",
                             str(out), "--workers", "2", "--quiet"], cwd=tmp_path, env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: len(list(out.glob("*/batch.json"))) >= DONE_BEFORE_KILL,
                   "the first videos of the batch", stop=lambda: proc.poll() is not None)
        os.kill(proc.pid, signal.SIGKILL)                 # the driver, mid-batch
        proc.wait()
        _wait_gone(proc.pid)                              # its workers follow it
    finally:
        _kill_group(proc.pid)
    done = {p.parent.name for p in out.glob("*/batch.json")}
    assert done == {f"v{i:02d}" for i in range(DONE_BEFORE_KILL)}   # no more could finish
    for path in out.rglob("*"):                           # whatever is there is whole
        if path.is_file() and not path.name.startswith("."):
            json.loads(path.read_text())

    resumed = run("batch", str(src), "-o", str(out), "--workers", "2", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{8 - len(done)} solved, {len(done)} up to date, 0 failed" in resumed.stdout
    assert not [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    clean = run("batch", str(src), "-o", str(tmp_path / "clean"), "--workers", "1",
                "--quiet", cwd=tmp_path)
    assert clean.returncode == 0
    resumed_docs, clean_docs = _docs(out), _docs(tmp_path / "clean")
    assert sorted(resumed_docs) == sorted(clean_docs) == [f"v{i:02d}" for i in range(8)]
    for name, doc in clean_docs.items():
        assert_same_alignments(resumed_docs[name], doc)


def _wait_gone(pgid: int) -> None:
    """Wait until the process group ``pgid`` (the killed driver's workers) is empty."""
    def gone() -> bool:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        return False
    wait_until(gone, "batch workers exiting after their driver was killed")


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except ProcessLookupError:
        pass


def test_a_scene_folder_is_detected_then_solved_as_run_does(tmp_path):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "rendered_room").symlink_to(ROOT / "examples" / "rendered_room")
    batch = run("batch", "in", "-o", "out", "--workers", "1", cwd=tmp_path)
    assert batch.returncode == 0, batch.stderr
    single = run("run", str(ROOT / "examples" / "rendered_room"), "-o", "single", cwd=tmp_path)
    assert single.returncode == 0, single.stderr
    out = tmp_path / "out" / "rendered_room"
    assert (out / "detections.json").is_file()
    assert_same_alignments(json.loads((out / "alignments.json").read_text()),
                           json.loads((tmp_path / "single" / "alignments.json").read_text()))
    again = run("batch", "in", "-o", "out", cwd=tmp_path)
    assert "0 solved, 1 up to date, 0 failed" in again.stdout


def test_engine_ray_without_ray_is_one_line_exit_2(six, tmp_path):
    code = ("import sys; sys.modules['ray'] = None; from vid2cad_fg.cli import main; "
            f"sys.exit(main(['batch', {str(six)!r}, '-o', 'out', '--engine', 'ray']))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=False)
    assert out.returncode == 2
    assert out.stderr == ("vid2cad-fg: error: --engine ray needs Ray: pip install "
                          "'vid2cad-fg[ray]'\n")
    assert not (tmp_path / "out").exists()
