"""The local engine: a pool of processes, robust to dead workers and a dead driver."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from dataclasses import replace

import pytest

from vid2cad_fg.batch import local
from vid2cad_fg.batch.jobs import discover
from vid2cad_fg.batch.work import BatchSettings, process_job

from ..waiting import wait_until
from .videos import assert_same_alignments, make_videos


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    return discover(make_videos(tmp_path_factory.mktemp("local"), 3, seed=20)).jobs


def test_two_workers_give_what_one_gives(jobs, tmp_path):
    settings = BatchSettings(out_dir=tmp_path)
    one = {o.name: o for o in local.run_local(jobs, settings, 1)}
    two = {o.name: o for o in local.run_local(jobs, settings, 2)}
    assert sorted(one) == sorted(two) == [j.name for j in jobs]
    for name, first in one.items():
        assert first.error is None and two[name].error is None
        assert_same_alignments(first.docs["alignments.json"], two[name].docs["alignments.json"])
    assert {o.worker for o in one.values()} == {f"{os.uname().nodename}:{os.getpid()}"}
    assert all(o.worker.split(":")[1] != str(os.getpid()) for o in two.values())


def _killer(job, settings):
    """A worker that dies on one video (as under the out-of-memory killer)."""
    if job.name == "v01":
        os.kill(os.getpid(), signal.SIGKILL)
    return process_job(job, settings)


def test_a_dead_worker_fails_its_videos_not_the_batch(jobs, tmp_path, monkeypatch):
    monkeypatch.setattr(local, "process_job", _killer)
    six = [replace(jobs[i % 3], name=f"v{i:02d}") for i in range(6)]   # 4 in flight at once
    outcomes = {o.name: o for o in local.run_local(six, BatchSettings(out_dir=tmp_path), 2)}
    assert sorted(outcomes) == [j.name for j in six]
    assert outcomes["v01"].error == local.DIED
    # v00, v02, v03 were in flight in the broken pool (failed, or solved before it broke);
    # v04 and v05 ran in a fresh pool
    assert all(outcomes[n].error in (None, local.DIED) for n in ("v00", "v02", "v03"))
    assert outcomes["v04"].error is None and outcomes["v05"].error is None


def test_a_worker_exits_when_its_driver_is_killed(tmp_path):
    script = textwrap.dedent("""
        import multiprocessing as mp, os, sys, time
        from vid2cad_fg.batch.local import watch_parent

        def child(parent):
            watch_parent(parent)
            time.sleep(3600)      # only the watcher ends it (the test waits for that)

        if __name__ == "__main__":
            p = mp.get_context("fork").Process(target=child, args=(os.getpid(),))
            p.start()
            print(p.pid, flush=True)
            os._exit(0)           # the driver dies without a word to its worker
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True)
    child = int(out.stdout.split()[0])
    wait_until(lambda: not _alive(child), "the orphaned worker exiting")
    assert not _alive(child)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:       # an exited child of init may linger as a zombie for a moment
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(") ")[1][0] != "Z"
    except OSError:
        return False
