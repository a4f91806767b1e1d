"""Bootstrap intervals of the bench's comparisons, against exact counts."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.eval.scan2cad import BENCHMARK_CLASSES, EvalResult, aggregate
from vid2cad_fg.kit.bootstrap import class_averages, paired_interval, video_counts


def _result(correct: dict, gt: dict) -> EvalResult:
    return EvalResult(n_gt=dict(gt), n_correct=dict(correct))


def _videos(rng: np.random.Generator, n: int, p: float) -> list[EvalResult]:
    """n videos of 1-3 chairs and 0-2 sofas, each object right with probability p."""
    out = []
    for _ in range(n):
        gt = {"chair": int(rng.integers(1, 4)), "sofa": int(rng.integers(0, 3))}
        out.append(_result({c: int(rng.binomial(k, p)) for c, k in gt.items()}, gt))
    return out


def test_counts_and_the_identity_resample_match_the_benchmark_average():
    results = _videos(np.random.default_rng(1), 12, 0.6)
    counts = np.asarray(video_counts(results))
    assert counts.shape == (12, 2, len(BENCHMARK_CLASSES))
    k = BENCHMARK_CLASSES.index("chair")
    assert counts[3, 1, k] == results[3].n_gt["chair"]
    whole = class_averages(counts, np.arange(12)[None])[0]
    assert whole == pytest.approx(aggregate(results).class_average())
    # a resample holding one video only: that video's own class average
    assert class_averages(counts, np.full((1, 12), 5))[0] == pytest.approx(
        results[5].class_average())


def test_a_row_against_itself_has_a_zero_gap_and_unit_ratio():
    counts = video_counts(_videos(np.random.default_rng(2), 20, 0.5))
    assert paired_interval(counts, counts, "gap") == pytest.approx((0.0, 0.0))
    assert paired_interval(counts, counts, "ratio") == pytest.approx((1.0, 1.0))


def test_interval_holds_the_estimate_and_shrinks_with_more_videos():
    rng = np.random.default_rng(3)
    widths = []
    for n in (15, 240):
        a, b = _videos(rng, n, 0.7), _videos(rng, n, 0.3)
        ca, cb = video_counts(a), video_counts(b)
        lo, hi = paired_interval(ca, cb, "gap")
        gap = aggregate(a).class_average() - aggregate(b).class_average()
        assert lo <= gap <= hi
        rlo, rhi = paired_interval(ca, cb, "ratio")
        assert rlo <= aggregate(a).class_average() / aggregate(b).class_average() <= rhi
        widths.append(hi - lo)
    assert widths[1] < 0.5 * widths[0]
    assert 0.25 < 0.5 * (lo + hi) < 0.55         # 240 videos: near the true 0.4 gap


def test_bad_input_is_named():
    counts = video_counts(_videos(np.random.default_rng(4), 3, 0.5))
    with pytest.raises(ValueError, match="kind"):
        paired_interval(counts, counts, "speed")
    with pytest.raises(ValueError, match="per video"):
        paired_interval(counts, counts[:2], "gap")
