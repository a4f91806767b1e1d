"""Waiting for another process to do something, without timing it.

The tests that watch a batch driver or its workers wait for an event (files written, a
process gone). They assert the event, never how fast it came, and they keep no clock: a
process that never does what is awaited makes the test hang, which the CI job's own time
limit turns into a failure (no test asserts a wall-clock time; speed is measured in
``tools/bench_batch.py``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest


def wait_until(event: Callable[[], bool], what: str, stop: Callable[[], bool] = lambda: False,
               poll_s: float = 0.05) -> None:
    """Poll ``event()`` until it is true; fail the test if ``stop()`` becomes true first (the
    awaited process died)."""
    while not event():
        if stop():
            pytest.fail(f"{what}: stopped before it happened")
        time.sleep(poll_s)
