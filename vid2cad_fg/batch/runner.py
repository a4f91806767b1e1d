"""``run_batch``: skip what is up to date, dispatch the rest to an engine, write as results come.

Per video ``OUT/<name>/``: ``alignments.json`` (and ``detections.json`` for a scene folder),
each written atomically by the driver, then ``batch.json`` (see :mod:`.records`). A failed
video leaves no output there and an entry ``{name, input, error}`` in ``OUT/failures.json``,
which is rewritten after every failure and at the end (``[]`` when none failed).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from ..core.errors import Vid2CadError
from ..io import write_json_atomic
from .jobs import SCENE, Job, Plan
from .records import (
    clear_outputs,
    config_digest,
    input_digest,
    input_files,
    is_up_to_date,
    remove_stale_tmp,
    write_outputs,
)
from .work import BatchSettings, Outcome, error_line

ENGINES = ("local", "ray")
FAILURES_FILE = "failures.json"
OUTPUT_NAMES = ["alignments.json", "detections.json"]


@dataclass
class BatchReport:
    """What a batch did.

    Attributes:
        solved: names of the videos solved in this run.
        skipped: names of the videos whose outputs were up to date.
        failures: ``{name, input, error}`` of the videos that failed.
        outcomes: the workers' outcomes of this run (timings, peak memory).
        seconds: wall time of the whole run.
    """

    solved: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failures: list[dict] = field(default_factory=list)
    outcomes: list[Outcome] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def exit_status(self) -> int:
        """0 when every video succeeded (solved or up to date), 1 when some failed."""
        return 1 if self.failures else 0


def run_batch(plan: Plan, settings: BatchSettings, engine: str = "local", workers: int = 1,
              address: str | None = None, force: bool = False,
              progress: bool = False) -> BatchReport:
    """Bring ``settings.out_dir`` up to date with every video of ``plan``.

    Raises:
        Vid2CadError: an unknown engine, a bad configuration, Ray missing or unreachable.
        OutputError: an output cannot be written.
    """
    _check_engine(engine, address)
    start = time.perf_counter()
    cfg = settings.base_config()
    config_sha = config_digest(cfg)        # the model: in a scene folder's input hash
    report = BatchReport()
    remove_stale_tmp(settings.out_dir)
    for name, error in plan.missing:
        report.failures.append({"name": name, "input": None, "error": error})
    todo, hashes = _plan_work(plan.jobs, settings, cfg, config_sha, force, report, progress)
    bar = tqdm(total=len(todo), desc="batch", unit="video", disable=not progress)
    for outcome in _engine(engine, todo, settings, workers, address):
        job = hashes[outcome.name][0]
        _store(outcome, job, hashes[outcome.name][1], config_sha, settings, engine, report)
        bar.update()
        bar.set_postfix(failed=len(report.failures), refresh=False)
    bar.close()
    report.failures.sort(key=lambda f: f["name"])
    write_json_atomic(settings.out_dir / FAILURES_FILE, report.failures)
    report.seconds = time.perf_counter() - start
    return report


def _check_engine(engine: str, address: str | None) -> None:
    """Fail on an unknown engine, a missing Ray or an unreachable address before any work."""
    if engine not in ENGINES:
        raise Vid2CadError(f"unknown engine '{engine}' ({', '.join(ENGINES)})")
    if engine == "ray":
        from .ray_engine import check_reachable, import_ray

        import_ray()
        if address:
            check_reachable(address)


def _plan_work(jobs: list[Job], settings: BatchSettings, cfg: dict, config_sha: str,
               force: bool, report: BatchReport,
               progress: bool) -> tuple[list[Job], dict]:
    """The jobs to run and ``name -> (job, input hash)``; up-to-date ones go to ``skipped``,
    unhashable ones to ``failures``."""
    model = _scene_model(settings, cfg) if any(j.kind == SCENE for j in jobs) else None
    todo, hashes = [], {}
    for job in tqdm(jobs, desc="check", unit="video", disable=not progress, leave=False):
        folder = settings.out_dir / job.name
        remove_stale_tmp(folder)
        try:
            sha = input_digest(input_files(job, cfg, model))
        except Vid2CadError as exc:
            _fail(report, job, error_line(exc), settings)
            continue
        if not force and is_up_to_date(folder, sha, config_sha):
            report.skipped.append(job.name)
            continue
        todo.append(job)
        hashes[job.name] = (job, sha)
    return todo, hashes


def _scene_model(settings: BatchSettings, cfg: dict) -> Path:
    """The ONNX model a scene folder is detected with (part of its input hash)."""
    from ..detect.video_detector import default_model_path

    return Path(settings.model or cfg["detect"]["model"] or default_model_path()).resolve()


def _engine(engine: str, jobs: list[Job], settings: BatchSettings, workers: int,
            address: str | None) -> Iterator[Outcome]:
    if not jobs:
        return iter(())
    if engine == "ray":
        from .ray_engine import run_ray

        return run_ray(jobs, settings, workers, address)
    from .local import run_local

    return run_local(jobs, settings, workers)


def _store(outcome: Outcome, job: Job, input_sha: str, config_sha: str,
           settings: BatchSettings, engine: str, report: BatchReport) -> None:
    """Write a finished video's outputs and record, or its failure."""
    report.outcomes.append(outcome)
    if outcome.error is not None:
        _fail(report, job, outcome.error, settings)
        return
    record = {"name": job.name, "input": str(job.path), "input_sha256": input_sha,
              "config_sha256": config_sha, "engine": engine, "worker": outcome.worker,
              "seconds": round(outcome.seconds, 6),
              "peak_rss_mb": round(outcome.peak_rss_mb, 1)}
    write_outputs(settings.out_dir / job.name, outcome.docs, record)
    report.solved.append(job.name)


def _fail(report: BatchReport, job: Job, error: str, settings: BatchSettings) -> None:
    """Record a failure: the video's old outputs go (they no longer match its input)."""
    clear_outputs(settings.out_dir / job.name, OUTPUT_NAMES)
    report.failures.append({"name": job.name, "input": str(job.path), "error": error})
    write_json_atomic(settings.out_dir / FAILURES_FILE, report.failures)
