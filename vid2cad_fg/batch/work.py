"""One video of a batch, as a worker processes it: read, (detect,) solve; write nothing.

:func:`process_job` runs in a batch worker (a local process or a Ray task) and returns an
:class:`Outcome` holding the output documents; the driver writes them. Every error of the video
(bad input, solver failure, a bug) becomes the outcome's one-line ``error``, so one video never
stops the others.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..core.config import load_config
from ..io.json_io import dumps
from .jobs import CAD_LIST_FILE, DETECTIONS, Job


@dataclass(frozen=True)
class BatchSettings:
    """What every video of a batch shares (picklable: it travels to the workers).

    Attributes:
        out_dir: the batch's output folder, absolute (``OUT/<name>/`` per video).
        config: a YAML file over configs/default.yaml, absolute, or None.
        overrides: ``KEY=VALUE`` overrides, applied last.
        model: the ONNX detector for scene folders (None: ``detect.model`` or the shipped one).
        inprocess_objects: solve a video's objects in this process (``solver.workers = 1``)
            instead of a pool of their own: set inside batch workers, so pools do not nest.
            The written configuration keeps the user's ``solver.workers``; the objects are the
            same either way.
    """

    out_dir: Path
    config: Path | None = None
    overrides: tuple[str, ...] = ()
    model: Path | None = None
    inprocess_objects: bool = False

    def base_config(self, recommended: dict | None = None) -> dict:
        """The resolved configuration: defaults < ``recommended`` (a detector's
        ``solver_config``) < the config file < the overrides."""
        return load_config(self.config, list(self.overrides), base=recommended)


@dataclass
class Outcome:
    """What a worker returns for one video.

    Attributes:
        name: the video's name.
        docs: output file name -> JSON document (``alignments.json``, and
            ``detections.json`` for a scene folder); empty on failure.
        error: one line saying why the video failed, or None.
        seconds: wall time of the video in the worker.
        peak_rss_mb: the worker process's peak resident memory so far (MiB).
        worker: ``host:pid`` of the worker.
    """

    name: str
    docs: dict[str, dict] = field(default_factory=dict)
    error: str | None = None
    seconds: float = 0.0
    peak_rss_mb: float = 0.0
    worker: str = ""


HOLD_ENV = "VID2CAD_BATCH_TEST_HOLD"
"""Test hook: comma-separated video names that a worker never starts (it blocks until it is
killed), so that a test can kill a batch at a known point (tests/test_cli_batch.py)."""


def process_job(job: Job, settings: BatchSettings) -> Outcome:
    """Process one video; never raises for the video's own errors (see :class:`Outcome`)."""
    hold(job.name)
    start = time.perf_counter()
    try:
        docs, error = _documents(job, settings), None
    except Exception as exc:                       # noqa: BLE001 - one video never stops all
        docs, error = {}, error_line(exc)
    return Outcome(name=job.name, docs=docs, error=error, seconds=time.perf_counter() - start,
                   peak_rss_mb=peak_rss_mb(), worker=f"{os.uname().nodename}:{os.getpid()}")


def hold(name: str) -> None:
    """Block forever when video ``name`` is listed in ``$VID2CAD_BATCH_TEST_HOLD``
    (:data:`HOLD_ENV`); return at once otherwise."""
    if name in os.environ.get(HOLD_ENV, "").split(","):
        while True:
            time.sleep(1.0)


WARM_MODULES = ("vid2cad_fg.pipeline", "vid2cad_fg.associate.tracker", "vid2cad_fg.merge.verify",
                "vid2cad_fg.merge.reassign", "trimesh", "scipy.spatial")
"""What a solve imports on first use (about a second): imported once by a driver that forks
its workers, so that they share it."""


def warm_up() -> None:
    """Import :data:`WARM_MODULES` into this process."""
    import importlib

    for name in WARM_MODULES:
        importlib.import_module(name)


def error_line(exc: BaseException) -> str:
    """One line for ``failures.json``: the message of a known error, else its type too."""
    from ..core.errors import Vid2CadError

    text = (str(exc).strip().splitlines() or [""])[0]
    if isinstance(exc, Vid2CadError):
        return text or type(exc).__name__
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB (``ru_maxrss``: KiB on Linux, bytes on
    macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1 << 20) if sys.platform == "darwin" else rss / 1024


def _documents(job: Job, settings: BatchSettings) -> dict[str, dict]:
    if job.kind == DETECTIONS:
        from ..io import load_detections

        detections = load_detections(job.path)
        return {"alignments.json": _solve(detections, settings)}
    det_doc = scene_detections(job, settings)
    detections = _parse_scene_detections(det_doc, settings.out_dir / job.name, job.path)
    return {"detections.json": det_doc,
            "alignments.json": _solve(detections, settings)}


def _solve(detections, settings: BatchSettings) -> dict:
    """The alignments.json document, configured as ``vid2cad-fg solve`` configures it."""
    from ..pipeline import solve

    cfg = settings.base_config()
    if detections.solver_config:           # the detector's recommendation, under the user's
        cfg = settings.base_config(detections.solver_config)
    run_cfg = cfg
    if settings.inprocess_objects:
        run_cfg = {**cfg, "solver": {**cfg["solver"], "workers": 1}}
    doc = solve(detections, run_cfg).to_json()
    doc["config"]["solver"]["workers"] = cfg["solver"]["workers"]
    return doc


def scene_detections(job: Job, settings: BatchSettings) -> dict:
    """The detections.json document of a scene folder, as ``vid2cad-fg run`` writes it into
    ``OUT/<name>/``: image and CAD paths relative to that folder (plain JSON types)."""
    from ..detect.video_detector import detect_video

    out = settings.out_dir / job.name
    doc = detect_video(job.path, settings.base_config(), model=settings.model,
                       cad_models=_scene_cads(job.path, out))
    for frame in doc["frames"]:
        if "image" in frame and not Path(frame["image"]).is_absolute():
            frame["image"] = os.path.relpath(job.path / frame["image"], out)
    return json.loads(dumps(doc))


def _scene_cads(folder: Path, out: Path) -> list[dict] | None:
    """The scene's cad_models.json entries with paths made right from ``out``, or None."""
    from ..io.detections import relocated_cad_list

    file = folder / CAD_LIST_FILE
    return relocated_cad_list(file, out) if file.is_file() else None


def _parse_scene_detections(doc: dict, out: Path, scene: Path):
    """The detections ``run`` would solve: CAD paths relative to ``out`` that lie under the
    scene folder (its cad_models.json names them) or ``out``."""
    from ..io import parse_detections

    file = out / "detections.json"
    detections = parse_detections(doc, file=str(file), base_dir=out, cad_roots=[scene])
    detections.source = file
    return detections
