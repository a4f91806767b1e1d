#!/usr/bin/env python
"""CPU time of the online mapper's parts, per frame: a steadier measure than wall time on a
shared machine (other jobs stretch wall time, much less the process's own CPU time).

Feeds one of bench_online's videos (the 20-object in-view room, or the handheld ``medium``
video) through ``OnlineMapper.add_frame`` and reports, over the frames with at least
``--live`` live objects, the median / p95 / max of the whole frame's CPU time and of the
mapper's own share (start solves + re-linearisation + iSAM2 update), and the CPU ms per frame
of each part (bench_online's PARTS plus ``_extend``, ``_freeze_ended``, ``_merge_new``).

    python tools/bench_online_cpu.py --frames 240
    python tools/bench_online_cpu.py --frames 60 --baseline /tmp/base   # another checkout's
                                                                         # mapper, alternating
    python tools/bench_online_cpu.py --split   # + sub-parts, each part per counted frame
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_online as bench  # puts VID2CAD_BENCH_ROOT's package (if set) on the path

from vid2cad_fg.online import OnlineMapper

PARTS = {"validate": "_validated", "track": "_assoc", "start": "_create_waiting",
         "relin": "_relinearise_due", "isam": "_commit",
         "extend": "_extend", "freeze": "_freeze_ended", "merge": "_merge_new"}
MINE = ("start", "relin", "isam")
"""The mapper's own share of a frame (bench_online's start solves, re-linearise, isam2)."""
SPLIT = {"relin.grow": ("vid2cad_fg.online.mapper", "OnlineMapper", "_grow"),
         "relin.setup": ("vid2cad_fg.graph.stacked", "StackedBatch", "__init__"),
         "relin.evaluate": ("vid2cad_fg.graph.stacked", "StackedBatch", "information"),
         "vote": ("vid2cad_fg.cad.vote", "RunningVote", "cad")}
"""Sub-parts (in ``--split`` runs, of the classes where the checkout has them): the new rows
of the objects' cached arrays, the StackedBatch set-up and evaluation, the running CAD votes'
look-ups."""


def _split(total: dict, frame: dict) -> None:
    """Wrap the :data:`SPLIT` methods (class attributes) to time them too."""
    import importlib

    for name, (module, cls, method) in SPLIT.items():
        owner = getattr(importlib.import_module(module), cls, None)
        if owner is not None and hasattr(owner, method):
            _timed(owner, method, name, total, frame)


def _timed(owner, method: str, name: str, total: dict, frame: dict) -> None:
    fn = getattr(owner, method)

    def run(*args, _fn=fn, **kwargs):
        t0 = time.process_time()
        try:
            return _fn(*args, **kwargs)
        finally:
            dt = time.process_time() - t0
            total[name] = total.get(name, 0.0) + dt
            frame[name] = frame.get(name, 0.0) + dt
    setattr(owner, method, run)


def _wrap(mapper: OnlineMapper, total: dict, frame: dict) -> None:
    for name, attr in PARTS.items():
        owner, method = (mapper._assoc, "step") if attr == "_assoc" else (mapper, attr)
        _timed(owner, method, name, total, frame)


def measure(video: str, n_frames: int, seed: int, live_min: int, split: bool = False) -> dict:
    """The CPU-time statistics of one video (see the module docstring); ``split``: the
    :data:`SPLIT` sub-parts too, and every part's CPU ms per counted frame."""
    with tempfile.TemporaryDirectory() as tmp:
        if video == "in-view":
            doc = bench.in_view_video(Path(tmp), seed, 20, n_frames)
        else:
            doc, _ = bench.synth_video(Path(tmp), seed=seed, n_objects=20, n_frames=n_frames,
                                       profile="medium")
        mapper = OnlineMapper({k: v for k, v in doc.items() if k != "frames"}, bench.ONE,
                              base_dir=tmp)
        total, frame = {}, {}
        _wrap(mapper, total, frame)
        if split:
            _split(total, frame)
        cpu, mine, live, parts = [], [], [], []
        for f in doc["frames"]:
            frame.clear()
            t0 = time.process_time()
            mapper.add_frame(f)
            cpu.append(1e3 * (time.process_time() - t0))
            mine.append(1e3 * sum(frame.get(k, 0.0) for k in MINE))
            live.append(mapper.stats()["live"])
            parts.append(dict(frame))
    keep = np.array(live) >= live_min
    import vid2cad_fg

    out = {"video": video, "frames": n_frames, "package": str(Path(vid2cad_fg.__file__).parent),
           "n": int(keep.sum()), "frame_ms": _stats(np.array(cpu)[keep]),
           "mapper_ms": _stats(np.array(mine)[keep]),
           "parts_ms_per_frame": {k: round(1e3 * v / n_frames, 2) for k, v in total.items()}}
    if split and keep.any():
        counted = [p for p, k in zip(parts, keep) if k]
        out["parts_ms_per_counted_frame"] = {
            k: round(1e3 * sum(p.get(k, 0.0) for p in counted) / len(counted), 3)
            for k in total}
    return out


def _stats(ms: np.ndarray) -> dict:
    if not len(ms):
        return {}
    return {"median": round(float(np.median(ms)), 2),
            "p95": round(float(np.percentile(ms, 95)), 2), "max": round(float(ms.max()), 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", choices=("in-view", "handheld"), default="in-view")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--live", type=int, default=bench.MANY_LIVE,
                    help="count the frames with at least this many live objects")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured alternately")
    ap.add_argument("--split", action="store_true",
                    help="also time the sub-parts (SPLIT) and report each part per counted "
                         "frame")
    args = ap.parse_args(argv)
    child = [sys.executable, __file__, "--video", args.video, "--frames", str(args.frames),
             "--seed", str(args.seed), "--live", str(args.live)] + \
        (["--split"] if args.split else [])
    if args.rounds > 1 or args.baseline:
        for _ in range(args.rounds):
            for root in ([args.baseline] if args.baseline else []) + [None]:
                env = dict(os.environ)
                if root is not None:
                    env["VID2CAD_BENCH_ROOT"] = str(root.resolve())
                subprocess.run(child, env=env, check=True)
        return 0
    print(json.dumps(measure(args.video, args.frames, args.seed, args.live, args.split)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
