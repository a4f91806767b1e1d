#!/usr/bin/env python
"""Per-frame cost of the online mapper's two input stages, alone: frame validation
(``io.parse_frame``) and the tracker step (``associate.tracker.Tracker.step``), on the
in-view room of tools/bench_online.py (20 objects in view all the time, ~19 detections a
frame), 60 and 240 frames.

Each stage runs over the whole video ``--repeats`` times; the per-frame figure is the fastest
run's process CPU time over the frames (CPU time and the fastest run: the machine is shared,
and wall time there mostly measures the other jobs). ``--baseline DIR`` measures another
checkout's package the same way in a subprocess, before this one, on the same videos.
Targets (issue 16, the mapper's share of a 5 ms frame): tracker step <= 1.5 ms and
validation <= 0.7 ms per frame (measured by tools/bench_online.py on a quiet machine, where
the same code took 8.7 and 3.9 ms before).

    python tools/bench_frame_parts.py
    python tools/bench_frame_parts.py --baseline /tmp/base   # e.g. git archive of main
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.environ.get("VID2CAD_BENCH_ROOT", str(ROOT)))
sys.path += [p for p in os.environ.get("VID2CAD_BENCH_SITE", "").split(os.pathsep) if p]

TARGETS_MS = {"validate": 0.7, "track": 1.5}


def measure(frames: int, repeats: int, seed: int = 0) -> dict:
    """Per-frame CPU ms of validation and the tracker step on one in-view video."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_online import in_view_video

    from vid2cad_fg.associate.tracker import Tracker, TrackParams
    from vid2cad_fg.core.config import default_config
    from vid2cad_fg.io.detections import parse_frame

    with tempfile.TemporaryDirectory() as tmp:
        doc = in_view_video(Path(tmp), seed, 20, frames)
    raw, boxes = doc["frames"], doc.get("boxes", "amodal")
    params = TrackParams.from_config(default_config())
    best = {"validate": float("inf"), "track": float("inf")}
    for _ in range(repeats):
        t0 = time.process_time()
        parsed = [parse_frame(f, k, boxes) for k, f in enumerate(raw)]
        t1 = time.process_time()
        tracker = Tracker(params)
        for f in parsed:
            tracker.step(f.index, f.camera, f.detections)
        t2 = time.process_time()
        best = {"validate": min(best["validate"], t1 - t0), "track": min(best["track"], t2 - t1)}
    dets = sum(len(f.detections) for f in parsed) / len(parsed)
    return {"frames": frames, "detections_per_frame": round(dets, 1),
            **{k: round(1e3 * v / frames, 3) for k, v in best.items()}}


def run_all(repeats: int) -> list[dict]:
    return [measure(n, repeats) for n in (60, 240)]


def baseline(checkout: Path, repeats: int) -> list[dict]:
    """:func:`run_all` with ``checkout``'s package, in a subprocess (``python -S``, as
    tools/bench_online.py does, so this checkout's editable install cannot shadow it)."""
    import site

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "parts.json"
        env = {**os.environ, "VID2CAD_BENCH_ROOT": str(checkout.resolve()),
               "VID2CAD_BENCH_SITE": os.pathsep.join(site.getsitepackages())}
        subprocess.run([sys.executable, "-S", __file__, "--child", str(out), "--repeats",
                        str(repeats)], env=env, check=True)
        return json.loads(out.read_text())


def table(rows: list[dict], before: list[dict] | None) -> str:
    head = "| frames | detections / frame | validate ms | track ms |"
    lines = [head + (" before: validate / track ms |" if before else ""),
             "|---|---|---|---|" + ("---|" if before else "")]
    for k, r in enumerate(rows):
        line = (f"| {r['frames']} | {r['detections_per_frame']} | {r['validate']} | "
                f"{r['track']} |")
        if before:
            b = before[k]
            line += f" {b['validate']} / {b['track']} |"
        lines.append(line)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured first")
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)      # --baseline's child
    args = ap.parse_args(argv)
    if args.child:
        args.child.write_text(json.dumps(run_all(args.repeats)))
        return 0
    before = baseline(args.baseline, args.repeats) if args.baseline else None
    rows = run_all(args.repeats)
    print(table(rows, before))
    print(f"targets: validate <= {TARGETS_MS['validate']} ms, track <= "
          f"{TARGETS_MS['track']} ms per frame (tools/bench_online.py, quiet machine)")
    print(json.dumps({"after": rows, "before": before}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
