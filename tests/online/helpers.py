"""Simulated videos for the online mapper's tests."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

from vid2cad_fg.kit.synth.simulate import synth_video


def video(folder: Path, seed: int = 0, n_objects: int = 4, n_frames: int = 20,
          profile: str = "clean") -> dict:
    """A simulated detections.json document whose CADs lie under ``folder``."""
    doc, _ = synth_video(folder, seed=seed, n_objects=n_objects, n_frames=n_frames,
                         profile=profile)
    return doc


def header(doc: dict) -> dict:
    """The document without its frames."""
    return {k: copy.deepcopy(v) for k, v in doc.items() if k != "frames"}


def comparable(doc: dict) -> str:
    """A document as canonical JSON, without the timings."""
    doc = copy.deepcopy(doc)
    doc["solver"].pop("seconds", None)
    for key in ("latency_median_s", "latency_p95_s", "latency_max_s"):
        doc["solver"].get("online", {}).pop(key, None)
    return json.dumps(doc, sort_keys=True)


def assert_close_objects(a: list[dict], b: list[dict], t_tol: float, q_tol: float) -> None:
    """Same objects in the same order: classes, CADs, frames equal; t (m) and q within tol."""
    assert [(o["class"], o["cad_id"], o["frames"]) for o in a] == \
        [(o["class"], o["cad_id"], o["frames"]) for o in b]
    for x, y in zip(a, b):
        assert np.abs(np.subtract(x["t"], y["t"])).max() <= t_tol
        dq = min(np.abs(np.subtract(x["q"], y["q"])).max(),
                 np.abs(np.add(x["q"], y["q"])).max())
        assert dq <= q_tol
