"""``bench`` without matplotlib: it says so before it starts and writes no plots."""

from __future__ import annotations

import importlib.util

from vid2cad_fg import cli


def test_bench_without_matplotlib_skips_plots(tmp_path, monkeypatch, capsys) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "matplotlib" else real(name, *a))
    rc = cli.main(["bench", "--profiles", "low", "--videos", "1", "--frames", "6",
                   "--objects", "2", "--rows", "F", "--out", str(tmp_path)])
    assert rc == 0
    err = capsys.readouterr().err
    assert "matplotlib is not installed: no curve plots" in err
    assert (tmp_path / "bench.md").is_file() and not list(tmp_path.glob("*.png"))
