"""Named procedural room variants that break the scene priors' assumptions.

A module of its own without heavy imports, so that ``vid2cad-fg --help`` and the option checks
of ``synth`` / ``bench`` do not load the simulator (trimesh) for every command.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["VARIANTS", "RoomVariant"]


@dataclass(frozen=True)
class RoomVariant:
    """How a procedural room breaks the assumptions of the scene priors (all 0: the standard
    room, whose random draws it leaves unchanged).

    Attributes:
        free_yaw: share of the objects of the wall-aligned classes (:data:`~.room.ALIGNED`, not on
            top of others) that stand free of the walls at a uniformly random yaw.
        on_top: share of the :data:`~.room.STACKABLE` objects (displays, trash bins) put on a
            table, cabinet or nightstand at a uniformly random yaw.
    """

    free_yaw: float = 0.0
    on_top: float = 0.0


VARIANTS = {"standard": RoomVariant(), "free-yaw": RoomVariant(free_yaw=0.4),
            "stacked": RoomVariant(on_top=0.8), "unaligned": RoomVariant(0.4, 0.8)}
"""Named room variants (``synth --variant``, ``bench --variant``)."""
