"""The local engine: the videos of a batch in a pool of processes on this machine.

``workers == 1`` processes the videos one after another in the calling process (a video's
objects may then use their own pool, as ``solve`` does). More workers make a
``ProcessPoolExecutor``; each worker solves a video's objects in-process, so pools never nest.
Where processes fork, the solver is imported once before the pool starts, so the workers share
it instead of importing it each.
A worker watches its parent and exits when the driver is gone (``kill -9``), and a worker that
dies (a signal, the out-of-memory killer) fails the videos in flight instead of hanging the
batch; the pool is then started afresh for the rest.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace

from .jobs import Job
from .work import BatchSettings, Outcome, process_job, warm_up

PARENT_POLL_S = 0.5   # how often a worker checks that the driver is still alive
DIED = "worker process died (killed by a signal or out of memory) while this video was in flight"


def run_local(jobs: list[Job], settings: BatchSettings, workers: int) -> Iterator[Outcome]:
    """Outcomes of ``jobs``, in the order they finish (in order when ``workers == 1``)."""
    if workers <= 1:
        for job in jobs:
            yield process_job(job, settings)
        return
    settings = replace(settings, inprocess_objects=True)
    if _start_method() == "fork":
        warm_up()
    queue = list(reversed(jobs))
    while queue:
        yield from _pool_pass(queue, settings, min(workers, len(queue)))


def _pool_pass(queue: list[Job], settings: BatchSettings, workers: int) -> Iterable[Outcome]:
    """Run jobs popped from ``queue`` until it is empty or the pool breaks."""
    ctx = mp.get_context(_start_method())
    pending: dict[Future, Job] = {}
    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=watch_parent,
                             initargs=(os.getpid(),)) as pool:
        try:
            _fill(pool, pending, queue, settings, 2 * workers)
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield _result(fut, pending.pop(fut))
                _fill(pool, pending, queue, settings, 2 * workers)
        except BrokenProcessPool:
            for fut, job in pending.items():
                yield _result(fut, job)
        finally:
            for fut in pending:
                fut.cancel()


def _start_method() -> str:
    return "fork" if "fork" in mp.get_all_start_methods() else "spawn"


def _fill(pool: ProcessPoolExecutor, pending: dict[Future, Job], queue: list[Job],
          settings: BatchSettings, limit: int) -> None:
    """Submit jobs until ``limit`` are in flight; a job leaves ``queue`` once submitted."""
    while queue and len(pending) < limit:
        pending[pool.submit(process_job, queue[-1], settings)] = queue[-1]
        queue.pop()


def _result(fut: Future, job: Job) -> Outcome:
    try:
        return fut.result()
    except BrokenProcessPool:
        return Outcome(name=job.name, error=DIED)


def watch_parent(parent: int) -> None:
    """Pool initializer: exit this worker soon after process ``parent`` is gone."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="vid2cad-batch-parent-watch", daemon=True).start()
