"""Calibrated marginal covariances of a solved object.

The noise models of the factors are set by term weights and Huber thresholds chosen for
accuracy, not by the detector's error, so the plain marginal covariance (``gtsam.Marginals``
of the robust graph) is off by a factor per term: about 30x too large in variance on the
simulator's ``noisy`` profile, and too small where a Huber kernel works in its linear (L1)
part, whose reweighted information overstates what the data say. Here each term ``g`` (ray,
rotation, box, scale: the per-frame factors of :mod:`.frame_terms`, linearised with the
Gaussian core of their noise models) gets Huber's variance factor of an M-estimate
(Huber 1981, Sec. 7.6)

    v_g = [sum_rows psi(e)^2 / sum_f r_f] / [mean_rows psi'(e)]^2,
    r_f = dof_f - tr(A_f C A_f^T) / v_g,       C = (sum_g sum_f A_f^T A_f / v_g)^-1,

with ``psi`` the solve's Huber influence (kink ``k``) of the whitened residuals ``e`` at the
solution, ``A_f`` a frame's whitened Jacobian and ``dof_f`` the residual directions its noise
takes (so ``r_f`` is the frame's redundancy); the factors are re-estimated until they settle.
In the quadratic part this is variance-component estimation (Förstner 1979); in the linear
part it is the median's ``1 / (4 f(0)^2)``. The covariance is ``C`` at the last factors.
Terms with a total redundancy below :data:`MIN_REDUNDANCY`, and the priors, keep ``v_g = 1``.
tests/graph/test_uncertainty.py measures the calibration.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import gtsam
import numpy as np

from .frame_terms import Term

MIN_REDUNDANCY = 2.0
"""Smallest summed redundancy (residual directions) a term needs to be rescaled."""
VARIANCE_FACTOR_RANGE = (1e-6, 1e6)
"""Bounds of a term's variance factor ``v_g``."""
ITERATIONS = 10
"""Most re-estimations of the variance factors (each redistributes the redundancy)."""
TOLERANCE = 0.01
"""... stopping when no factor changes by more than this fraction."""


def calibrated_covariance(terms: Sequence[Term], values: gtsam.Values,
                          keys: Sequence[int]) -> np.ndarray:
    """(d, d) joint marginal covariance of ``keys`` (d = their summed tangent dimensions, in
    the order given) of the graph of ``terms`` (Gaussian noise models: ``robust=False`` in
    :func:`.frame_terms.object_terms`) at the solution ``values``.

    Raises:
        RuntimeError: the information matrix is singular at ``values``.
    """
    blocks, layout = whitened_blocks([t.factor for t in terms], values)
    factors: dict[str, float] = {}
    for _ in range(ITERATIONS):
        C = _inverse(information(terms, blocks, factors))
        new = variance_factors(terms, blocks, C, factors)
        settled = all(abs(new[g] / factors.get(g, 1.0) - 1.0) < TOLERANCE for g in new)
        factors = new
        if settled:
            break
    idx = np.concatenate([layout[k] for k in keys])
    return _inverse(information(terms, blocks, factors))[np.ix_(idx, idx)]


def information(terms: Sequence[Term], blocks: list[tuple[np.ndarray, np.ndarray]],
                factors: dict[str, float]) -> np.ndarray:
    """(n, n) information matrix, each term's rows divided by its variance factor."""
    return sum(A.T @ A / factors.get(t.name, 1.0) for t, (A, _) in zip(terms, blocks))


def variance_factors(terms: Sequence[Term], blocks: list[tuple[np.ndarray, np.ndarray]],
                     C: np.ndarray, factors: dict[str, float] | None = None
                     ) -> dict[str, float]:
    """Term name -> ``v_g`` for the terms with degrees of freedom (see the module text),
    given the covariance ``C`` of the graph whose terms are divided by ``factors``."""
    factors = factors or {}
    psi2: dict[str, float] = defaultdict(float)
    inside: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    redundancy: dict[str, float] = defaultdict(float)
    for term, (A, b) in zip(terms, blocks):
        if term.dof <= 0:
            continue
        k = np.inf if term.kink is None else term.kink
        psi2[term.name] += float(np.sum(np.minimum(np.abs(b), k) ** 2))
        inside[term.name][0] += float(np.sum(np.abs(b) <= k))
        inside[term.name][1] += len(b)
        redundancy[term.name] += term.dof - float(np.einsum("ij,jk,ik->", A, C, A)) / \
            factors.get(term.name, 1.0)
    lo, hi = VARIANCE_FACTOR_RANGE
    out = {}
    for g, r in redundancy.items():
        if r < MIN_REDUNDANCY:
            continue
        share = max(inside[g][0], 1.0) / inside[g][1]     # mean psi'(e), at least 1 row
        out[g] = float(np.clip(psi2[g] / r / share**2, lo, hi))
    return out


def whitened_blocks(factors: Sequence[gtsam.NonlinearFactor], values: gtsam.Values
                    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict[int, np.ndarray]]:
    """Each factor's whitened (m_k, n) Jacobian over all n tangent coordinates and its (m_k,)
    whitened residual at ``values`` (``b = -e``), and the column indices of every key (in
    first-use order)."""
    zero = values.zeroVectors()
    raw, layout, n = [], {}, 0
    for factor in factors:
        lin = factor.linearize(values)
        A, b = lin.jacobian()
        keys = list(lin.keys())
        raw.append((keys, A, np.asarray(b, dtype=float)))
        for key in keys:
            if key not in layout:
                d = int(zero.at(key).shape[0])
                layout[key] = np.arange(n, n + d)
                n += d
    blocks = []
    for keys, A, b in raw:
        full = np.zeros((len(b), n))
        col = 0
        for key in keys:
            d = len(layout[key])
            full[:, layout[key]] = A[:, col:col + d]
            col += d
        blocks.append((full, b))
    return blocks, layout


def _inverse(H: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite (n, n) information matrix.

    Raises:
        RuntimeError: it is not positive definite.
    """
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        raise RuntimeError("information matrix not positive definite") from None
    Linv = np.linalg.inv(L)
    return Linv.T @ Linv
