"""Evaluation of CAD alignments (Scan2CAD accuracy)."""

from .scan2cad import (
    BENCHMARK_CLASSES,
    SYNSET_TO_CLASS,
    EvalResult,
    ObjectRecord,
    aggregate,
    benchmark_class,
    evaluate,
    evaluate_dirs,
    greedy_match,
    object_errors,
    pair_errors,
)

__all__ = [
    "BENCHMARK_CLASSES",
    "SYNSET_TO_CLASS",
    "EvalResult",
    "ObjectRecord",
    "aggregate",
    "benchmark_class",
    "evaluate",
    "evaluate_dirs",
    "greedy_match",
    "object_errors",
    "pair_errors",
]
