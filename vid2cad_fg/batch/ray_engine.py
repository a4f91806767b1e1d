"""The Ray engine: one Ray task per video, on a local Ray or a cluster (``--address``).

Each task runs :func:`vid2cad_fg.batch.work.process_job` with one CPU and returns its
:class:`~vid2cad_fg.batch.work.Outcome`; the driver writes every output. Inputs travel by
path: the videos, their CAD files, the --config file and the ONNX model must be readable at the
same absolute paths on every node (a shared filesystem), and vid2cad-fg must be installed
on every node. The driver hashes the inputs it sees; the workers read the same files.

Without ``address`` a local Ray is started with ``num_cpus=workers`` and shut down at the end;
with one, the driver connects to that cluster (``auto``, ``HOST:PORT`` or ``ray://HOST:10001``)
and leaves it running. A task whose worker dies fails its video (no retry).
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Iterator
from dataclasses import replace

from ..core.errors import Vid2CadError
from .jobs import Job
from .work import BatchSettings, Outcome, process_job

IN_FLIGHT_PER_CPU = 2   # tasks submitted ahead per cluster CPU (bounded driver memory)
CONNECT_TIMEOUT_S = 10.0


def import_ray():
    """The ``ray`` module, or a one-line error saying how to install it."""
    try:
        import ray
    except ImportError:
        raise Vid2CadError("--engine ray needs Ray: pip install 'vid2cad-fg[ray]'") from None
    return ray


def run_ray(jobs: list[Job], settings: BatchSettings, workers: int,
            address: str | None = None) -> Iterator[Outcome]:
    """Outcomes of ``jobs`` in the order their tasks finish."""
    ray = import_ray()
    started = _connect(ray, workers, address)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(process_job)
        settings = replace(settings, inprocess_objects=True)
        limit = max(1, int(ray.cluster_resources().get("CPU", workers))) * IN_FLIGHT_PER_CPU
        yield from _run_tasks(ray, task, jobs, settings, limit)
    finally:
        if started:
            ray.shutdown()


def _connect(ray, workers: int, address: str | None) -> bool:
    """Connect to ``address`` or start a local Ray; True when this call started it."""
    if ray.is_initialized():
        return False
    kwargs = {"include_dashboard": False, "logging_level": logging.WARNING,
              "log_to_driver": False}
    if address:
        check_reachable(address)
    try:
        if address:
            ray.init(address=address, **kwargs)
        else:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")   # a local Ray phones no one
            ray.init(num_cpus=workers, **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        where = f"--address {address}" if address else "a local Ray"
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise Vid2CadError(f"{where}: cannot start or connect to Ray: {line}") from None
    return True


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """Fail fast on a ``HOST:PORT`` or ``ray://HOST:PORT`` nobody listens on (Ray itself
    retries for minutes); ``auto`` and other forms are left to Ray.

    Raises:
        Vid2CadError: the port cannot be reached within ``timeout`` seconds.
    """
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise Vid2CadError(f"--address {address}: cannot reach Ray there: "
                           f"{exc.strerror or exc}") from None


def _run_tasks(ray, task, jobs: list[Job], settings: BatchSettings,
               limit: int) -> Iterator[Outcome]:
    queue = list(reversed(jobs))
    pending: dict = {}
    while queue or pending:
        while queue and len(pending) < limit:
            job = queue.pop()
            pending[task.remote(job, settings)] = job
        done, _ = ray.wait(list(pending), num_returns=1)
        for ref in done:
            yield _result(ray, ref, pending.pop(ref))


def _result(ray, ref, job: Job) -> Outcome:
    try:
        return ray.get(ref)
    except ray.exceptions.RayError as exc:
        line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return Outcome(name=job.name, error=f"Ray task failed: {type(exc).__name__}: {line}")
