"""detect/video_detector.py: the detect stage hands on the DetectionSet it wrote, built in
memory, equal to what reading the written file back gives."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from vid2cad_fg.core.config import load_config
from vid2cad_fg.detect.video_detector import video_detections
from vid2cad_fg.io import load_detections, read_json

ROOM = Path(__file__).resolve().parents[2] / "examples" / "rendered_room"


def same(a: object, b: object) -> bool:
    """Deep equality of dataclasses, lists, dicts and arrays (arrays: exact, NaN-free)."""
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


def test_the_detection_set_is_the_written_files(tmp_path):
    cfg = load_config(None, ["input.frames=6"])
    path = tmp_path / "out" / "detections.json"
    ds, doc = video_detections(ROOM, cfg, path, [ROOM])
    assert doc == read_json(path)
    again = load_detections(path, [ROOM])
    assert sum(len(f.detections) for f in ds.frames) > 0 and len(ds.frames) == 6
    assert same(ds, again)
    assert ds.source == path.resolve()
    assert (path.parent / ds.frames[0].image).resolve().is_file()     # relative to the file


def test_same_sees_a_difference(tmp_path):
    cfg = load_config(None, ["input.frames=2"])
    ds, _ = video_detections(ROOM, cfg, tmp_path / "d.json")
    other = load_detections(tmp_path / "d.json")
    other.frames[0].camera.world_to_camera[0, 3] += 1e-12
    assert not same(ds, other)
