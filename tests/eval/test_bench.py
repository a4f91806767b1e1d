"""``vid2cad-fg bench`` end to end on one tiny clean video."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from vid2cad_fg.eval.bench import ROWS, format_report, run_bench, write_outputs


@pytest.fixture(scope="module")
def report():
    rows = tuple(r for r in ROWS if r.id in ("F", "a4", "b5", "paper-gd"))
    return run_bench(["clean"], n_videos=1, seed=3, n_frames=12, n_objects=3, rows=rows,
                     workers=1)


def test_rows_and_metrics(report):
    rows = report["profiles"]["clean"]
    assert list(rows) == ["F", "a4", "b5", "paper-gd"]
    for r in rows.values():
        assert 0.0 <= r["class_average"] <= 1.0 and r["n_gt"] == 3
        assert set(r["odam"]) == {"0.25", "0.5", "0.7"}
        assert set(r["curves"]) == {"translation", "rotation", "scale"}
    # noise-free input is solved essentially exactly by the factor graph
    assert rows["a4"]["global_average"] == pytest.approx(1.0)
    assert rows["a4"]["odam"]["0.7"]["recall"] == pytest.approx(1.0)


def test_report_and_files(report, tmp_path):
    text = format_report(report)
    assert "### profile `clean`" in text and "| F |" in text and "class avg." in text
    paths = write_outputs(report, tmp_path, plots=True)
    names = sorted(p.name for p in paths)
    assert names == ["bench.json", "bench.md", "curves_clean.png"]
    assert json.loads((tmp_path / "bench.json").read_text())["profiles"]["clean"]["F"]


def test_cli_rejects_bad_options(tmp_path):
    for args, message in ((["--profiles", "loud"], "--profiles"),
                          (["--rows", "Z"], "--rows"), (["--videos", "0"], "--videos")):
        out = subprocess.run([sys.executable, "-m", "vid2cad_fg", "bench", *args,
                              "--out", str(tmp_path)], capture_output=True, text=True,
                             check=False, timeout=60)
        assert out.returncode == 2 and message in out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
