"""Session setup: the on-disk CAD cache lives in a temporary folder, never in the home; the
simulated video that several test files share is made once per session."""

from __future__ import annotations

import copy
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import pytest

_CACHE = tempfile.mkdtemp(prefix="vid2cad-fg-cad-cache-")


def pytest_configure(config) -> None:
    os.environ["VID2CAD_FG_CACHE"] = _CACHE     # inherited by the CLI subprocesses too


def pytest_unconfigure(config) -> None:
    shutil.rmtree(_CACHE, ignore_errors=True)


@dataclass(frozen=True)
class VideoFiles:
    """A simulated video on disk: ``folder`` holds detections.json, scene.json and the CAD
    files (``cads/``) that the detections name by relative path; ``det`` and ``scene`` are the
    two documents (a fresh copy per test: edit them freely, but not the files)."""

    folder: Path
    det: dict
    scene: dict


@pytest.fixture(scope="session")
def _noisy_video(tmp_path_factory) -> VideoFiles:
    from vid2cad_fg.kit.synth.simulate import synth_video

    folder = tmp_path_factory.mktemp("noisy_video")
    det, scene = synth_video(folder, seed=4, n_objects=6, n_frames=30, profile="noisy")
    (folder / "detections.json").write_text(json.dumps(det))
    (folder / "scene.json").write_text(json.dumps(scene))
    return VideoFiles(folder, det, scene)


@pytest.fixture
def noisy_video(_noisy_video: VideoFiles) -> VideoFiles:
    """The session's noisy simulated video (seed 4, 6 objects with real CAD files, 30 frames,
    the ``noisy`` detector profile), shared by the CLI and pipeline tests."""
    return VideoFiles(_noisy_video.folder, copy.deepcopy(_noisy_video.det),
                      copy.deepcopy(_noisy_video.scene))
