"""Session setup: the on-disk CAD cache lives in a temporary folder, never in the home."""

from __future__ import annotations

import os
import shutil
import tempfile

_CACHE = tempfile.mkdtemp(prefix="vid2cad-fg-cad-cache-")


def pytest_configure(config) -> None:
    os.environ["VID2CAD_FG_CACHE"] = _CACHE     # inherited by the CLI subprocesses too


def pytest_unconfigure(config) -> None:
    shutil.rmtree(_CACHE, ignore_errors=True)
