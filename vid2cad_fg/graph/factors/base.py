"""Shared machinery of the custom factors: keys, robust noise, the GTSAM adapter.

A factor in this package is a pure residual function ``(numpy inputs) -> (r, [J_k])`` plus
the adapter below. GTSAM 4.3 crashes the process on a Jacobian of the wrong shape and returns
the initial values silently on a NaN residual, so :func:`custom_factor` checks both in one place
and raises :class:`~vid2cad_fg.core.errors.SolverError` instead.

Keys and cameras (the conventions of every constructor in :mod:`vid2cad_fg.graph.factors`):

* An object's variables are named by :class:`ObjectKeys`: a ``Rot3`` R (CAD -> world), a
  ``Point3`` t (world position of the CAD's box centre, metres) and a ``Vector3`` log s (log of
  the per-axis scale along the CAD axes). The defaults are the batch solve's r0, t0, s0;
  :meth:`ObjectKeys.for_object` gives distinct keys per object index.
* Image terms take ``cameras``: either a constant (N, 4, 4) stack of ``T_cw`` (world ->
  camera, the pipeline's ``Camera.world_to_camera``) or N keys of ``Pose3`` variables, one per
  frame. A ``Pose3`` variable is ``T_wc`` (camera -> world, gtsam's usual pose, what a SLAM
  system holds), so ``X_c = T_wc^-1 X_w``.
* Jacobians are w.r.t. gtsam's retraction of each variable: ``Rot3`` ``R Exp(w)`` (right
  perturbation, ``w`` in the CAD frame), ``Pose3`` ``T_wc Exp(xi)`` with ``xi = [omega, v]``
  (right perturbation, rotation first, both in the camera frame), vectors and points ``x + d``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from ...core.errors import SolverError
from ...core.geometry import skew

ROT = gtsam.symbol("r", 0)      # Rot3: CAD -> world rotation R
CENTRE = gtsam.symbol("t", 0)   # Point3: world position of the object's box centre
LOGSCALE = gtsam.symbol("s", 0)  # Vector3: log of the per-axis scale (s = exp(.) > 0)


def kappa_key(i: int) -> int:
    """Key of the paper's per-frame 2D centre auxiliary kappa_i (Vector2, pixels)."""
    return gtsam.symbol("k", i)


def beta_key(i: int) -> int:
    """Key of the per-frame depth auxiliary (Vector1 u_i, ``beta_i = min_depth + exp(u_i)``)."""
    return gtsam.symbol("b", i)


AUX_FRAME_BITS = 32
"""Bits of a per-frame auxiliary's symbol index that hold the frame; the object's
:attr:`ObjectKeys.aux` namespace takes the bits above (gtsam symbols have 56)."""


@dataclass(frozen=True)
class ObjectKeys:
    """The gtsam keys of one object's variables.

    Attributes:
        rot: ``Rot3`` R, CAD -> world (right perturbation ``R Exp(w)``, ``w`` in radians about
            the CAD axes).
        centre: ``Point3`` t, world position of the CAD's box centre, metres.
        logscale: ``Vector3`` log s, log of the per-axis scale (s = exp(.) > 0, CAD axes).
        aux: namespace of the paper form's per-frame auxiliaries (:meth:`kappa`,
            :meth:`beta`); objects that share a graph need distinct values (0 .. 2^24 - 1).

    The defaults are the batch solve's keys r0, t0, s0 (and auxiliaries k_i, b_i).
    """

    rot: int = ROT
    centre: int = CENTRE
    logscale: int = LOGSCALE
    aux: int = 0

    @classmethod
    def for_object(cls, index: int) -> ObjectKeys:
        """Keys r_index, t_index, s_index and auxiliary namespace ``index``, distinct per
        object; ``for_object(0)`` equals the defaults."""
        return cls(gtsam.symbol("r", index), gtsam.symbol("t", index),
                   gtsam.symbol("s", index), int(index))

    def kappa(self, frame: int) -> int:
        """Key of the object's 2D centre auxiliary kappa (Vector2, pixels) of ``frame``."""
        return gtsam.symbol("k", self._aux_index(frame))

    def beta(self, frame: int) -> int:
        """Key of the object's depth auxiliary u of ``frame`` (Vector1,
        ``beta = min_depth + exp(u)`` metres)."""
        return gtsam.symbol("b", self._aux_index(frame))

    def _aux_index(self, frame: int) -> int:
        frame, aux = int(frame), int(self.aux)
        if not 0 <= frame < 2**AUX_FRAME_BITS or not 0 <= aux < 2**(56 - AUX_FRAME_BITS):
            raise ValueError(f"auxiliary frame {frame} / namespace {aux} out of range")
        return (aux << AUX_FRAME_BITS) | frame


DEFAULT_KEYS = ObjectKeys()
"""The batch solve's keys (r0, t0, s0): the default of every constructor."""

Cameras = np.ndarray | Sequence[int]
"""A constant (N, 4, 4) ``T_cw`` stack (world -> camera), or N ``Pose3`` keys (``T_wc``)."""


def camera_keys(cameras: Cameras) -> list[int] | None:
    """None for a constant float (N, 4, 4) ``T_cw`` stack; else the N ``Pose3`` keys.

    Raises:
        ValueError: a key given twice (one stacked factor cannot hold a key twice: use one
            factor per frame for several detections seen by one camera).
    """
    if isinstance(cameras, np.ndarray) and cameras.dtype.kind == "f":
        return None
    keys = [int(k) for k in cameras]
    if len(set(keys)) != len(keys):
        raise ValueError("a camera key appears twice in one factor")
    return keys


def camera_poses(values: gtsam.Values, keys: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 4) ``T_wc`` of the ``Pose3`` variables ``keys`` and their inverses ``T_cw``."""
    poses = [values.atPose3(k) for k in keys]
    return (np.stack([p.matrix() for p in poses]),
            np.stack([p.inverse().matrix() for p in poses]))


def camera_point_jacobian(P_c: np.ndarray) -> np.ndarray:
    """(..., 3, 6) derivative of camera points ``X_c = T_wc^-1 X_w`` ((..., 3)) w.r.t. the
    right perturbation ``T_wc Exp([omega, v])``: ``[[X_c]x, -I]``."""
    eye = np.broadcast_to(np.eye(3), P_c.shape + (3,))
    return np.concatenate([skew(P_c), -eye], axis=-1)


def per_camera_blocks(J: np.ndarray) -> list[np.ndarray]:
    """(N, m, d) per-frame derivatives -> N Jacobian blocks (N m, d) of a frame-major stacked
    residual: block j holds frame j's rows, zero elsewhere."""
    n, m, d = J.shape
    blocks = []
    for j in range(n):
        block = np.zeros((n * m, d))
        block[j * m:(j + 1) * m] = J[j]
        blocks.append(block)
    return blocks


# residual(values, want_jacobians) -> (r, [J_k]); the list may be empty when not wanted
Residual = Callable[[gtsam.Values, bool], tuple[np.ndarray, list[np.ndarray]]]


WEAK_SIGMAS = {"rot": 1e3, "centre": 1e4, "logscale": 1e2}
"""Sigmas of the weak priors (rad, m, log units) that keep an unobserved direction (no
rotation predictions, no scale, ...) from making the linear system singular; far too weak to
move a constrained solution."""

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
