"""The official Scan2CAD benchmark script's rules, reimplemented (protocol ``scan2cad``).

Reproduces ``Routines/Script/EvaluateBenchmark.py`` of skanti/Scan2CAD (commit 99c8b956,
line numbers cited as ``EB:<line>``; docs/evaluation.md has the full table). The script reads
one CSV per scan, rows ``catid, id_cad, tx, ty, tz, qw, qx, qy, qz, sx, sy, sz`` in file order,
and counts a ground-truth model found when a row passes 0.20 m, 20 degrees and 20 % against it:

- translations are compared where the CAD point ``-center`` lands (``T R S C(-center)``,
  EB:135), not at the CAD origin; :func:`submission_rows` converts a prediction as a
  submission must;
- no scores: rows are taken in file order (EB:103);
- a row whose CAD is not among the scan's appearances is dropped, and each CAD counts at most
  its number of appearances, failed rows included (EB:110-118);
- a row is compared with the still-unmatched ground truth of the same synset in annotation
  order and takes the first that passes (EB:128-172);
- the symmetry is the predicted CAD's label (EB:121); ``inf`` is 36 sampled rotations
  (EB:151-154); the rotation error is ``2 acos |q_gt . q|`` with 0 when ``|dot| > 1`` (EB:42-51);
- scans without a CSV file are ignored (EB:66-75, EB:178).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.classes import CLASS_TO_SYNSET, benchmark_class, cad_key
from ..core.geometry import normalize_symmetry
from ..core.types import Scene
from ..io.export import SubmissionRow, centre_offset, gt_centres, submission_rows
from .scan2cad import EvalResult, ObjectRecord

SCRIPT_SYMMETRY_STEPS = {"rot2": 2, "rot4": 4, "inf": 36}
SCRIPT_THRESHOLDS = {"t": 0.2, "r_deg": 20.0, "s": 0.2}


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of two (4,) ``[w, x, y, z]`` quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def script_rotation_diff(q: np.ndarray, q_gt: np.ndarray, sym: str | None = "none") -> float:
    """Degrees between (4,) ``q`` and ``q_gt``, as both official scripts compute it.

    ``2 acos |q_gt . q|`` without normalising either (0 when the dot exceeds 1, the scripts'
    ``np.seterr(all='raise')`` + ``except``), minimised over ``q_gt * exp(y * 2 pi i / m)``
    with m = 2, 4 or 36 for ``rot2``, ``rot4``, ``inf``.
    """
    m = SCRIPT_SYMMETRY_STEPS.get(normalize_symmetry(sym) or "none", 1)
    q, q_gt = np.asarray(q, float), np.asarray(q_gt, float)
    return min(_angle(q, quat_mul(q_gt, _y_quat(2.0 * math.pi * i / m))) for i in range(m))


def _y_quat(angle: float) -> np.ndarray:
    """(4,) quaternion of a rotation by ``angle`` about +y (``quaternion.from_rotation_vector``)."""
    return np.array([math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0])


def _angle(q: np.ndarray, q00: np.ndarray) -> float:
    dot = abs(float(np.dot(q00, q)))
    return 0.0 if dot > 1.0 else math.degrees(2.0 * math.acos(dot))


@dataclass
class _GtModel:
    index: int
    catid: str
    cls: str
    t: np.ndarray
    q: np.ndarray
    s: np.ndarray


@dataclass
class _State:
    """What the script keeps across scans."""

    cad_info: dict = field(default_factory=dict)      # (catid, id) -> (sym,)  EB:85
    result: EvalResult = field(default_factory=EvalResult)


def _gt_models(gt: Scene) -> list[_GtModel]:
    """The scan's models in annotation order, translations in the centre convention."""
    out = []
    for i, obj in enumerate(gt.objects):
        key = cad_key(obj) or (CLASS_TO_SYNSET.get(benchmark_class(obj.cls), obj.cls), "")
        out.append(_GtModel(i, key[0], benchmark_class(obj.cls),
                            centre_offset(obj, obj.extra.get("center")),
                            np.asarray(obj.q, float), np.asarray(obj.s, float)))
    return out


def _passes(row: SubmissionRow, gt: _GtModel, sym: str) -> tuple[bool, tuple]:
    """EB:139-165: (passes, (m, degrees, fraction)); the scale is compared in percent."""
    t_err = float(np.linalg.norm(row.t - gt.t, ord=2))
    s_pct = 100.0 * abs(float(np.mean(row.s / gt.s)) - 1)
    r_err = script_rotation_diff(row.q, gt.q, sym)
    return t_err <= 0.2 and r_err <= 20 and s_pct <= 20, (t_err, r_err, s_pct / 100.0)


def appearances_of(gt: Scene) -> dict[str, int]:
    """``{"catid_idcad": count}`` of a scan, as ``scannet_cad_appearances.json`` holds it."""
    out: dict[str, int] = {}
    for obj in gt.objects:
        key = cad_key(obj)
        if key is not None:
            out[f"{key[0]}_{key[1]}"] = out.get(f"{key[0]}_{key[1]}", 0) + 1
    return out


def evaluate_rows(gt: Scene, rows: list[SubmissionRow], state: _State, name: str,
                  appearances: dict[str, int]) -> list[dict]:
    """Score one scan's rows into ``state.result``; returns each row's fate.

    ``gt`` objects must carry ``extra["center"]`` for the centre convention (0 otherwise).
    """
    models = _gt_models(gt)
    remaining: dict[str, list[_GtModel]] = {}
    for m in models:
        remaining.setdefault(m.catid, []).append(m)
    used: dict[str, int] = {}
    fates, errs, match = [], {}, {}
    for k, row in enumerate(rows):
        fates.append(_score_row(row, k, state, remaining, used, appearances, errs, match))
    _count(state.result, models, match, errs, name, rows)
    return fates


def _score_row(row, k, state, remaining, used, appearances, errs, match) -> dict:
    """One row of EB:103-172; returns ``{"pred_index", "status", "gt_index"}``."""
    key = f"{row.catid}_{row.id_cad}"
    fate = {"pred_index": row.index, "status": "unmatched", "gt_index": None}
    if used.get(key, 0) >= appearances.get(key, 0):
        fate["status"] = "dropped: CAD not in the scan" if key not in appearances \
            else "dropped: over the CAD's appearances"
        return fate
    used[key] = used.get(key, 0) + 1
    if (row.catid, row.id_cad) not in state.cad_info:
        fate["status"] = "dropped: CAD in no ground truth (the script raises KeyError, EB:120)"
        return fate
    sym = state.cad_info[row.catid, row.id_cad][0]
    cands = remaining.get(row.catid, [])
    for idx, gt in enumerate(cands):
        ok, errs[gt.index, k] = _passes(row, gt, sym)
        if ok:
            match[gt.index] = k
            del cands[idx]
            fate.update(status="matched", gt_index=gt.index)
            break
    return fate


def _count(result: EvalResult, models: list[_GtModel], match: dict, errs: dict, name: str,
           rows: list[SubmissionRow]) -> None:
    """Add one scan's counts and per-model records (EB:87-88, EB:169-170)."""
    for m in models:
        result.n_gt[m.cls] = result.n_gt.get(m.cls, 0) + 1
        result.n_correct[m.cls] = result.n_correct.get(m.cls, 0) + (m.index in match)
        k = match.get(m.index)
        if k is None:
            tried = [kk for (g, kk) in errs if g == m.index]
            k = min(tried, key=lambda kk: errs[m.index, kk][0]) if tried else None
        rec = ObjectRecord(m.index, m.cls, scene=name)
        if k is not None:
            rec.t_err, rec.r_err, rec.s_err = errs[m.index, k]
            rec.pred_index = rows[k].index if m.index in match else None
        result.objects.append(rec)


def evaluate_scan2cad(pairs: list[tuple[str, Scene, Scene | None]],
                      appearances: dict[str, dict[str, int]] | None = None) -> EvalResult:
    """The official script over many scans: ``pairs`` of (name, ground truth, prediction).

    A scan whose prediction is None is left out entirely (no CSV file). ``appearances`` is
    ``scannet_cad_appearances.json`` (``{scan: {"catid_id": n}}``); without it each scan's
    counts come from its ground truth. ``cad_info`` (symmetry per CAD) is shared across scans,
    the last annotation winning, as in the script (EB:85).
    """
    state = _State(result=EvalResult(protocol="scan2cad", thresholds=dict(SCRIPT_THRESHOLDS)))
    seen = [(n, g, p) for n, g, p in pairs if p is not None]
    for _, gt, _ in seen:
        for obj in gt.objects:
            key = cad_key(obj)
            if key is not None:
                state.cad_info[key] = (normalize_symmetry(obj.symmetry) or "none",)
    centres = gt_centres([g for _, g, _ in seen])
    for name, gt, pred in seen:
        _scan(state, name, gt, pred, centres, appearances)
    ignored = [n for n, _, p in pairs if p is None]
    if ignored:
        state.result.notes.append(f"{len(ignored)} scan(s) without a prediction are ignored, "
                                  f"as the script ignores scans without a CSV: "
                                  f"{', '.join(ignored[:5])}{' ...' if len(ignored) > 5 else ''}")
    return state.result


def _scan(state: _State, name: str, gt: Scene, pred: Scene, centres: dict,
          appearances: dict | None) -> None:
    rows, skipped = submission_rows(pred, centres)
    apps = appearances_of(gt)
    if appearances is not None:
        if name in appearances:
            apps = appearances[name]
        else:
            state.result.notes.append(f"{name}: not in the CAD appearances file (the script "
                                      f"raises KeyError, EB:110); counted from its ground truth")
    fates = evaluate_rows(gt, rows, state, name, apps)
    fates += [{"pred_index": j, "status": "dropped: no cad_id", "gt_index": None}
              for j in skipped]
    state.result.predictions += [{"scene": name, **f} for f in
                                 sorted(fates, key=lambda f: f["pred_index"])]


__all__ = ["SubmissionRow", "appearances_of", "cad_key", "centre_offset", "evaluate_rows",
           "evaluate_scan2cad", "gt_centres", "quat_mul", "script_rotation_diff",
           "submission_rows"]
