"""Waiting for another process to do something, without timing it.

The tests that watch a batch driver or its workers wait for an event (files written, a
process gone). They assert the event, never how fast it came: :data:`HANG_GUARD_S` is only
there so that a hung process fails the test instead of blocking the suite, and it is far
above any wait on a busy machine. Speed is measured in ``tools/bench_batch.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

HANG_GUARD_S = 900.0
"""Seconds after which a wait is taken to be a hang (not a speed limit)."""


def wait_until(event: Callable[[], bool], what: str, stop: Callable[[], bool] = lambda: False,
               poll_s: float = 0.05) -> None:
    """Poll ``event()`` until it is true; fail the test if ``stop()`` becomes true first (the
    awaited process died) or after :data:`HANG_GUARD_S` (it hung)."""
    guard = time.monotonic() + HANG_GUARD_S
    while not event():
        if stop():
            pytest.fail(f"{what}: stopped before it happened")
        if time.monotonic() > guard:
            pytest.fail(f"{what}: hung (nothing after {HANG_GUARD_S:.0f} s)")
        time.sleep(poll_s)
