"""Shared helpers of the factor tests: random seeded states and Jacobians computed through GTSAM.

Numerical Jacobians are central differences of ``factor.unwhitenedError`` on
``values.retract(delta)``, i.e. through GTSAM's own manifold retraction (``Rot3``: right
perturbation ``R Exp(w)``; ``Point3`` and vectors: ``x + d``), which is the convention the
analytic Jacobians of the factors are written in.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gtsam
import numpy as np

# --------------------------------------------------------------------------------- random states


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) rotation, uniform over SO(3) (normalised Gaussian quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return gtsam.Rot3.Quaternion(*q).matrix()


def small_rotation(rng: np.random.Generator, angle: float) -> np.ndarray:
    """(3, 3) rotation by ``angle`` radians about a random axis."""
    axis = rng.normal(size=3)
    return gtsam.Rot3.Expmap(angle * axis / np.linalg.norm(axis)).matrix()


def random_K(rng: np.random.Generator, skewed: bool = True) -> np.ndarray:
    """(3, 3) intrinsics with fx != fy and, if ``skewed``, a non-zero skew."""
    fx = rng.uniform(500.0, 1500.0)
    fy = fx * rng.uniform(0.9, 1.1)
    s = rng.uniform(-15.0, 15.0) if skewed else 0.0
    cx, cy = rng.uniform(300.0, 700.0), rng.uniform(200.0, 500.0)
    return np.array([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def look_at(rng: np.random.Generator, target: np.ndarray, distance: float,
            jitter: float = 0.1) -> np.ndarray:
    """(4, 4) world -> camera transform of a camera ``distance`` from ``target``, looking at it
    up to ``jitter`` radians, with a random roll."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    centre = target - distance * direction
    z = direction
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R_wc = np.stack([x, y, z], axis=1) @ small_rotation(rng, jitter)   # camera -> world
    T = np.eye(4)
    T[:3, :3] = R_wc.T
    T[:3, 3] = -R_wc.T @ centre
    return T


def random_cameras(rng: np.random.Generator, n: int, target: np.ndarray,
                   distance: tuple[float, float] = (2.0, 5.0), skewed: bool = True,
                   jitter: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3, 3) intrinsics and (n, 4, 4) world -> camera transforms around ``target``."""
    K = np.stack([random_K(rng, skewed) for _ in range(n)])
    T = np.stack([look_at(rng, target, rng.uniform(*distance), jitter) for _ in range(n)])
    return K, T


def camera_points(T_cw: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, M, 3) camera coordinates of (M, 3) world points under (N, 4, 4) transforms."""
    return X @ T_cw[:, :3, :3].transpose(0, 2, 1) + T_cw[:, None, :3, 3]


def project(K: np.ndarray, T_cw: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(N, M, 2) pixels of (M, 3) world points (no depth clamp; points must be in front)."""
    q = camera_points(T_cw, X) @ K.transpose(0, 2, 1)
    return q[..., :2] / q[..., 2:3]


# ---------------------------------------------------------------------------------- gtsam values


def make_values(items: dict[int, object]) -> gtsam.Values:
    """``gtsam.Values`` from ``{key: Rot3 | (3,3) rotation | Point3 / vector}``.

    A (3, 3) array becomes a ``Rot3``; a 1-D array is inserted as a vector, except that the
    value of a key whose character is ``t`` (the :data:`CENTRE` convention) becomes a Point3.
    """
    values = gtsam.Values()
    for key, value in items.items():
        if isinstance(value, gtsam.Rot3):
            values.insert(key, value)
        elif np.ndim(value) == 2:
            values.insert(key, gtsam.Rot3(np.asarray(value, dtype=float)))
        elif chr(gtsam.Symbol(key).chr()) == "t":
            values.insertPoint3(key, np.asarray(value, dtype=float))
        else:
            values.insert(key, np.asarray(value, dtype=float))
    return values


def key_dims(values: gtsam.Values) -> dict[int, int]:
    """Tangent dimension of every key of ``values``."""
    zero = values.zeroVectors()
    return {key: len(zero.at(key)) for key in values.keys()}


def retract_key(values: gtsam.Values, key: int, delta: np.ndarray) -> gtsam.Values:
    """``values.retract`` of a VectorValues that is ``delta`` on ``key`` and zero elsewhere."""
    vv = gtsam.VectorValues()
    for k, d in key_dims(values).items():
        vv.insert(k, np.asarray(delta, dtype=float) if k == key else np.zeros(d))
    return values.retract(vv)


def numerical_jacobian(fn: Callable[[gtsam.Values], np.ndarray], values: gtsam.Values, key: int,
                       eps: float = 1e-6) -> np.ndarray:
    """Central-difference (m, d) derivative of ``fn(values)`` w.r.t. ``key``'s tangent space."""
    d = key_dims(values)[key]
    cols = []
    for j in range(d):
        e = np.zeros(d)
        e[j] = eps
        plus, minus = fn(retract_key(values, key, e)), fn(retract_key(values, key, -e))
        cols.append((np.asarray(plus) - np.asarray(minus)) / (2.0 * eps))
    return np.stack(cols, axis=1)


def numerical_factor_jacobians(factor: gtsam.NonlinearFactor, values: gtsam.Values,
                               eps: float = 1e-6) -> list[np.ndarray]:
    """Numerical Jacobians of ``factor.unwhitenedError`` w.r.t. each of the factor's keys."""
    return [numerical_jacobian(factor.unwhitenedError, values, key, eps) for key in factor.keys()]


def linearized_blocks(factor: gtsam.NonlinearFactor, values: gtsam.Values,
                      dims: Sequence[int]) -> tuple[list[np.ndarray], np.ndarray]:
    """Whitened ``A`` blocks (in the factor's key order) and ``b`` of ``factor.linearize``."""
    A, b = factor.linearize(values).jacobian()
    splits = np.cumsum(dims)[:-1]
    return np.split(A, splits, axis=1), b


def assert_jacobians_close(numerical: Sequence[np.ndarray], analytic: Sequence[np.ndarray],
                           rtol: float = 1e-6) -> None:
    """Per-block comparison, relative to the largest entry of the analytic block."""
    assert len(numerical) == len(analytic)
    for k, (Jn, Ja) in enumerate(zip(numerical, analytic)):
        assert Jn.shape == Ja.shape, (k, Jn.shape, Ja.shape)
        scale = max(float(np.abs(Ja).max()), 1e-12)
        np.testing.assert_allclose(Jn, Ja, rtol=rtol, atol=rtol * scale,
                                   err_msg=f"Jacobian block {k}")


# --------------------------------------------------------------------------------- robust models


def huber_whitening(r: np.ndarray, weight: float, threshold: float,
                    unit_scale: np.ndarray | float = 1.0) -> np.ndarray:
    """Row factors ``sqrt(w_i) / sigma_i`` that :func:`robust_noise` applies in ``linearize``.

    Written from the documented model, independently of GTSAM: ``sigma = sqrt(threshold /
    weight) * unit_scale``, ``k = sqrt(weight * threshold)``, Huber weight ``w = min(1, k/|e|)``
    of the whitened ``e = r / sigma``, row by row.
    """
    sigma = np.sqrt(threshold / weight) * np.broadcast_to(np.asarray(unit_scale, float), r.shape)
    k = np.sqrt(weight * threshold)
    e = np.abs(r / sigma)
    w = np.where(e <= k, 1.0, k / np.maximum(e, 1e-300))
    return np.sqrt(w) / sigma


def huber_cost(r: np.ndarray, weight: float, threshold: float,
               unit_scale: np.ndarray | float = 1.0) -> float:
    """Documented cost of :func:`robust_noise`: per row ``weight * (|x| - threshold / 2)``
    beyond the kink, ``weight * x^2 / (2 threshold)`` below, with ``x = r / unit_scale``."""
    x = np.abs(np.asarray(r, float) / np.asarray(unit_scale, float))
    return float(np.sum(np.where(x <= threshold, weight * x**2 / (2 * threshold),
                                 weight * (x - threshold / 2))))
