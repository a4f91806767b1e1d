"""Accuracy-vs-threshold curves and their plot."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.core.types import ObjectPose, Scene
from vid2cad_fg.kit.curves import accuracy_curves


def obj(t, s=1.0, cls="chair", score=0.9) -> ObjectPose:
    return ObjectPose(cls=cls, t=np.asarray(t, float), q=np.array([1.0, 0, 0, 0]),
                      s=np.full(3, s), score=score)


def test_each_error_type_is_swept_alone():
    gt = Scene([obj([0, 0, 0]), obj([5, 0, 0])])
    pred = Scene([obj([0.1, 0, 0], s=1.25), obj([5.3, 0, 0])])
    c = accuracy_curves([(gt, pred)])
    t = dict(zip(np.round(c["translation"]["thresholds"], 3), c["translation"]["global_average"]))
    assert t[0.0] == 0.0 and t[0.1] == 0.5 and t[0.3] == 1.0     # scale ignored here
    s = dict(zip(np.round(c["scale"]["thresholds"], 3), c["scale"]["global_average"]))
    assert s[0.0] == 0.5 and s[0.3] == 1.0                      # translation ignored here
    assert c["rotation"]["global_average"][0] == 1.0
    # monotone non-decreasing in the threshold
    for kind in c.values():
        assert np.all(np.diff(kind["global_average"]) >= 0)


def test_plot_is_written(tmp_path):
    pytest.importorskip("matplotlib")
    from vid2cad_fg.kit.plots import plot_accuracy_curves

    gt = Scene([obj([0, 0, 0])])
    curves = {"A": accuracy_curves([(gt, Scene([obj([0.05, 0, 0])]))]),
              "B": accuracy_curves([(gt, Scene([obj([0.3, 0, 0])]))])}
    path = plot_accuracy_curves(curves, tmp_path / "p" / "curves.png", "test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]
