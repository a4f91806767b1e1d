"""Evaluation of CAD alignments (Scan2CAD accuracy) under three protocols (docs/evaluation.md)."""

from .protocols import PROTOCOLS, evaluate_protocol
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
    "PROTOCOLS",
    "SYNSET_TO_CLASS",
    "EvalResult",
    "ObjectRecord",
    "aggregate",
    "benchmark_class",
    "evaluate",
    "evaluate_dirs",
    "evaluate_protocol",
    "greedy_match",
    "object_errors",
    "pair_errors",
]
