"""Shared fixtures of the simulator tests: generated videos are reused across a module."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.real_data import DATA

"""The real reference data (../shared/data); tests that need it skip without it."""


def need_data(*parts: str) -> Path:
    """Path below :data:`DATA`, or skip the test when it is absent."""
    path = DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real reference data not available: {path} is absent")
    return path


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """The procedural library written to a temporary folder."""
    from vid2cad_fg.kit.synth.models import procedural_library

    return procedural_library(tmp_path_factory.mktemp("lib"))
