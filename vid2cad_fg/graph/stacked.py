"""One object's stacked terms evaluated at once in numpy: residuals, analytic Jacobians and
the Huber weights, with no Python call from gtsam per factor.

:func:`~.solve.add_object_factors` puts an object's terms into a graph as four stacked
``CustomFactor`` (centre ray, rotation, box, scale prior), each a Python callback that gtsam
calls per linearisation and per error evaluation. :class:`StackedTerms` holds the same terms
as constant arrays and evaluates them on the object's state (R, box centre, log s) directly:
the same pure residual functions of :mod:`.factors`, the same noise models
(:func:`~.factors.base.robust_noise`: sigmas and Huber kink per term) and the same
linearisation as gtsam's (``NoiseModelFactor::linearize``: ``b = -r``, whitened by the
sigmas, then each row scaled by ``sqrt(w)``, ``w = min(1, k / |e|)`` of its whitened residual
``e``: ``ReweightScheme.Scalar``). The cost is gtsam's too: per row ``e^2 / 2`` inside the
kink, ``k |e| - k^2 / 2`` beyond it.

Scope: constant cameras and a centre form that splits per frame (``angular``, ``ray``), no
floor or layout prior (:func:`supported`); the online mapper's summaries and start solves.
The batch solve keeps its graph (tests: equal to the graph's error and linearisation to
1e-9).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np

from ..core.rays import centre_rays
from .factors.base import MIN_WEIGHT, ObjectKeys
from .factors.box import box_mask, box_residual
from .factors.centre import angular_ray_residual, ray_residual
from .factors.rotation import rotation_residual
from .factors.scale import scale_residual
from .frame_terms import SPLIT_CENTRE_TERMS, symmetry_of, units_of
from .problem import ObjectProblem

DIM = 9
"""Tangent dimension of one object: rotation (3, CAD axes), box centre (3), log s (3)."""

# (R (3, 3), centre (3,), log s (3,), jacobians) -> r (m,), J (m, 9) (None without jacobians)
Evaluate = Callable[[np.ndarray, np.ndarray, np.ndarray, bool],
                    tuple[np.ndarray, np.ndarray | None]]


@dataclass(frozen=True)
class _Term:
    """One stacked term: its name, per-row sigmas (m,), Huber kink ``k`` (whitened units)
    and its evaluation."""

    name: str
    sigmas: np.ndarray
    k: float
    evaluate: Evaluate


def supported(problem: ObjectProblem, cfg: dict) -> bool:
    """Whether :class:`StackedTerms` holds every term ``add_object_factors`` would add for
    ``problem`` with constant cameras: a split centre form, no floor or layout prior."""
    return (cfg["solver"]["centre_term"] in SPLIT_CENTRE_TERMS and problem.floor is None
            and problem.layout is None)


class StackedTerms:
    """The enabled terms of one object (``problem``, constant cameras ``problem.T_cw``) in
    :func:`~.solve.add_object_factors`' order, evaluated in numpy.

    Args:
        problem: the object's detections (:func:`supported` must hold).
        cfg: resolved configuration (``solver``, ``weights``, ``robust``, ``modal``).
        rays: the (N, 3) centre-ray origins and unit directions of ``problem`` when known
            (else computed here).

    Raises:
        ValueError: a problem or configuration :func:`supported` refuses.
    """

    def __init__(self, problem: ObjectProblem, cfg: dict,
                 rays: tuple[np.ndarray, np.ndarray] | None = None):
        if not supported(problem, cfg):
            raise ValueError("stacked terms need a split centre term (angular, ray) and no "
                             "floor or layout prior")
        if rays is None:
            rays = centre_rays(problem.K, problem.T_cw, problem.centres)
        self.terms = [_centre_term(problem, cfg, rays)]
        if problem.has_rotation.any():
            self.terms.append(_rotation_term(problem, cfg))
        if cfg["solver"]["use_box_term"]:
            self.terms.append(_box_term(problem, cfg))
        if cfg["solver"]["use_scale_prior"] and problem.has_scale.any():
            self.terms.append(_scale_term(problem, cfg))

    @property
    def names(self) -> list[str]:
        """The terms' names (``t``, ``R``, ``sb``, ``s``), in order."""
        return [t.name for t in self.terms]

    def error(self, R: np.ndarray, centre: np.ndarray, log_s: np.ndarray) -> float:
        """The terms' summed robust cost at (3, 3) ``R``, (3,) ``centre``, (3,) ``log_s``
        (what ``graph.error`` gives for their factors)."""
        total = 0.0
        for term in self.terms:
            r, _ = term.evaluate(R, centre, log_s, False)
            total += _huber_cost(np.abs(r / term.sigmas), term.k)
        return total

    def whitened(self, R: np.ndarray, centre: np.ndarray,
                 log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The whitened, Huber-reweighted system ``(A (m, 9), b (m,))`` of all terms at the
        state, columns (rotation, centre, log s): the rows gtsam's linearisation of the
        terms' factors holds (its linear cost is ``|A x - b|^2 / 2``)."""
        As, bs = [], []
        for term in self.terms:
            r, J = term.evaluate(R, centre, log_s, True)
            e = r / term.sigmas
            w = np.sqrt(_huber_weight(np.abs(e), term.k))
            As.append((w / term.sigmas)[:, None] * J)
            bs.append(-w * e)
        return np.concatenate(As), np.concatenate(bs)

    def information(self, R: np.ndarray, centre: np.ndarray,
                    log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``G = A^T A`` (9, 9), ``g = A^T b`` (9,) and ``f = b^T b`` of :meth:`whitened`:
        the information form of the terms linearised at the state."""
        A, b = self.whitened(R, centre, log_s)
        return A.T @ A, A.T @ b, float(b @ b)

    def hessian_factor(self, keys: ObjectKeys, R: np.ndarray, centre: np.ndarray,
                       log_s: np.ndarray) -> gtsam.HessianFactor:
        """:meth:`information` as a ``HessianFactor`` on ``keys`` (rot, centre, logscale):
        ``HessianFactor(graph.linearize(values))`` of the terms' factors."""
        return information_factor(keys, *self.information(R, centre, log_s))


def information_factor(keys: ObjectKeys, G: np.ndarray, g: np.ndarray,
                       f: float) -> gtsam.HessianFactor:
    """A ``HessianFactor`` on the object's three keys from (9, 9) ``G``, (9,) ``g`` and
    ``f`` (error ``(f - 2 x^T g + x^T G x) / 2``; blocks in the order rot, centre,
    logscale)."""
    b = [slice(0, 3), slice(3, 6), slice(6, 9)]
    return gtsam.HessianFactor(keys.rot, keys.centre, keys.logscale,
                               G[b[0], b[0]], G[b[0], b[1]], G[b[0], b[2]], g[b[0]],
                               G[b[1], b[1]], G[b[1], b[2]], g[b[1]],
                               G[b[2], b[2]], g[b[2]], float(f))


def _huber_weight(a: np.ndarray, k: float) -> np.ndarray:
    """gtsam's Huber weight of whitened residual magnitudes ``a``: 1 within ``k``, else
    ``k / a``."""
    return np.where(a <= k, 1.0, k / np.maximum(a, k))


def _huber_cost(a: np.ndarray, k: float) -> float:
    """gtsam's Huber loss summed over whitened residual magnitudes ``a``."""
    return float(np.sum(np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)))


def _noise(weight: float, threshold: float, unit_scale: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-row sigmas and the kink of :func:`~.factors.base.robust_noise`."""
    weight = max(float(weight), MIN_WEIGHT)
    sigmas = np.sqrt(threshold / weight) * np.asarray(unit_scale, dtype=float)
    return sigmas, float(np.sqrt(weight * threshold))


def _columns(m: int, blocks: dict[int, np.ndarray]) -> np.ndarray:
    """(m, 9) Jacobian from (m, 3) blocks at column offsets 0 (rot), 3 (centre), 6 (log s)."""
    J = np.zeros((m, DIM))
    for col, block in blocks.items():
        J[:, col:col + 3] = block
    return J


def _centre_term(problem: ObjectProblem, cfg: dict,
                 rays: tuple[np.ndarray, np.ndarray]) -> _Term:
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    origins, dirs = rays
    min_depth, ref = float(sol["min_depth"]), float(sol["ray_ref_depth"])
    angular = sol["centre_term"] == "angular"

    def evaluate(R, centre, log_s, jac):
        if angular:
            r, J = angular_ray_residual(centre, origins, dirs, min_depth, ref)
        else:
            r, J = ray_residual(centre, origins, dirs, min_depth)
        return r, (_columns(len(r), {3: J}) if jac else None)

    sigmas, k = _noise(w["t"], rb["t"], np.ones(3 * problem.n))
    return _Term("t", sigmas, k, evaluate)


def _rotation_term(problem: ObjectProblem, cfg: dict) -> _Term:
    has = problem.has_rotation
    E_R, R_pred = problem.T_cw[has, :3, :3], problem.rotations[has]
    symmetry = symmetry_of(problem, cfg)

    def evaluate(R, centre, log_s, jac):
        r, J = rotation_residual(R, E_R, R_pred, symmetry)
        return r, (_columns(len(r), {0: J}) if jac else None)

    rows = (3 if symmetry == "inf" else 9) * len(R_pred)
    sigmas, k = _noise(cfg["weights"]["R"], cfg["robust"]["R"], np.ones(rows))
    return _Term("R", sigmas, k, evaluate)


def _box_term(problem: ObjectProblem, cfg: dict) -> _Term:
    sol = cfg["solver"]
    mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1], problem.box_kind,
                    cfg["modal"]["border_margin"])
    verts, K, T_cw, boxes = problem.verts, problem.K, problem.T_cw, problem.boxes
    near = float(sol["near_clip"])

    def evaluate(R, centre, log_s, jac):
        r, J = box_residual(R, centre, log_s, verts, K, T_cw, boxes, mask, near, jac)
        return r, (np.hstack(J) if jac else None)

    units = np.tile(units_of(problem, cfg), (1, 2)).reshape(-1)
    sigmas, k = _noise(cfg["weights"]["sb"], cfg["robust"]["sb"], units)
    return _Term("sb", sigmas, k, evaluate)


def _scale_term(problem: ObjectProblem, cfg: dict) -> _Term:
    s_pred = problem.scales[problem.has_scale]

    def evaluate(R, centre, log_s, jac):
        r, J = scale_residual(log_s, s_pred)
        return r, (_columns(len(r), {6: J}) if jac else None)

    sigmas, k = _noise(cfg["weights"]["s"], cfg["robust"]["s"], np.ones(3 * len(s_pred)))
    return _Term("s", sigmas, k, evaluate)
