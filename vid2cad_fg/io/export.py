"""alignments.json -> the files the field's evaluators read (docs/evaluation.md, "Files out").

- Scan2CAD benchmark submission: one ``<id_scan>.csv`` per scan, no header, rows
  ``catid, id_cad, tx, ty, tz, qw, qx, qy, qz, sx, sy, sz`` in descending score, the
  translation where the CAD point ``-center`` lands (``EvaluateBenchmark.py`` reads the file
  order and compares translations in that convention).
- ROCA: ``raw_results.csv`` as its ``eval_csv`` reads it (``id_scan, objectCategory,
  alignedModelId, tx..sz, object_score``; CAD origin, synset as an integer), and a per-scene
  JSON ``{scene: [{id_cad, catid_cad, t, q, s, score}]}`` in the layout of the evaluation
  info file ROCA writes.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.classes import cad_key, roca_synset, score_order
from ..core.geometry import quat_to_matrix
from ..core.types import ObjectPose, Scene
from .json_io import write_json_atomic, write_text_atomic

ROCA_CSV_HEADER = ("id_scan", "objectCategory", "alignedModelId", "tx", "ty", "tz", "qw", "qx",
                   "qy", "qz", "sx", "sy", "sz", "object_score")


@dataclass
class ExportReport:
    """What was written and what was left out, for the caller to tell the user."""

    paths: list[Path] = field(default_factory=list)
    written: int = 0
    left_out: list[str] = field(default_factory=list)
    no_centre: int = 0


def centre_offset(obj: ObjectPose, center: np.ndarray | None) -> np.ndarray:
    """(3,) translation in the script's convention: where CAD point ``-center`` lands.

    ``t - R diag(s) center`` (EB:135, ``SE3.compose_mat4(t, q, s, -center)``); ``t`` itself
    when ``center`` is None.
    """
    t = np.asarray(obj.t, float)
    if center is None:
        return t.copy()
    return t - quat_to_matrix(obj.q) @ (np.asarray(obj.s, float) * np.asarray(center, float))


@dataclass
class SubmissionRow:
    """One CSV row of a submission: the CAD and its pose in the script's convention.

    ``index`` is the object's position in the alignments it came from.
    """

    catid: str
    id_cad: str
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray
    index: int | None = None

    def cells(self) -> list[str]:
        """The 12 CSV cells, floats in shortest round-trip form."""
        nums = [*self.t, *self.q, *self.s]
        return [self.catid, self.id_cad, *(repr(float(v)) for v in nums)]


def gt_centres(scenes: list[Scene]) -> dict[tuple[str, str], np.ndarray]:
    """``{(catid, id_cad): (3,) centre}`` from ground-truth objects' ``extra["center"]``."""
    out = {}
    for scene in scenes:
        for obj in scene.objects:
            key = cad_key(obj)
            if key is not None and "center" in obj.extra:
                out[key] = np.asarray(obj.extra["center"], float)
    return out


def submission_rows(pred: Scene, centres: dict | None = None) -> tuple[list[SubmissionRow], list[int]]:
    """Rows of ``pred`` as a submission writes them, and the indices of objects left out.

    Rows are in descending score (None = 0, ties in file order), because the script reads
    file order. The centre of each CAD is its ``extra["center"]`` or else ``centres[key]``
    (:func:`gt_centres`); without either the CAD origin is written. Objects without a
    ``cad_id`` cannot be submitted and are returned as left out.
    """
    rows, skipped = [], []
    for j in score_order(pred):
        obj = pred.objects[j]
        key = cad_key(obj)
        if key is None:
            skipped.append(j)
            continue
        centre = obj.extra.get("center", (centres or {}).get(key))
        rows.append(SubmissionRow(key[0], key[1], centre_offset(obj, centre),
                                  np.asarray(obj.q, float), np.asarray(obj.s, float), j))
    return rows, skipped


def scan2cad_csv_text(scene: Scene, centres: dict | None = None) -> tuple[str, ExportReport]:
    """The submission CSV of one scan and a report (objects without ``cad_id`` left out).

    ``centres`` maps ``(catid, id_cad)`` to the CAD's bounding-box centre (3,), used where an
    object has no ``center`` key; then the centre follows from the solver's ``box_centre``
    (:func:`centres_from_box_centres`); CADs with none of these are written at their origin
    (counted in ``no_centre``).
    """
    centres = {**centres_from_box_centres(scene), **(centres or {})}
    rows, skipped = submission_rows(scene, centres)
    rep = ExportReport(written=len(rows),
                       left_out=[f"objects[{j}]: no cad_id" for j in skipped])
    rep.no_centre = sum(1 for r in rows if "center" not in scene.objects[r.index].extra
                        and (r.catid, r.id_cad) not in (centres or {}))
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(r.cells() for r in rows)
    return buf.getvalue(), rep


def centres_from_box_centres(scene: Scene) -> dict[tuple[str, str], np.ndarray]:
    """``{(catid, id_cad): (3,) centre}`` in the CAD frame from alignments' ``box_centre``.

    ``vid2cad-fg solve`` writes ``box_centre`` = ``t + R diag(s) c``, the world position of the
    CAD's box centre ``c``, so ``c = diag(s)^-1 R^T (box_centre - t)``.
    """
    out = {}
    for obj in scene.objects:
        key, bc = cad_key(obj), obj.extra.get("box_centre")
        if key is None or not isinstance(bc, list) or len(bc) != 3:
            continue
        R = quat_to_matrix(obj.q)
        out[key] = (R.T @ (np.asarray(bc, float) - np.asarray(obj.t, float))) / np.asarray(
            obj.s, float)
    return out


def write_scan2cad_csv(path: str | Path, scene: Scene,
                       centres: dict | None = None) -> ExportReport:
    """Write :func:`scan2cad_csv_text` to ``path`` atomically."""
    text, rep = scan2cad_csv_text(scene, centres)
    rep.paths.append(write_text_atomic(path, text))
    return rep


def _roca_objects(scene: Scene, rep: ExportReport) -> list[dict]:
    """Objects ROCA can read: a taxonomy class and a ShapeNet ``synset/id`` CAD; by score."""
    out = []
    for j in score_order(scene):
        obj = scene.objects[j]
        key, syn = cad_key(obj), roca_synset(obj)
        if key is None or not key[0].isdigit() or syn is None:
            rep.left_out.append(f"objects[{j}]: needs a ShapeNet cad_id of one of ROCA's 9 "
                                f"classes (got class {obj.cls!r}, cad_id {obj.cad_id!r})")
            continue
        out.append({"id_cad": key[1], "catid_cad": int(syn),
                    "t": np.asarray(obj.t, float).tolist(), "q": np.asarray(obj.q, float).tolist(),
                    "s": np.asarray(obj.s, float).tolist(),
                    "score": 1.0 if obj.score is None else float(obj.score)})
    rep.written += len(out)
    return out


def write_roca_json(path: str | Path, scenes: dict[str, Scene]) -> ExportReport:
    """``{scene: [{id_cad, catid_cad, t, q, s, score}]}`` (world frame, CAD origin)."""
    rep = ExportReport()
    doc = {name: _roca_objects(scene, rep) for name, scene in scenes.items()}
    rep.paths.append(write_json_atomic(path, doc))
    return rep


def write_roca_csv(path: str | Path, scenes: dict[str, Scene]) -> ExportReport:
    """ROCA's ``raw_results.csv`` (header :data:`ROCA_CSV_HEADER`), scenes in name order."""
    rep = ExportReport()
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(ROCA_CSV_HEADER)
    for name in sorted(scenes):
        for o in _roca_objects(scenes[name], rep):
            writer.writerow([name, o["catid_cad"], o["id_cad"],
                             *(repr(v) for v in (*o["t"], *o["q"], *o["s"], o["score"]))])
    rep.paths.append(write_text_atomic(path, buf.getvalue()))
    return rep


__all__ = ["ROCA_CSV_HEADER", "ExportReport", "SubmissionRow", "centre_offset",
           "centres_from_box_centres", "gt_centres", "scan2cad_csv_text", "submission_rows",
           "write_roca_csv", "write_roca_json", "write_scan2cad_csv"]
