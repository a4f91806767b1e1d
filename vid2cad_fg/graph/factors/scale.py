"""Scale prior ``l_s = || s - s_i ||_1`` (scale from recognition, paper eq. 9).

The scale variable is ``log s`` (a Vector3), so the solution is always positive.
"""

from __future__ import annotations

import gtsam
import numpy as np

from .base import DEFAULT_KEYS, ObjectKeys, custom_factor, robust_noise


def scale_residual(log_s: np.ndarray, s_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residual ``exp(log_s) - s_i`` stacked over frames.

    Args:
        log_s: (3,) log-scale.
        s_pred: (N, 3) predicted scales.

    Returns:
        r: (3N,) residual; J: (3N, 3) derivative w.r.t. ``log_s``.
    """
    s = np.exp(log_s)
    r = (s[None, :] - s_pred).reshape(-1)
    J = np.tile(np.diag(s), (len(s_pred), 1))
    return r, J


def scale_factor(s_pred: np.ndarray, weight: float, threshold: float, *,
                 keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Stacked robust scale prior on ``keys.logscale`` for (N, 3) predicted scales (scale
    units, i.e. metres per CAD unit along each CAD axis)."""
    noise = robust_noise(weight, threshold, np.ones(3 * len(s_pred)))

    def residual(values: gtsam.Values, _want: bool):
        r, J = scale_residual(values.atVector(keys.logscale), s_pred)
        return r, [J]

    return custom_factor(noise, [keys.logscale], [3], residual, "scale prior")
