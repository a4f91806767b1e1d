"""Layout prior ``l_m = | n . R e_x |``: furniture stands parallel to the room's walls, so an
object's CAD x axis lies along one of the room's four horizontal directions (not a term of
the paper).

``d`` is the room direction nearest to the object's solved x axis and ``n = up x d`` its
horizontal normal, both from the scene (:mod:`vid2cad_fg.graph.manhattan`). For an upright
object turned by ``phi`` from ``d`` about ``up``, ``R e_x = cos(phi) d + sin(phi) n``, so the
residual is ``sin(phi)``. Per-frame networks are least sure of exactly this yaw, and an
object seen in a few frames keeps most of their error.
"""

from __future__ import annotations

import gtsam
import numpy as np

from ...geometry import skew
from .base import DEFAULT_KEYS, ObjectKeys, custom_factor, robust_noise

E_X = np.array([1.0, 0.0, 0.0])


def manhattan_residual(R: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """``n . R e_x`` for (3, 3) CAD -> world ``R`` and the (3,) unit normal ``n`` of the
    target direction: (1,) residual and its (1, 3) Jacobian w.r.t. the right perturbation
    ``R Exp(w)`` (``d(R e_x) = -R [e_x]x w``)."""
    r = np.array([normal @ R @ E_X])
    return r, [(-(normal @ R) @ skew(E_X))[None]]


def manhattan_factor(direction: np.ndarray, up: np.ndarray, weight: float,
                     threshold: float, *,
                     keys: ObjectKeys = DEFAULT_KEYS) -> gtsam.CustomFactor:
    """Robust layout prior (sine of the yaw) on ``keys.rot`` towards the (3,) world
    ``direction`` about (3,) ``up``."""
    normal = np.cross(np.asarray(up, dtype=float), np.asarray(direction, dtype=float))
    normal /= np.linalg.norm(normal)
    noise = robust_noise(weight, threshold, np.ones(1))

    def residual(values: gtsam.Values, _want: bool):
        return manhattan_residual(values.atRot3(keys.rot).matrix(), normal)

    return custom_factor(noise, [keys.rot], [3], residual, "manhattan factor")
