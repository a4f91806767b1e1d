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

from vid2cad_fg.graph.factors.box import box_mask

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


def box_state(seed: int, kind: str, near_case: bool, n: int = 4, near: float = 0.05):
    """Random object (40 vertices), ``n`` cameras, detected boxes, mask and (N, 4) unit scale.

    Margins against the non-smooth points are enforced by retrying: no vertex depth within
    1e-4 m of ``near`` and no extreme vertex tied with the runner-up within 0.05 px.
    ``near_case``: cameras 0.25-0.45 m from the centre so that some vertices lie behind the
    near clip and at least one side's extreme vertex is clamped; else every vertex is in front.
    ``kind == "modal"``: detections 0, 1, 2 touch the left, bottom and right image border.
    """
    rng = np.random.default_rng(5000 + seed + (100 if near_case else 0))
    while True:
        R = random_rotation(rng)
        t = rng.normal(size=3)
        log_s = rng.normal(scale=0.3, size=3)
        verts = rng.uniform(-1, 1, size=(40, 3)) * rng.uniform(0.2, 0.6, size=3)
        dist = (0.25, 0.45) if near_case else (2.0, 5.0)
        K, T = random_cameras(rng, n, t, distance=dist, jitter=0.2)
        X = t + (verts * np.exp(log_s)) @ R.T
        P = camera_points(T, X)
        if np.any(np.abs(P[..., 2] - near) < 1e-4):
            continue
        z = np.maximum(P[..., 2], near)
        uv = np.stack([(K[:, None, 0, 0] * P[..., 0] + K[:, None, 0, 1] * P[..., 1]) / z
                       + K[:, None, 0, 2], K[:, None, 1, 1] * P[..., 1] / z + K[:, None, 1, 2]],
                      axis=-1)                                          # (N, M, 2)
        srt = np.sort(uv, axis=1)
        gaps = np.concatenate([srt[:, 1] - srt[:, 0], srt[:, -1] - srt[:, -2]], axis=1)
        if np.any(gaps < 0.05):                      # a nearly tied extreme vertex: retry
            continue
        ext = np.stack([uv[..., 0].argmin(1), uv[..., 1].argmin(1),
                        uv[..., 0].argmax(1), uv[..., 1].argmax(1)], axis=1)
        clamped_extreme = P[np.arange(n)[:, None], ext, 2] < near
        if near_case and not (np.any(P[..., 2] < near) and np.any(clamped_extreme)):
            continue
        if not near_case and np.any(P[..., 2] < near):
            continue
        sides = np.concatenate([srt[:, 0], srt[:, -1]], axis=1)         # x0, y0, x1, y1
        boxes = sides + rng.normal(scale=15.0, size=(n, 4))
        width, height = 2 * K[:, 0, 2], 2 * K[:, 1, 2]
        if kind == "modal":   # truncated detections: sides on the image border
            boxes[0, 0] = 0.0
            boxes[1, 3] = height[1] - 1.0
            boxes[2, 2] = width[2] + 0.5
        mask = box_mask(boxes, width, height, kind, 2.0)
        unit_scale = np.stack([width, height, width, height], axis=1)
        return {"R": R, "t": t, "log_s": log_s, "verts": verts, "K": K, "T": T, "boxes": boxes,
                "mask": mask, "unit_scale": unit_scale, "near": near,
                "clamped_extreme": clamped_extreme}


# ---------------------------------------------------------------------------------- gtsam values


def make_values(items: dict[int, object]) -> gtsam.Values:
    """``gtsam.Values`` from ``{key: Rot3 | Pose3 | (3,3) rotation | Point3 / vector}``.

    A (3, 3) array becomes a ``Rot3``; a 1-D array is inserted as a vector, except that the
    value of a key whose character is ``t`` (the :data:`CENTRE` convention) becomes a Point3.
    """
    values = gtsam.Values()
    for key, value in items.items():
        if isinstance(value, (gtsam.Rot3, gtsam.Pose3)):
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
    zero, keys = values.zeroVectors(), values.keys()
    return {key: len(zero.at(key)) for key in keys}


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
    keys = factor.keys()
    return [numerical_jacobian(factor.unwhitenedError, values, key, eps) for key in keys]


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
