"""Synthetic single-object problems for the solver tests (deterministic per seed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vid2cad_fg.associate import associate
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.cads import MODELS
from vid2cad_fg.kit.synth.simulate import NoiseProfile, synth_video
from vid2cad_fg.pipeline import build_problems

CAD_FOR_SYMMETRY = {sym: cad_id for cad_id, (_, sym) in MODELS.items()}


def config(**solver) -> dict:
    """Default config with ``solver`` keys overridden."""
    return merge(default_config(), {"solver": solver})


def video_problem(tmp: Path, symmetry: str, n_frames: int = 20, seed: int = 0,
                  profile: str | NoiseProfile = "clean", doc_hook=None, cad_id: str | None = None):
    """(ObjectProblem, ground-truth object dict, detections doc) of one object (of CAD
    ``cad_id``, else of a CAD with that symmetry)."""
    cad_id = cad_id or CAD_FOR_SYMMETRY[symmetry]
    det, scene = synth_video(tmp, seed=seed, n_objects=1, n_frames=n_frames, profile=profile,
                             cad_ids=[cad_id])
    if doc_hook is not None:
        doc_hook(det)
    ds = parse_detections(det, file="synthetic.json", base_dir=tmp)
    cfg = merge(default_config(), {"association": {"mode": "given"}})
    (problem,) = build_problems(ds, cfg, associate(ds, cfg))
    return problem, scene["objects"][0], det


def errors(result, gt: dict) -> tuple[float, float, float]:
    """(metres, degrees, scale fraction) errors of an ObjectResult against a scene object."""
    from vid2cad_fg.core.geometry import quat_to_matrix, symmetric_rotation_error

    t_err = float(np.linalg.norm(result.t - np.asarray(gt["t"])))
    r_err = np.degrees(symmetric_rotation_error(result.R, quat_to_matrix(gt["q"]),
                                                gt["symmetry"]))
    s_err = float(abs(np.mean(result.s / np.asarray(gt["s"])) - 1.0))
    return t_err, float(r_err), s_err
