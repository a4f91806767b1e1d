"""Support prior ``l_f = | min_k up . X_k - h |``: an object that stands on the floor has its
lowest CAD vertex at the floor height (not a term of the paper).

``X_k = t + R diag(s) v_k`` are the world positions of the CAD's hull vertices (``v_k`` about
its box centre), ``up`` the world up direction and ``h`` the floor height along it, both
estimated from the scene (:mod:`vid2cad_fg.graph.floor`). For a camera looking down at the
object, the height of its base changes with its depth along the viewing ray, so this prior
resolves much of the depth/scale ambiguity that short camera baselines leave.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ...geometry import skew
from .base import DEFAULT_KEYS, ObjectKeys, custom_factor, robust_noise


def floor_residual(R: np.ndarray, t: np.ndarray, log_s: np.ndarray, verts: np.ndarray,
                   up: np.ndarray, height: float) -> tuple[np.ndarray, list[np.ndarray]]:
    """Height of the lowest vertex above the floor.

    Args:
        R: (3, 3) CAD -> world. t: (3,) box centre. log_s: (3,) log-scale.
        verts: (M, 3) CAD vertices about the CAD's box centre. up: (3,) unit world up.
        height: floor height along ``up``, metres.

    Returns:
        r: (1,) metres, and Jacobians (1, 3) w.r.t. rotation (right perturbation), centre and
        log-scale (those of the lowest vertex; the minimum is piecewise smooth).
    """
    sv = verts * np.exp(log_s)                                  # (M, 3)
    k = int(np.argmin(sv @ R.T @ up))
    r = np.array([up @ (t + R @ sv[k]) - height])
    J_rot = (up @ (-R @ skew(sv[k])))[None]
    J_s = (up @ R * sv[k])[None]
    return r, [J_rot, up[None].copy(), J_s]


def floor_factor(verts: np.ndarray, up: np.ndarray, height: float, weight: float,
                 threshold: float, *,
                 keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Robust support prior (metres) on ``keys`` (rot, centre, logscale); ``verts`` (M, 3)
    about the CAD's box centre, ``up`` (3,) unit world up, ``height`` along it."""
    noise = robust_noise(weight, threshold, np.ones(1))
    up = np.asarray(up, dtype=float)

    def residual(values: gtsam.Values, _want: bool):
        return floor_residual(values.atRot3(keys.rot).matrix(), values.atPoint3(keys.centre),
                              values.atVector(keys.logscale), verts, up, float(height))

    return custom_factor(noise, [keys.rot, keys.centre, keys.logscale], [3, 3, 3], residual,
                         "floor factor")
