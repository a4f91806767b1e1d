"""Shared assertions of the io tests."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import pytest

from vid2cad_fg.core.errors import InputError


@contextmanager
def raises_naming(file: str | Path, *words: str):
    """Expect a one-line InputError whose message names ``file`` and contains ``words``."""
    with pytest.raises(InputError) as info:
        yield info
    msg = str(info.value)
    assert str(file) in msg and "\n" not in msg, msg
    for word in words:
        assert word in msg, msg
