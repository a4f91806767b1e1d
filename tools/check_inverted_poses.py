"""How often the inverted-pose warning fires (vid2cad_fg.diagnose.poses_look_inverted).

    python tools/check_inverted_poses.py [--seeds 100-159]

Prints, over simulated handheld videos (procedural rooms, `clean` profile, 40 frames), how
many correct trajectories are flagged (false alarms) and how many inverted ones (their
world-to-camera matrices given as camera-to-world) are, then the same for
examples/rendered_room.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from vid2cad_fg.core.geometry import rigid_inverse
from vid2cad_fg.diagnose import poses_look_inverted
from vid2cad_fg.io.video_reader import open_video
from vid2cad_fg.kit.synth.simulate import synth_video

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="100-159", help="first-last seed (default 100-159)")
    args = parser.parse_args()
    first, last = (int(v) for v in args.seeds.split("-"))
    false_alarms = caught = 0
    for seed in range(first, last + 1):
        det, _ = synth_video(None, seed=seed, n_objects=2, n_frames=40, profile="clean")
        poses = [np.array(f["camera_to_world"]) for f in det["frames"]]
        false_alarms += poses_look_inverted(poses)[0]
        caught += poses_look_inverted([rigid_inverse(T) for T in poses])[0]
    n = last - first + 1
    print(f"simulated, seeds {first}-{last}: correct flagged {false_alarms}/{n}, "
          f"inverted flagged {caught}/{n}")
    poses = [f.camera_to_world for f in open_video(ROOT / "examples" / "rendered_room")]
    _, given, inverse = poses_look_inverted(poses)
    verdict = poses_look_inverted([rigid_inverse(T) for T in poses])[0]
    print(f"examples/rendered_room: down-axis agreement given {given:.2f}, inverted "
          f"{inverse:.2f}; inverted flagged: {verdict}")


if __name__ == "__main__":
    main()
