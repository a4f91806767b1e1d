"""A SLAM system's loop feeding the online mapper frame by frame (docs/online.md).

Run it: ``python examples/slam_integration.py [--out DIR] [--seed N] [--frames N]`` (prints
the objects as they appear, then the finished map; exits 0).

1. Stand-in for the SLAM system and the detector: a simulated posed video
   (:mod:`vid2cad_fg.kit.synth.simulate`, profile ``medium``) is written as what such a system has:
   a TUM trajectory (``trajectory.txt``: ``time tx ty tz qx qy qz qw``, camera -> world) and
   per-frame detections without poses (``detections.jsonl``, one JSON object a line).
2. The loop: each detection line gets the trajectory's pose nearest in time, becomes one
   detections.json frame and goes to :meth:`OnlineMapper.add_frame`; the objects it creates
   are printed with their class and position, the merges too.
3. ``mapper.result()`` halfway, and ``mapper.finish()`` at the end (written to
   ``DIR/alignments.json`` with ``--out``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from vid2cad_fg.core.geometry import matrix_to_quat
from vid2cad_fg.io import write_json_atomic
from vid2cad_fg.io.poses import read_tum
from vid2cad_fg.kit.synth.simulate import synth_video
from vid2cad_fg.online import OnlineMapper


def write_slam_data(folder: Path, seed: int, frames: int) -> dict:
    """Simulate a video into ``folder``: CAD files, trajectory.txt, detections.jsonl; returns
    the detections.json header (everything but the frames)."""
    doc, _ = synth_video(folder, seed=seed, n_objects=8, n_frames=frames, profile="medium")
    with open(folder / "trajectory.txt", "w") as tum, \
            open(folder / "detections.jsonl", "w") as dets:
        tum.write("# time tx ty tz qx qy qz qw (camera -> world)\n")
        for f in doc["frames"]:
            T = np.asarray(f["camera_to_world"])
            w, x, y, z = matrix_to_quat(T[:3, :3])
            tum.write(f"{f['time']:.6f} {T[0, 3]:.9f} {T[1, 3]:.9f} {T[2, 3]:.9f} "
                      f"{x:.12f} {y:.12f} {z:.12f} {w:.12f}\n")
            row = {k: f[k] for k in ("index", "time", "K", "width", "height", "detections")}
            dets.write(json.dumps(row) + "\n")
    return {k: v for k, v in doc.items() if k != "frames"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write alignments.json here (and keep the data)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.out or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        header = write_slam_data(folder, args.seed, args.frames)
        trajectory = read_tum(folder / "trajectory.txt")
        mapper = OnlineMapper(header, base_dir=folder)
        lines = (folder / "detections.jsonl").read_text().splitlines()
        for k, line in enumerate(lines):
            frame = json.loads(line)
            row = trajectory.nearest(frame["time"], 0.02, f"frame {frame['index']}")
            frame["camera_to_world"] = trajectory.camera_to_world[row].tolist()
            update = mapper.add_frame(frame)
            report(mapper, update)
            if k == len(lines) // 2:
                half = mapper.result()
                print(f"-- halfway (frame {frame['index']}): {len(half['objects'])} objects")
        final = mapper.finish()
        stats = mapper.stats()
        print(f"finished: {len(final['objects'])} objects from {stats['frames']} frames; "
              f"add_frame median {1e3 * stats['latency_median_s']:.1f} ms, "
              f"p95 {1e3 * stats['latency_p95_s']:.1f} ms")
        for o in final["objects"]:
            print(f"  {o['id']:>2} {o['class']:<11} t = {np.round(o['t'], 2).tolist()} "
                  f"({o['n_frames']} frames)")
        if args.out:
            write_json_atomic(args.out / "alignments.json", final)
    return 0


def report(mapper: OnlineMapper, update) -> None:
    """Print the objects this frame created and the merges it made."""
    if not (update.created or update.merged):
        return
    objects = {o["id"]: o for o in mapper.result()["objects"]}
    for oid in update.created:
        o = objects.get(oid)
        if o is not None:
            print(f"frame {update.frame:>5}: object {oid} appears: {o['class']} at "
                  f"{np.round(o['t'], 2).tolist()}")
    for m in update.merged:
        print(f"frame {update.frame:>5}: object {m['from']} merged into {m['into']}")


if __name__ == "__main__":
    sys.exit(main())
