"""Online mapping for SLAM systems: posed frames in one at a time, objects out as they become
observable (docs/online.md).

``OnlineMapper(header, config=None, base_dir=".")``; ``add_frame(frame) -> OnlineUpdate``;
``result()`` and ``finish()`` give alignments.json documents.
"""

from .mapper import OnlineMapper, OnlineUpdate

__all__ = ["OnlineMapper", "OnlineUpdate"]
