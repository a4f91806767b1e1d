"""tools/pool_bench.py, run as a user would: pooled class averages and target checks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from vid2cad_fg.eval.scan2cad import BENCHMARK_CLASSES

TOOL = Path(__file__).resolve().parents[2] / "tools" / "pool_bench.py"
K = len(BENCHMARK_CLASSES)


def counts(correct: list[int], gt: list[int]) -> list[list[int]]:
    """One video's [n_correct, n_gt] over the benchmark classes (the first len() given)."""
    pad = [0] * (K - len(correct))
    return [correct + pad, gt + pad]


def report(path: Path, f_videos: list, b_videos: list) -> Path:
    rows = {"F": {"video_counts": f_videos, "class_average": 0.0, "seconds": 1.0},
            "b5": {"video_counts": b_videos, "class_average": 0.0, "seconds": 1.0}}
    path.write_text(json.dumps({"profiles": {"harsh": rows}}))
    return path


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], check=False,
                          capture_output=True, text=True)


def test_pools_the_videos_of_two_runs(tmp_path):
    # run 1: class 0 has 2 of 2 right under F, 1 of 2 under b5; run 2: class 1, 1 of 4 / 0 of 4
    a = report(tmp_path / "a.json", [counts([2], [2])], [counts([1], [2])])
    b = report(tmp_path / "b.json", [counts([0, 1], [0, 4])], [counts([0, 0], [0, 4])])
    out = run(str(a), str(b))
    assert out.returncode == 0, out.stderr
    assert "2 videos pooled from 2 runs" in out.stdout
    assert "F: class average 62.5" in out.stdout         # (2/2 + 1/4) / 2 classes
    assert "b5: class average 25.0" in out.stdout        # (1/2 + 0/4) / 2
    assert "F / b5 class average" in out.stdout and "2.50x" in out.stdout


def test_a_missing_profile_is_a_one_line_error(tmp_path):
    a = report(tmp_path / "a.json", [counts([1], [1])], [counts([1], [1])])
    out = run(str(a), "--profile", "mask2cad")
    assert out.returncode == 2
    assert out.stderr.strip() == f"error: profile 'mask2cad' not in {a}"
