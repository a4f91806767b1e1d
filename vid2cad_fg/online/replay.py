"""Replay a whole detections.json through the online mapper (``vid2cad-fg solve --online``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from ..core.errors import InputError
from ..pipeline import SolveResult
from .mapper import OnlineMapper


def replay(doc: dict, config: dict | None = None, base_dir: str | Path = ".",
           cad_roots: Sequence[str | Path] = (), source: str = "<input>"
           ) -> tuple[OnlineMapper, SolveResult]:
    """Feed the ``frames`` of a detections document to a fresh mapper one by one; the mapper
    (for its latency statistics) and its :meth:`~OnlineMapper.finish` as a SolveResult
    (``seconds``: the whole replay, every frame and the finish; ``solver["online"]``: the
    per-frame latency statistics).

    Raises:
        InputError: a bad header or frame (the JSON path names it), or no ``frames`` list.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list) or \
            not doc["frames"]:
        raise InputError(source, "frames", "a non-empty list of frames",
                         doc.get("frames") if isinstance(doc, dict) else doc)
    header = {k: v for k, v in doc.items() if k != "frames"}
    mapper = OnlineMapper(header, config, base_dir=base_dir, cad_roots=tuple(cad_roots),
                          source=source)
    start = time.perf_counter()
    for frame in doc["frames"]:
        mapper.add_frame(frame)
    final = mapper.finish()
    extra = {k: v for k, v in final["solver"].items() if k != "seconds"}   # online: latency
    result = SolveResult(objects=final["objects"], config=final["config"],
                         scene=final["scene"], seconds=time.perf_counter() - start,
                         dropped=final["dropped"], solver=extra, cameras=final.get("cameras"))
    return mapper, result
