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

:class:`StackedBatch` evaluates the terms of several objects together (each term over the
frames of all of them, each frame at its own object's state), so that numpy's per-call cost
is paid once per batch, not once per object; its information equals each object's
:meth:`StackedTerms.information` to rounding.

Scope: constant cameras and a centre form that splits per frame (``angular``, ``ray``), no
floor or layout prior (:func:`supported`); the online mapper's summaries and its start solves
(:meth:`StackedTerms.linearised`: information and cost of one evaluation, for
vid2cad_fg/online/start.py's Levenberg-Marquardt).
The batch solve keeps its graph (tests: equal to the graph's error and linearisation to
1e-9).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import accumulate
from typing import NamedTuple

import gtsam
import numpy as np

from ..core.errors import SolverError
from ..core.geometry import symmetry_rotations
from ..core.rays import centre_rays
from .factors.base import MIN_WEIGHT, ObjectKeys
from .factors.box import box_mask
from .factors.centre import angular_ray_residual, ray_residual
from .factors.rotation import rotation_residual, rotation_rows, rows_per_frame
from .factors.scale import scale_residual
from .frame_terms import SPLIT_CENTRE_TERMS, symmetry_of, units_of
from .problem import ObjectProblem

DIM = 9
"""Tangent dimension of one object: rotation (3, CAD axes), box centre (3), log s (3)."""

# (R (3, 3), centre (3,), log s (3,), jacobians) -> r (m,), J (m, d) of the term's columns
# (None without jacobians)
Evaluate = Callable[[np.ndarray, np.ndarray, np.ndarray, bool],
                    tuple[np.ndarray, np.ndarray | None]]


@dataclass(frozen=True)
class _Term:
    """One stacked term: its name, rows, sigma (scalar, times ``unit`` (rows,) per row when
    given), Huber kink ``k`` (whitened units), its evaluation and the first of the state's
    columns its Jacobian covers."""

    name: str
    rows: int
    sigma: float
    unit: np.ndarray | None
    k: float
    evaluate: Evaluate
    col: int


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
                 rays: tuple[np.ndarray, np.ndarray] | None = None,
                 mask: np.ndarray | None = None):
        if not supported(problem, cfg):
            raise ValueError("stacked terms need a split centre term (angular, ray) and no "
                             "floor or layout prior")
        if rays is None:
            rays = centre_rays(problem.K, problem.T_cw, problem.centres)
        self.terms = [_centre_term(problem, cfg, rays)]
        if problem.has_rotation.any():
            self.terms.append(_rotation_term(problem, cfg))
        if cfg["solver"]["use_box_term"]:
            self.terms.append(_box_term(problem, cfg, mask))
        has_scale = problem.has_scale
        if cfg["solver"]["use_scale_prior"] and has_scale.any():
            self.terms.append(_scale_term(problem, cfg, has_scale))
        rows = [t.rows for t in self.terms]
        ends = np.cumsum(rows).tolist()
        self._spans = list(zip([0] + ends[:-1], ends))
        self._inv_sigma = np.repeat([1.0 / t.sigma for t in self.terms], rows)
        for t, (lo, hi) in zip(self.terms, self._spans):
            if t.unit is not None:
                self._inv_sigma[lo:hi] /= t.unit
        self._inv_var = self._inv_sigma**2
        self._kink = np.repeat([t.k for t in self.terms], rows)

    @property
    def names(self) -> list[str]:
        """The terms' names (``t``, ``R``, ``sb``, ``s``), in order."""
        return [t.name for t in self.terms]

    def rows(self, R: np.ndarray, centre: np.ndarray, log_s: np.ndarray,
             jacobians: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """All terms' residuals ``r`` (m,) at (3, 3) ``R``, (3,) ``centre``, (3,) ``log_s``,
        and (with ``jacobians``) their (m, 9) Jacobian (rotation, centre, log s).

        Raises:
            SolverError: a non-finite residual or Jacobian (as the factors' guard does).
        """
        m = len(self._kink)
        r, J = np.empty(m), (np.zeros((m, DIM)) if jacobians else None)
        for term, (lo, hi) in zip(self.terms, self._spans):
            r[lo:hi], Jt = term.evaluate(R, centre, log_s, jacobians)
            if jacobians:
                J[lo:hi, term.col:term.col + Jt.shape[1]] = Jt
        if not np.isfinite(r).all() or (jacobians and not np.isfinite(J).all()):
            raise SolverError("stacked terms: non-finite residual or Jacobian")
        return r, J

    def whitened_residuals(self, R: np.ndarray, centre: np.ndarray,
                           log_s: np.ndarray) -> np.ndarray:
        """(m,) the residuals over their sigmas, before the Huber weights."""
        return self.rows(R, centre, log_s, False)[0] * self._inv_sigma

    def error(self, R: np.ndarray, centre: np.ndarray, log_s: np.ndarray) -> float:
        """The terms' summed robust cost at the state (what ``graph.error`` gives for their
        factors)."""
        a = np.abs(self.rows(R, centre, log_s, False)[0]) * self._inv_sigma
        k = self._kink
        return float(np.sum(np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k)))

    def whitened(self, R: np.ndarray, centre: np.ndarray,
                 log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The whitened, Huber-reweighted system ``(A (m, 9), b (m,))`` of all terms at the
        state, columns (rotation, centre, log s): the rows gtsam's linearisation of the
        terms' factors holds (its linear cost is ``|A x - b|^2 / 2``)."""
        r, J = self.rows(R, centre, log_s)
        e = r * self._inv_sigma
        w = np.sqrt(self._weights(np.abs(e)))
        return J * (w * self._inv_sigma)[:, None], -w * e

    def information(self, R: np.ndarray, centre: np.ndarray,
                    log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``G = A^T A`` (9, 9), ``g = A^T b`` (9,) and ``f = b^T b`` of :meth:`whitened`:
        the information form of the terms linearised at the state, as ``J^T W J``,
        ``-J^T W r``, ``r^T W r`` (``W``: the rows' Huber weights over their variances),
        term by term over each term's own columns.

        Raises:
            SolverError: a non-finite residual or Jacobian.
        """
        m = len(self._kink)
        r, blocks = np.empty(m), []
        for term, (lo, hi) in zip(self.terms, self._spans):
            r[lo:hi], J = term.evaluate(R, centre, log_s, True)
            blocks.append(J)
        c = self._weights(np.abs(r) * self._inv_sigma) * self._inv_var
        G, g = np.zeros((DIM, DIM)), np.zeros(DIM)
        for term, (lo, hi), J in zip(self.terms, self._spans, blocks):
            cJ = J * c[lo:hi, None]
            cols = slice(term.col, term.col + J.shape[1])
            G[cols, cols] += J.T @ cJ
            g[cols] -= cJ.T @ r[lo:hi]
        if not (np.isfinite(r).all() and np.isfinite(G).all()):
            raise SolverError("stacked terms: non-finite residual or Jacobian")
        return G, g, float(c @ (r * r))

    def linearised(self, R: np.ndarray, centre: np.ndarray,
                   log_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """:meth:`information` ``(G (9, 9), g (9,), f)`` and the terms' robust cost at the
        state (:meth:`error`), from one evaluation of the terms (what a Levenberg-Marquardt
        trial needs: the cost decides the step, the information is the next linearisation).
        ``G`` is one product over all rows and columns (fewer numpy calls for the few rows of
        a start solve; equal to :meth:`information`'s to rounding).

        Raises:
            SolverError: a non-finite residual or Jacobian.
        """
        r, J = self.rows(R, centre, log_s)
        a, k = np.abs(r) * self._inv_sigma, self._kink
        c = self._weights(a) * self._inv_var
        cJ = J * c[:, None]
        cost = np.sum(np.where(a <= k, 0.5 * a * a, k * a - 0.5 * k * k))
        return J.T @ cJ, -(cJ.T @ r), float(c @ (r * r)), float(cost)

    def _weights(self, a: np.ndarray) -> np.ndarray:
        """gtsam's Huber weights of whitened residual magnitudes ``a`` (m,): 1 within the
        row's kink ``k``, else ``k / a``."""
        return np.minimum(1.0, self._kink / np.maximum(a, 1e-300))

    def hessian_factor(self, keys: ObjectKeys, R: np.ndarray, centre: np.ndarray,
                       log_s: np.ndarray) -> gtsam.HessianFactor:
        """:meth:`information` as a ``HessianFactor`` on ``keys`` (rot, centre, logscale):
        ``HessianFactor(graph.linearize(values))`` of the terms' factors."""
        return information_factor(keys, *self.information(R, centre, log_s))


# (R (n, 3, 3), centre (n, 3), log s (n, 3)) of the batch's objects -> r (F, rows),
# J (F, rows, cols) of the block's frames
BlockEvaluate = Callable[[np.ndarray, np.ndarray, np.ndarray],
                         tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class _Block:
    """One kind of term over the frames of several objects: the frames' objects ``owner``
    (F,), the rows' inverse sigmas (F, rows), the Huber kink, the evaluation and the first
    of the state's columns it covers."""

    owner: np.ndarray
    inv_sigma: np.ndarray
    k: float
    evaluate: BlockEvaluate
    col: int


class StackedBatch:
    """The stacked terms of several objects (each as :class:`StackedTerms` holds them, one
    shared configuration) evaluated together: each kind of term over the frames of all the
    objects in one numpy evaluation (the same per-frame expressions, each frame at its own
    object's state), the information then split per object by a segment sum. numpy's
    per-call cost is paid once per batch instead of once per object.

    Args:
        items: per object, its problem (:func:`supported` must hold), its (N, 3) centre-ray
            origins and unit directions, and its (N, 4) box mask.
        cfg: resolved configuration (``solver``, ``weights``, ``robust``, ``modal``).
        rows: per object, the detections ``lo:hi`` of its item that the batch holds (default:
            all), as if each item were sliced so.

    Raises:
        ValueError: a problem or configuration :func:`supported` refuses.
    """

    def __init__(self, items: list[tuple[ObjectProblem, tuple[np.ndarray, np.ndarray],
                                         np.ndarray]], cfg: dict,
                 rows: list[tuple[int, int]] | None = None):
        problems = [p for p, _, _ in items]
        if not all(supported(p, cfg) for p in problems):
            raise ValueError("stacked terms need a split centre term (angular, ray) and no "
                             "floor or layout prior")
        self.size = len(items)
        spans = [slice(*r) for r in rows] if rows is not None else [slice(0, p.n)
                                                                    for p in problems]
        counts = [len(range(p.n)[sl]) for p, sl in zip(problems, spans)]
        owner = np.repeat(np.arange(self.size), counts)
        cat = _concatenator(problems, spans)
        sol = cfg["solver"]
        rays = [(o[sl], d[sl]) for (_, (o, d), _), sl in zip(items, spans)]
        self._blocks = [_centre_block(cfg, owner, cat(rays=rays))]
        has = cat("has_rotation")
        if has.any():
            symmetry = [symmetry_of(p, cfg) for p in problems]
            for sym in dict.fromkeys(symmetry):
                frames = has & np.repeat([s == sym for s in symmetry], counts)
                if frames.any():
                    self._blocks.append(_rotation_block(cfg, owner, cat, frames, sym))
        if sol["use_box_term"]:
            masks = np.concatenate([m[sl] for (_, _, m), sl in zip(items, spans)])
            self._blocks.append(_box_block(cfg, problems, owner, cat, masks))
        has_scale = np.all(np.isfinite(cat("scales")), axis=1)
        if sol["use_scale_prior"] and has_scale.any():
            self._blocks.append(_scale_block(cfg, owner, cat, has_scale))
        self._index()

    def _index(self) -> None:
        """The rows of all blocks (block by block, frame-major) and their order by object
        (``_order``; ``_bounds``: each object's span of them), with their inverse sigmas and
        kinks in that order."""
        sizes = [b.inv_sigma.size for b in self._blocks]
        ends = list(accumulate(sizes))
        self._spans = list(zip([0] + ends[:-1], ends))
        owner = np.concatenate([b.owner.repeat(b.inv_sigma.shape[1]) for b in self._blocks])
        self._order = owner.argsort(kind="stable")
        self._bounds = [0, *accumulate(np.bincount(owner, minlength=self.size).tolist())]
        self._inv_sigma = np.concatenate([b.inv_sigma.reshape(-1)
                                          for b in self._blocks])[self._order]
        self._inv_var = self._inv_sigma**2
        self._kink = np.repeat([b.k for b in self._blocks], sizes)[self._order]

    def information(self, R: np.ndarray, centre: np.ndarray, log_s: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per object, :meth:`StackedTerms.information` at its state: ``G`` (n, 9, 9),
        ``g`` (n, 9), ``f`` (n,) from the (n, 3, 3) ``R``, (n, 3) ``centre`` and (n, 3)
        ``log_s`` of the batch's objects, in order.

        Raises:
            SolverError: a non-finite residual or Jacobian of any object.
        """
        A = np.zeros((self._spans[-1][1], DIM + 1))     # [J | r], block by block
        for block, (lo, hi) in zip(self._blocks, self._spans):
            r, J = block.evaluate(R, centre, log_s)
            A[lo:hi, DIM] = r.reshape(-1)
            A[lo:hi, block.col:block.col + J.shape[2]] = J.reshape(hi - lo, -1)
        A = A[self._order]                               # object by object
        a = np.abs(A[:, DIM]) * self._inv_sigma
        cA = A * (np.minimum(1.0, self._kink / np.maximum(a, 1e-300)) * self._inv_var)[:, None]
        b = self._bounds
        M = np.stack([cA[b[i]:b[i + 1]].T @ A[b[i]:b[i + 1]] for i in range(self.size)])
        if not (np.isfinite(A[:, DIM]).all() and np.isfinite(M).all()):
            raise SolverError("stacked terms: non-finite residual or Jacobian")
        return M[:, :DIM, :DIM], -M[:, :DIM, DIM], M[:, DIM, DIM]


def _concatenator(problems: list[ObjectProblem], spans: list[slice]):
    """``cat(name)``: the problems' per-frame field ``name`` (each its ``spans`` rows)
    concatenated in frame order, each field once; ``cat(rays=[(origins, dirs), ...])``: the
    rays so."""
    done: dict[str, np.ndarray] = {}

    def cat(name: str | None = None, rays: list | None = None):
        if rays is not None:
            return np.concatenate([o for o, _ in rays]), np.concatenate([d for _, d in rays])
        if name not in done:
            done[name] = np.concatenate([getattr(p, name)[sl]
                                         for p, sl in zip(problems, spans)])
        return done[name]

    return cat


def _centre_block(cfg: dict, owner: np.ndarray,
                  rays: tuple[np.ndarray, np.ndarray]) -> _Block:
    sol, w, rb = cfg["solver"], cfg["weights"], cfg["robust"]
    origins, dirs = rays
    min_depth, ref = float(sol["min_depth"]), float(sol["ray_ref_depth"])
    angular = sol["centre_term"] == "angular"
    f = len(owner)

    def evaluate(R, centre, log_s):
        t = centre[owner]
        if angular:
            r, J = angular_ray_residual(t, origins, dirs, min_depth, ref)
        else:
            r, J = ray_residual(t, origins, dirs, min_depth)
        return r.reshape(f, 3), J.reshape(f, 3, 3)

    sigma, k = _noise(w["t"], rb["t"])
    return _Block(owner, np.full((f, 3), 1.0 / sigma), k, evaluate, 3)


def _rotation_block(cfg: dict, owner: np.ndarray, cat,
                    frames: np.ndarray, symmetry: str) -> _Block:
    E_R, R_pred = cat("T_cw")[frames, :3, :3], cat("rotations")[frames]
    owner = owner[frames]
    f, rows = len(owner), rows_per_frame(symmetry)
    single = symmetry != "inf" and len(symmetry_rotations(symmetry)) == 1

    def evaluate(R, centre, log_s):
        B = E_R @ R[owner]
        if single:                  # rotation_rows with its one copy, the identity
            return _identity_rows(B, R_pred, f)
        r, J = rotation_rows(B, R_pred, symmetry)
        return r.reshape(f, rows), J.reshape(f, rows, 3)

    sigma, k = _noise(cfg["weights"]["R"], cfg["robust"]["R"])
    return _Block(owner, np.full((f, rows), 1.0 / sigma), k, evaluate, 0)


def _identity_rows(B: np.ndarray, R_pred: np.ndarray,
                   f: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~.factors.rotation.rotation_rows` of the (f, 3, 3) products ``B`` for a symmetry
    whose only copy is the identity ``S`` (``none``), as (f, 9) rows and (f, 9, 3) Jacobians,
    without the search for the closest copy. The same values: ``B S = B``, and row block j
    of the Jacobian, ``-B [e_j]x``, has the columns ``-B (e_j x e_k)``: a column of ``B``, its
    negative or zero (products with entries 0 and +-1 are exact in any order)."""
    r = np.swapaxes(B - R_pred, 1, 2)
    J, nB = np.zeros((f, 3, 3, 3)), -B
    J[:, 0, :, 1], J[:, 0, :, 2] = nB[:, :, 2], B[:, :, 1]
    J[:, 1, :, 0], J[:, 1, :, 2] = B[:, :, 2], nB[:, :, 0]
    J[:, 2, :, 0], J[:, 2, :, 1] = nB[:, :, 1], B[:, :, 0]
    return r.reshape(f, 9), J.reshape(f, 9, 3)


def _box_block(cfg: dict, problems: list[ObjectProblem],
               owner: np.ndarray, cat, masks: np.ndarray) -> _Block:
    """The box term of the batch's objects, their vertex sets padded to one length by
    repeats of their first vertex (which never win an extreme over it: ties go to the
    first)."""
    verts = _padded([p.verts for p in problems])                # (n, M, 3)
    K, T_cw, boxes = cat("K"), cat("T_cw"), cat("boxes")
    E_T, t_cw = T_cw[:, :3, :3].transpose(0, 2, 1), T_cw[:, None, :3, 3]
    near, f = float(cfg["solver"]["near_clip"]), len(owner)
    consts = _intrinsics(K)                                         # the same every call

    def evaluate(R, centre, log_s):
        sv = verts * np.exp(log_s)[:, None, :]                     # (n, M, 3)
        X = centre[:, None, :] + sv @ R.transpose(0, 2, 1)
        P = X[owner] @ E_T + t_cw                                   # (F, M, 3)
        r, J = _box_sides(R[owner], sv, P, K, T_cw, boxes, masks, near, True, owner, consts)
        return r.reshape(f, 4), J.reshape(f, 4, DIM)

    sigma, k = _noise(cfg["weights"]["sb"], cfg["robust"]["sb"])
    inv_sigma = np.full((f, 4), 1.0 / sigma)
    if cfg["solver"]["image_units"] != "pixels":
        units = cfg["solver"]["image_units"]
        if units != "normalized":
            raise SolverError(f"unknown solver.image_units '{units}' (pixels or normalized)")
        inv_sigma = inv_sigma / np.tile(cat("size").astype(float), (1, 2))
    return _Block(owner, inv_sigma, k, evaluate, 0)


def _padded(verts: list[np.ndarray]) -> np.ndarray:
    """(n, M, 3) the (M_i, 3) vertex sets, each padded to the longest with its first."""
    m = max(len(v) for v in verts)
    return np.stack([v if len(v) == m else np.concatenate([v, np.repeat(v[:1], m - len(v), 0)])
                     for v in verts])


def _scale_block(cfg: dict, owner: np.ndarray, cat,
                      frames: np.ndarray) -> _Block:
    s_pred, owner = cat("scales")[frames], owner[frames]
    f = len(owner)

    def evaluate(R, centre, log_s):
        s = np.exp(log_s)[owner]                                    # (F, 3)
        return s - s_pred, s[:, :, None] * np.eye(3)

    sigma, k = _noise(cfg["weights"]["s"], cfg["robust"]["s"])
    return _Block(owner, np.full((f, 3), 1.0 / sigma), k, evaluate, 6)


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


def _noise(weight: float, threshold: float) -> tuple[float, float]:
    """The sigma (before any per-row unit scale) and the kink of
    :func:`~.factors.base.robust_noise`."""
    weight = max(float(weight), MIN_WEIGHT)
    return float(np.sqrt(threshold / weight)), float(np.sqrt(weight * threshold))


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
        return r, J

    return _Term("t", 3 * problem.n, *_unit(_noise(w["t"], rb["t"])), evaluate, 3)


def _rotation_term(problem: ObjectProblem, cfg: dict) -> _Term:
    has = problem.has_rotation
    E_R, R_pred = problem.T_cw[has, :3, :3], problem.rotations[has]
    symmetry = symmetry_of(problem, cfg)

    def evaluate(R, centre, log_s, jac):
        r, J = rotation_residual(R, E_R, R_pred, symmetry)
        return r, J

    rows = (3 if symmetry == "inf" else 9) * len(R_pred)
    noise = _unit(_noise(cfg["weights"]["R"], cfg["robust"]["R"]))
    return _Term("R", rows, *noise, evaluate, 0)


def _box_term(problem: ObjectProblem, cfg: dict, mask: np.ndarray | None) -> _Term:
    sol = cfg["solver"]
    if mask is None:
        mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1],
                        problem.box_kind, cfg["modal"]["border_margin"])
    verts, K, T_cw, boxes = problem.verts, problem.K, problem.T_cw, problem.boxes
    near = float(sol["near_clip"])

    def evaluate(R, centre, log_s, jac):
        return box_rows(R, centre, log_s, verts, K, T_cw, boxes, mask, near, jac)

    sigma, k = _noise(cfg["weights"]["sb"], cfg["robust"]["sb"])
    units = None
    if cfg["solver"]["image_units"] != "pixels":
        units = np.tile(units_of(problem, cfg), (1, 2)).reshape(-1)
    return _Term("sb", 4 * problem.n, sigma, units, k, evaluate, 0)


def box_rows(R: np.ndarray, t: np.ndarray, log_s: np.ndarray, verts: np.ndarray,
             K: np.ndarray, T_cw: np.ndarray, boxes: np.ndarray, mask: np.ndarray,
             near: float, jacobians: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`~.factors.box.box_residual` (same arguments) with its three Jacobians as one
    (4N, 9) array (rotation, centre, log s), in fewer numpy calls: the sides' derivative
    ``D`` (N, 4, 3) once, ``J_t = D E_R``, ``J_rot = -(D E_R R) [sv]x = sv x (D E_R R)``,
    ``J_s = (D E_R R) * sv`` (``sv`` the extreme vertices, scaled). The residual and the
    extreme vertices are computed as there (the same expressions: ties break alike)."""
    sv = verts * np.exp(log_s)                                  # (M, 3)
    P = (t + sv @ R.T) @ T_cw[:, :3, :3].transpose(0, 2, 1) + T_cw[:, None, :3, 3]  # (N, M, 3)
    return _box_sides(R, sv, P, K, T_cw, boxes, mask, near, jacobians)


class _Intrinsics(NamedTuple):
    """What :func:`_box_sides` takes of (N, 3, 3) intrinsics ``K``: the entries as (N, 1)
    columns, ``skew`` the (N, 1) column of ``K[0, 1]`` (None when every skew is zero), the (N, 4) coefficients ``a``, ``b``
    of each side's derivative, and the (N, 1) row numbers."""

    fx: np.ndarray
    skew: np.ndarray | None
    cx: np.ndarray
    fy: np.ndarray
    cy: np.ndarray
    a: np.ndarray
    b: np.ndarray
    rows: np.ndarray


def _intrinsics(K: np.ndarray) -> _Intrinsics:
    """:class:`_Intrinsics` of (N, 3, 3) ``K``."""
    fx, kxy, fy = K[:, None, 0, 0], K[:, None, 0, 1], K[:, None, 1, 1]
    return _Intrinsics(fx, kxy if kxy.any() else None, K[:, None, 0, 2], fy, K[:, None, 1, 2],
                       np.where(_EVEN, fx, 0.0), np.where(_EVEN, kxy, fy),
                       np.arange(len(K))[:, None])


def _box_sides(R: np.ndarray, sv: np.ndarray, P: np.ndarray, K: np.ndarray,
               T_cw: np.ndarray, boxes: np.ndarray, mask: np.ndarray, near: float,
               jacobians: bool, owner: np.ndarray | None = None,
               consts: _Intrinsics | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`box_rows` from the (N, M, 3) camera points ``P`` of the scaled vertices ``sv``
    ((M, 3); with ``owner`` (N,), (n, M, 3) of n objects, frame i's those of ``owner[i]``)
    and ``R`` ((3, 3), or (N, 3, 3) per frame); ``consts``: :func:`_intrinsics` of ``K``
    when known. Without skew (``K[0, 1]`` zero) the skew product is left out of ``u``: it
    adds a zero, which changes no finite sum."""
    n = len(K)
    k = _intrinsics(K) if consts is None else consts
    z = np.maximum(P[..., 2], near)
    u = k.fx * P[..., 0] if k.skew is None else k.fx * P[..., 0] + k.skew * P[..., 1]
    u = u / z + k.cx
    v = (k.fy * P[..., 1]) / z + k.cy
    idx = np.stack([u.argmin(1), v.argmin(1), u.argmax(1), v.argmax(1)], axis=1)  # (N, 4)
    rows = k.rows
    side = np.where(_EVEN, u[rows, idx], v[rows, idx])
    r = ((side - boxes) * mask).reshape(-1)
    if not jacobians:
        return r, None
    Pe = P[rows, idx]                                           # (N, 4, 3) extreme points
    zc = np.maximum(Pe[..., 2], near)
    a, b = k.a, k.b
    D = np.empty((n, 4, 3))
    D[..., 0], D[..., 1] = a / zc, b / zc
    D[..., 2] = np.where(Pe[..., 2] > near, -(a * Pe[..., 0] + b * Pe[..., 1]) / zc**2, 0.0)
    D *= mask[..., None]
    J_t = D @ T_cw[:, :3, :3]                                   # (N, 4, 3)
    Q = J_t @ R
    svi = sv[idx] if owner is None else sv[owner[:, None], idx]  # (N, 4, 3)
    J = np.empty((n, 4, DIM))
    J[..., 0] = svi[..., 1] * Q[..., 2] - svi[..., 2] * Q[..., 1]     # sv x Q
    J[..., 1] = svi[..., 2] * Q[..., 0] - svi[..., 0] * Q[..., 2]
    J[..., 2] = svi[..., 0] * Q[..., 1] - svi[..., 1] * Q[..., 0]
    J[..., 3:6], J[..., 6:9] = J_t, Q * svi
    return r, J.reshape(4 * n, DIM)


_EVEN = np.arange(4) % 2 == 0       # the sides x0, x1 (u); y0, y1 are v


def _scale_term(problem: ObjectProblem, cfg: dict, has_scale: np.ndarray) -> _Term:
    s_pred = problem.scales[has_scale]

    def evaluate(R, centre, log_s, jac):
        r, J = scale_residual(log_s, s_pred)
        return r, J

    noise = _unit(_noise(cfg["weights"]["s"], cfg["robust"]["s"]))
    return _Term("s", 3 * len(s_pred), *noise, evaluate, 6)


def _unit(noise: tuple[float, float]) -> tuple[float, None, float]:
    """(sigma, no per-row unit scale, kink)."""
    return noise[0], None, noise[1]
