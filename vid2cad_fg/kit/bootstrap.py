"""How sure a benchmark comparison is: bootstrap intervals over videos.

A class average over a few dozen simulated videos moves by several points from one seed set
to the next (a class may have only nine objects), so a target such as "F >= 3x b5" is read
with an interval. Videos are resampled with replacement, the same resample for both rows
(paired), and the statistic is recomputed from the summed counts, the benchmark's way.
"""

from __future__ import annotations

import numpy as np

from ..eval.scan2cad import BENCHMARK_CLASSES, EvalResult

KINDS = ("ratio", "gap")


def video_counts(results: list[EvalResult]) -> list[list[list[int]]]:
    """Per video ``[n_correct, n_gt]`` over :data:`BENCHMARK_CLASSES` (plain JSON):
    shape (V, 2, K) as nested lists."""
    return [[[r.n_correct.get(c, 0) for c in BENCHMARK_CLASSES],
             [r.n_gt.get(c, 0) for c in BENCHMARK_CLASSES]] for r in results]


def class_averages(counts: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """(B,) class average of each resample: counts (V, 2, K), idx (B, V) video indices.

    Classes without ground truth in a resample are left out, as in
    :meth:`EvalResult.class_average`; nan where no class has any.
    """
    sums = counts[idx].sum(axis=1)                     # (B, 2, K)
    correct, gt = sums[:, 0].astype(float), sums[:, 1].astype(float)
    has = gt > 0
    acc = np.where(has, correct / np.maximum(gt, 1.0), 0.0)
    n = has.sum(axis=1)
    return np.where(n > 0, acc.sum(axis=1) / np.maximum(n, 1), np.nan)


def paired_interval(counts_a: list, counts_b: list, kind: str, level: float = 0.9,
                    n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """(low, high) bootstrap percentile interval of ``a / b`` (kind ``ratio``) or ``a - b``
    (``gap``, in class-average fractions) over the same videos ((V, 2, K) counts each)."""
    if kind not in KINDS:
        raise ValueError(f"unknown interval kind '{kind}' ({', '.join(KINDS)})")
    a, b = np.asarray(counts_a, dtype=int), np.asarray(counts_b, dtype=int)
    if a.shape != b.shape or a.ndim != 3 or len(a) == 0:
        raise ValueError(f"counts of one row per video expected, got {a.shape} and {b.shape}")
    idx = np.random.default_rng(seed).integers(0, len(a), size=(n_boot, len(a)))
    ca, cb = class_averages(a, idx), class_averages(b, idx)
    stat = ca / np.maximum(cb, 1e-9) if kind == "ratio" else ca - cb
    tail = 100 * (1 - level) / 2
    lo, hi = np.nanpercentile(stat, [tail, 100 - tail])
    return float(lo), float(hi)
