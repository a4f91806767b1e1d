#!/usr/bin/env python
"""Calibration of the refined solve's object covariances on simulated pose drift.

Each seeded simulated video (drifted as in tools/bench_refine.py, given association so that an
object's track id is its ground-truth id) is solved with ``cameras.refine`` (one round) and
``solver.covariance`` twice: with the covariances as written (the cameras' uncertainty added,
``graph.scene.camera_covariances``) and with the cameras held fixed (that part left out).
Printed: the share of the objects' translation errors inside their predicted 95 % ellipsoid
(Mahalanobis d^2 <= 7.815, 3 dof; a calibrated covariance gives about 0.95) and the median d^2
(about 2.37 when calibrated).

    python tools/refine_covariance.py --seed 0 --videos 6
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vid2cad_fg.graph import scene
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.drift import drift_poses
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.pipeline import solve

CHI2_95_3DOF = 7.815
CONFIG = {"association": {"mode": "given"}, "solver": {"workers": 1, "covariance": True},
          "cameras": {"refine": True, "rounds": 1}}


def distances(doc: dict, scene_doc: dict) -> list[float]:
    """Mahalanobis d^2 of each object's translation error under its covariance's t block."""
    truth = {o["id"]: np.asarray(o["t"]) for o in scene_doc["objects"]}
    out = []
    for o in doc["objects"]:
        if o.get("covariance") is not None:
            C = np.asarray(o["covariance"])[3:6, 3:6]
            e = np.asarray(o["t"]) - truth[o["track_ids"][0]]
            out.append(float(e @ np.linalg.solve(C, e)))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--videos", type=int, default=6)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--profile", default="medium")
    args = ap.parse_args()
    full = scene.camera_covariances
    d2: dict[str, list[float]] = {"cameras held fixed": [], "cameras free (written)": []}
    for seed in range(args.seed, args.seed + args.videos):
        with tempfile.TemporaryDirectory() as tmp:
            video = generate(Path(tmp), seed=seed, n_objects=5, n_frames=args.frames,
                             profile=args.profile)
            ds = parse_detections(drift_poses(video.detections, seed), base_dir=Path(tmp))
            for name in d2:
                scene.camera_covariances = full if "free" in name else (lambda *a: {})
                d2[name] += distances(solve(ds, CONFIG).to_json(), video.scene)
    scene.camera_covariances = full
    for name, x in d2.items():
        x = np.asarray(x)
        print(f"{name}: {len(x)} objects, inside the 95 % ellipsoid "
              f"{np.mean(x <= CHI2_95_3DOF):.2f}, median d^2 {np.median(x):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
