"""The declared range or choice set of every configuration key, and the keys a detector may
recommend.

One table, :data:`SCHEMA`, maps every key of ``configs/default.yaml`` (dotted: ``solver.workers``)
to a :class:`Spec`. :mod:`vid2cad_fg.core.config` checks every value against it wherever a value
enters: the packaged YAML, ``--config`` files, ``--set`` overrides and the ``solver_config`` a
detections.json or an ONNX model recommends. A recommendation may only touch the keys matched by
:data:`RECOMMENDABLE` (term weights, robust thresholds and gates): never the method, iteration
counts, workers or switches. A key added to default.yaml without an entry here fails the tests.

The ranges are physical or practical bounds, far wider than any tuned value, that keep the
solver finite and finishing: a robust threshold of 0 divides by zero, a negative weight or
damping never converges, ``1e7`` gradient steps or an infinite iteration cap never end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["RECOMMENDABLE", "SCHEMA", "Spec", "SpecError", "is_recommendable"]


class SpecError(ValueError):
    """A value breaks its spec; the message says what was expected, ``key`` (if set) which
    entry of a mapping value broke it."""

    def __init__(self, expected: str, key: str | None = None):
        super().__init__(expected)
        self.key = key


class Spec:
    """A value rule: :meth:`check` returns the value (normalised) or raises SpecError with
    what was expected."""

    def check(self, value: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Num(Spec):
    """A finite number in ``[lo, hi]`` (an integer-valued one when ``integer``)."""

    lo: float
    hi: float
    integer: bool = False

    def check(self, value: Any) -> Any:
        kind = "an integer" if self.integer else "a number"
        expected = f"{kind} in [{self.lo:g}, {self.hi:g}]"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(expected)
        try:
            v = float(value)
        except OverflowError:
            raise SpecError(expected) from None
        if not (math.isfinite(v) and self.lo <= v <= self.hi):
            raise SpecError(expected)
        if self.integer:
            if not v.is_integer():
                raise SpecError(expected)
            return int(v)
        return value


@dataclass(frozen=True)
class Choice(Spec):
    """One of a fixed set of strings."""

    values: tuple[str, ...]

    def check(self, value: Any) -> Any:
        if not isinstance(value, str) or value not in self.values:
            raise SpecError("one of " + ", ".join(self.values))
        return value


@dataclass(frozen=True)
class Flag(Spec):
    """true or false."""

    def check(self, value: Any) -> Any:
        if not isinstance(value, bool):
            raise SpecError("true or false")
        return value


@dataclass(frozen=True)
class Names(Spec):
    """A list of non-empty strings (at most ``max_len``; at least ``min_len``)."""

    min_len: int = 0
    max_len: int = 256

    def check(self, value: Any) -> Any:
        ok = isinstance(value, list) and self.min_len <= len(value) <= self.max_len
        if not ok or not all(isinstance(v, str) and v for v in value):
            raise SpecError(f"a list of {self.min_len}-{self.max_len} non-empty strings")
        return list(value)


@dataclass(frozen=True)
class OptionalPath(Spec):
    """null or a non-empty path string."""

    def check(self, value: Any) -> Any:
        if value is not None and not (isinstance(value, str) and value):
            raise SpecError("null or a path string")
        return value


@dataclass(frozen=True)
class ScaleTable(Spec):
    """A mapping class -> one positive scale or three, each in ``[lo, hi]``."""

    lo: float = 1e-3
    hi: float = 1e3

    def check(self, value: Any) -> Any:
        expected = (f"a mapping of class names to one positive scale or 3, in "
                    f"[{self.lo:g}, {self.hi:g}]")
        if not isinstance(value, dict) or len(value) > 256:
            raise SpecError(expected)
        number = Num(self.lo, self.hi)
        for cls, s in value.items():
            items = s if isinstance(s, list) else [s]
            if not isinstance(cls, str) or len(items) not in (1, 3):
                raise SpecError(expected, str(cls))
            for x in items:
                try:
                    number.check(x)
                except SpecError:
                    raise SpecError(expected, cls) from None
        return value


PROBABILITY = Num(0.0, 1.0)
WEIGHT = Num(0.0, 1e6)           # 0: the term off (graph.factors.base.MIN_WEIGHT)
ROBUST = Num(1e-6, 1e3)          # 0 is a GTSAM error; in each term's units
COUNT = Num(0, 1_000_000, integer=True)

SCHEMA: dict[str, Spec] = {
    "solver.method": Choice(("fg", "paper-gd", "single-frame", "single-frame-avg")),
    "solver.centre_term": Choice(("angular", "ray", "paper", "reprojection")),
    "solver.ray_ref_depth": Num(0.01, 1000.0),
    "solver.use_box_term": Flag(),
    "solver.use_scale_prior": Flag(),
    "solver.use_symmetry": Flag(),
    "solver.yaw_hypothesis_support": PROBABILITY,
    "solver.yaw_hypothesis_aspect": Num(1.0, 100.0),
    "solver.image_units": Choice(("normalized", "pixels")),
    "solver.max_iterations": Num(1, 10_000, integer=True),
    "solver.relative_error_tol": Num(0.0, 1.0),
    "solver.absolute_error_tol": Num(0.0, 1e3),
    "solver.lambda_initial": Num(1e-12, 1e6),
    "solver.min_depth": Num(1e-3, 10.0),
    "solver.near_clip": Num(1e-4, 10.0),
    "solver.workers": Num(0, 1024, integer=True),
    "solver.parallel_min_frames": Num(0, 1e9, integer=True),
    "solver.covariance": Flag(),
    **{f"weights.{k}": WEIGHT for k in ("t", "kappa", "R", "sb", "floor", "manhattan", "s")},
    **{f"robust.{k}": ROBUST for k in ("t", "kappa", "R", "sb", "s", "floor", "manhattan")},
    "cad.vertex_count": Num(6, 4096, integer=True),
    "modal.border_margin": Num(0.0, 1000.0),
    "degenerate.min_parallax_deg": Num(0.0, 90.0),
    "degenerate.min_baseline": Num(0.0, 100.0),
    "association.mode": Choice(("auto", "given")),
    "track.score_threshold": PROBABILITY,
    "track.min_iou": PROBABILITY,
    "track.max_centre_dist": Num(1e-3, 2.0),
    "track.max_gap": Num(0, 100_000, integer=True),
    "track.max_unseen": Num(0, 1_000_000, integer=True),
    "track.min_length": Num(1, 1_000_000, integer=True),
    "track.min_mean_score": PROBABILITY,
    "track.min_relative_score": PROBABILITY,
    "track.use_3d": Flag(),
    "track.class_switch": Flag(),
    "track.class_switch_cost": Num(0.0, 10.0),
    "track.class_switch_iou": PROBABILITY,
    "merge.enabled": Flag(),
    "merge.t": Num(0.0, 100.0),
    "merge.r_deg": Num(0.0, 180.0),
    "merge.s": Num(0.0, 100.0),
    "merge.min_detections": COUNT,
    "merge.short_min_score": Num(0.0, 10.0),
    "merge.verify": Flag(),
    "merge.verify_radius": Num(0.0, 100.0),
    "merge.verify_max_drop": Num(0.0, 2.0),      # above 1: every join passes
    "merge.reassign": Flag(),
    "merge.reassign_margin": Num(0.0, 2.0),      # above 1: no move
    "merge.reassign_max_drop": Num(0.0, 2.0),    # above 1: every move is kept
    "merge.priors_first": Flag(),
    "merge.warm_start": Flag(),
    "online.min_detections": Num(1, 1_000_000, integer=True),
    "online.relinearize_threshold": Num(1e-9, 10.0),
    "online.relinearize_skip": Num(1, 1000, integer=True),
    "online.merge": Flag(),
    "online.linearize_every": Num(1, 1000, integer=True),
    "online.max_new_per_frame": Num(1, 1_000_000, integer=True),
    "online.start_iterations": Num(1, 10_000, integer=True),
    "online.window": Num(1, 1_000_000, integer=True),
    "floor.enabled": Flag(),
    "floor.classes": Names(),
    "floor.tolerance": Num(0.0, 100.0),
    "floor.min_offset": Num(0.0, 100.0),
    "floor.relative_error_tol": Num(0.0, 1.0),
    "floor.min_objects": Num(1, 1_000_000, integer=True),
    "floor.max_up_deg": Num(0.0, 180.0),
    "floor.max_cost_increase": Num(0.0, 1e9),         # 1e9: always keep the prior
    "manhattan.enabled": Flag(),
    "manhattan.classes": Names(),
    "manhattan.min_objects": Num(1, 1_000_000, integer=True),
    "manhattan.min_coherence": PROBABILITY,
    "manhattan.tolerance_deg": Num(0.0, 45.0),
    "manhattan.min_offset_deg": Num(0.0, 45.0),
    "manhattan.max_cost_increase": Num(0.0, 1e9),
    "cameras.refine": Flag(),
    "cameras.model": Choice(("drift", "odometry")),
    **{f"cameras.{k}_rotation_deg": Num(1e-6, 180.0)
       for k in ("prior", "odometry", "walk", "jitter")},
    **{f"cameras.{k}_translation_m": Num(1e-6, 1e4)
       for k in ("prior", "odometry", "walk", "jitter")},
    "cameras.drift_rotation_deg": Num(0.0, 180.0),     # 0: the prior does not grow
    "cameras.drift_translation_m": Num(0.0, 1e4),
    "cameras.floor_sigma_m": Num(0.0, 1e4),         # 0: the floor height fixed
    "cameras.rounds": Num(1, 10, integer=True),
    "cameras.check_objects": Flag(),
    "cameras.min_improvement": Num(-1.0, 1.0),   # < 0: keep only objects whose cost rose
    "paper_gd.iterations": Num(1, 20_000, integer=True),   # ~5 s per object at the cap
    "paper_gd.learning_rate": Num(1e-9, 10.0),
    "single_frame.score_threshold": PROBABILITY,
    "single_frame.average_depth": Num(0.01, 1000.0),
    "single_frame.average_scale": ScaleTable(),
    "cad_vote.use_shape_code": Flag(),
    "detect.model": OptionalPath(),
    "detect.providers": Names(min_len=1, max_len=16),
    "detect.intra_op_threads": Num(0, 1024, integer=True),
    "detect.batch_size": Num(1, 1024, integer=True),
    "detect.score_threshold": PROBABILITY,
    "detect.nms_iou": PROBABILITY,
    "detect.max_detections": Num(1, 100_000, integer=True),
    "input.frames": Num(0, 100_000, integer=True),
    "input.every": Num(0, 100_000, integer=True),
    "input.strict_poses": Flag(),
    "input.match": Choice(("auto", "time", "order")),
    "input.time_offset": Num(-1e10, 1e10),          # seconds; Unix times reach ~2e9
    "input.time_tol": Num(0.0, 1e4),
}

RECOMMENDABLE: tuple[str, ...] = (
    "weights.*", "robust.*",
    "solver.yaw_hypothesis_support", "solver.yaw_hypothesis_aspect",
    "track.score_threshold", "track.min_iou", "track.max_centre_dist", "track.min_mean_score",
    "track.min_relative_score",
    "track.class_switch_cost", "track.class_switch_iou",
    "merge.t", "merge.r_deg", "merge.s", "merge.short_min_score", "merge.verify_radius",
    "merge.verify_max_drop", "merge.reassign_margin", "merge.reassign_max_drop",
    "modal.border_margin", "floor.tolerance", "manhattan.min_coherence",
    "manhattan.tolerance_deg", "single_frame.score_threshold",
    "detect.score_threshold", "detect.nms_iou",
)
"""Keys (``section.*``: all of a section) a detector's ``solver_config`` may set: weights and
thresholds, never the method, iteration counts, workers, switches or file paths."""


def is_recommendable(name: str) -> bool:
    """Whether the dotted key ``name`` is on the :data:`RECOMMENDABLE` allow-list."""
    section = name.split(".", 1)[0]
    return name in RECOMMENDABLE or f"{section}.*" in RECOMMENDABLE
