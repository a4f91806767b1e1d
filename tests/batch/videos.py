"""Small simulated videos for the batch tests, and the comparison of alignments documents."""

from __future__ import annotations

import json
import math
from pathlib import Path

from vid2cad_fg.kit.synth.simulate import synth_video

EXCLUDED = (("solver", "seconds"),)
"""Fields that differ between two runs of the same solve: the wall time. Everything else of
an alignments.json (every object's numbers, the resolved config) must agree."""


def make_video(folder: Path, seed: int, objects: int = 3, frames: int = 10) -> Path:
    """A simulated video (detections.json, scene.json, cads/) in ``folder``; returns it."""
    folder.mkdir(parents=True, exist_ok=True)
    det, scene = synth_video(folder, seed=seed, n_objects=objects, n_frames=frames,
                             profile="medium")
    (folder / "detections.json").write_text(json.dumps(det))
    (folder / "scene.json").write_text(json.dumps(scene))
    return folder


def make_videos(root: Path, n: int, seed: int = 0, corrupt: int | None = None,
                **kwargs) -> Path:
    """``root/v00 .. v{n-1}``; video ``corrupt`` gets a truncated detections.json."""
    for i in range(n):
        make_video(root / f"v{i:02d}", seed + i, **kwargs)
    if corrupt is not None:
        file = root / f"v{corrupt:02d}" / "detections.json"
        file.write_text(file.read_text()[:200])
    return root


def strip_excluded(doc: dict) -> dict:
    """A copy of an alignments document without the :data:`EXCLUDED` fields."""
    doc = json.loads(json.dumps(doc))
    for outer, inner in EXCLUDED:
        doc.get(outer, {}).pop(inner, None)
    return doc


def assert_same(a: object, b: object, tol: float = 1e-9, where: str = "$") -> None:
    """Equal structure, equal strings / bools / ints, floats within ``tol``."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], tol, f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, tol, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(a, bool):
        assert isinstance(b, (int, float)) and math.isclose(a, b, rel_tol=0, abs_tol=tol), \
            f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def assert_same_alignments(a: dict, b: dict) -> None:
    """Two alignments documents agree to 1e-9 outside :data:`EXCLUDED`."""
    assert_same(strip_excluded(a), strip_excluded(b))
