"""The room's wall directions from the solved objects, for the layout prior
(:mod:`.factors.manhattan`).

Rooms are close to "Manhattan": walls meet at right angles and most furniture stands
parallel to them. Nothing in the input says how the room is turned in the world frame, so
the four directions come from the objects: the yaw ``theta`` of every object's CAD x axis
about the world up, taken modulo 90 degrees (``4 theta`` on the circle), has a
detection-weighted circular mean; its resultant length (1 = every object agrees) says
whether the room is Manhattan at all.
"""

from __future__ import annotations

import numpy as np

QUARTER = np.pi / 2


def horizontal_basis(up: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal basis of the plane normal to the (3,) unit ``up``."""
    seed = np.eye(3)[int(np.argmin(np.abs(up)))]
    e1 = seed - (seed @ up) * up
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(up, e1)])


def yaws(rotations: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) yaw (radians) of each (N, 3, 3) rotation's CAD x axis in the (2, 3) ``basis``,
    and (N,) the length of that axis's horizontal part (1 for an upright object)."""
    xy = rotations[:, :, 0] @ basis.T                    # (N, 2)
    return np.arctan2(xy[:, 1], xy[:, 0]), np.linalg.norm(xy, axis=1)


def estimate_layout(theta: np.ndarray, weights: np.ndarray,
                    min_coherence: float) -> float | None:
    """The room's yaw in (-45, 45] degrees (radians) from (N,) object yaws and (N,) weights,
    or None when the weighted resultant length of ``4 theta`` is below ``min_coherence``.

    A plain weighted circular mean: L1-like reweighting (an object with a biased rotation
    outvoted) lost 0.3-3 points of F on `mask2cad` and gained 0.3-0.8 on `high`.
    """
    w = np.asarray(weights, dtype=float)
    if len(theta) == 0 or w.sum() <= 0:
        return None
    z = (w * np.exp(4j * np.asarray(theta))).sum() / w.sum()
    if abs(z) < min_coherence:
        return None
    return float(np.angle(z) / 4)


def offset(theta: np.ndarray | float, room: float) -> np.ndarray | float:
    """Signed yaw (radians, in [-45, 45) degrees) from the nearest room direction."""
    return (np.asarray(theta) - room + QUARTER / 2) % QUARTER - QUARTER / 2


def nearest_direction(theta: float, room: float, basis: np.ndarray) -> np.ndarray:
    """(3,) unit world direction of the room nearest to yaw ``theta``."""
    a = theta - offset(theta, room)
    return np.cos(a) * basis[0] + np.sin(a) * basis[1]
