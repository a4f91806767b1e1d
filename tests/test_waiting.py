"""The suite keeps no clock: waits end on events (tests/waiting.py), subprocesses get no
timeout, so a busy machine slows the suite down but never fails it."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from .waiting import wait_until

TESTS = Path(__file__).resolve().parent


def test_wait_until_returns_on_the_event_and_fails_when_the_process_stops():
    calls = iter([False, False, True])
    wait_until(lambda: next(calls), "the third poll", poll_s=0.0)
    with pytest.raises(pytest.fail.Exception, match="the event: stopped before it happened"):
        wait_until(lambda: False, "the event", stop=lambda: True, poll_s=0.0)


def test_no_test_gives_a_subprocess_a_wall_clock_limit():
    pattern = re.compile(r"subprocess\.(run|Popen|check_output|call)\((?:[^()]|\([^()]*\))*"
                         r"\btimeout=", re.DOTALL)
    waits = re.compile(r"\.(wait|communicate)\(timeout=")
    found = [p.name for p in TESTS.rglob("*.py")
             if pattern.search(p.read_text()) or waits.search(p.read_text())]
    assert found == []
