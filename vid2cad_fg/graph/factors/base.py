"""Shared machinery of the custom factors: keys, robust noise, the GTSAM adapter.

A factor in this package is a pure residual function ``(numpy inputs) -> (r, [J_k])`` plus
the adapter below. GTSAM 4.3 crashes the process on a Jacobian of the wrong shape and returns
the initial values silently on a NaN residual, so :func:`custom_factor` checks both in one place
and raises :class:`~vid2cad_fg.errors.SolverError` instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np

from ...core.errors import SolverError

ROT = gtsam.symbol("r", 0)      # Rot3: CAD -> world rotation R
CENTRE = gtsam.symbol("t", 0)   # Point3: world position of the object's box centre
LOGSCALE = gtsam.symbol("s", 0)  # Vector3: log of the per-axis scale (s = exp(.) > 0)


def kappa_key(i: int) -> int:
    """Key of the paper's per-frame 2D centre auxiliary kappa_i (Vector2, pixels)."""
    return gtsam.symbol("k", i)


def beta_key(i: int) -> int:
    """Key of the per-frame depth auxiliary (Vector1 u_i, ``beta_i = min_depth + exp(u_i)``)."""
    return gtsam.symbol("b", i)


# residual(values, want_jacobians) -> (r, [J_k]); the list may be empty when not wanted
Residual = Callable[[gtsam.Values, bool], tuple[np.ndarray, list[np.ndarray]]]


MIN_WEIGHT = 1e-12
"""Smallest term weight a noise model is built with."""


def robust_noise(weight: float, threshold: float, unit_scale: np.ndarray) -> gtsam.noiseModel.Base:
    """Huber noise whose cost is ``weight * |r|`` beyond ``threshold`` and quadratic below.

    With whitened ``e = r / sigma`` GTSAM's Huber costs ``k|e| - k^2/2`` beyond ``k``; choosing
    ``k = sqrt(weight * threshold)`` and ``sigma = sqrt(threshold / weight)`` gives slope
    ``weight`` and the kink at ``|r| = threshold``. ``unit_scale`` (m,) multiplies sigma per row
    (e.g. image width/height when residuals are measured in normalized image units). Rows are
    reweighted one by one (``ReweightScheme.Scalar``), so one bad frame of a stacked residual
    does not down-weight the others. A weight of 0 (the term off) is taken as
    :data:`MIN_WEIGHT` (sigma would be infinite).
    """
    weight = max(float(weight), MIN_WEIGHT)
    k = float(np.sqrt(weight * threshold))
    sigmas = np.sqrt(threshold / weight) * np.asarray(unit_scale, dtype=float)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(
        k, gtsam.noiseModel.mEstimator.Base.ReweightScheme.Scalar)
    return gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Diagonal.Sigmas(sigmas))


def custom_factor(noise: gtsam.noiseModel.Base, keys: Sequence[int], dims: Sequence[int],
                  residual: Residual, name: str) -> gtsam.CustomFactor:
    """Wrap ``residual(values, want_jacobians) -> (r (m,), [J_k (m, dims[k])])`` as a checked
    CustomFactor. GTSAM asks for Jacobians only when it linearises; error-only calls skip them.
    """
    m = noise.dim()

    def error(_factor: gtsam.CustomFactor, values: gtsam.Values, jacobians) -> np.ndarray:
        try:
            r, jac = residual(values, jacobians is not None)
            _check(name, r, (m,))
            if jacobians is not None:
                if len(jac) != len(dims):
                    raise SolverError(f"{name}: {len(jac)} Jacobians for {len(dims)} keys")
                for k, (J, d) in enumerate(zip(jac, dims)):
                    _check(name, J, (m, d))
                    jacobians[k] = J
            return r
        except BaseException:
            # GTSAM's JacobianVector dangles once the call returns: a traceback that keeps
            # this frame (and reprs its locals) must not hold it.
            jacobians = None
            raise

    return gtsam.CustomFactor(noise, list(keys), error)


def _check(name: str, array: np.ndarray, shape: tuple[int, ...]) -> None:
    if array.shape != shape:
        raise SolverError(f"{name}: array of shape {array.shape}, expected {shape}")
    if not np.isfinite(array).all():
        raise SolverError(f"{name}: non-finite residual or Jacobian")
