"""Calibrated covariances of the online mapper (vid2cad_fg/online/covariance.py): equal to
the batch solve's calibration at the same estimate, and calibrated over many simulated
objects (issue 16: the share of translation errors inside the predicted 95 % ellipsoid in
[85 %, 99 %])."""

from __future__ import annotations

import numpy as np
import pytest

from vid2cad_fg.associate.tracker import track_detections
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.graph.solve import object_covariance, solve_object
from vid2cad_fg.io import parse_detections
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.online import OnlineMapper
from vid2cad_fg.online.covariance import object_covariance_online
from vid2cad_fg.pipeline import build_problems

from .helpers import header

CHI2_3DOF_95 = 7.814728


def _problems(cfg: dict):
    video = generate(None, seed=0, n_objects=4, n_frames=30, profile="noisy")
    ds = parse_detections(video.detections)
    return build_problems(ds, cfg, track_detections(ds, cfg))


@pytest.mark.parametrize("change", [{}, {"solver": {"centre_term": "ray"}},
                                    {"solver": {"use_box_term": False}}])
def test_stacked_calibration_equals_the_batch_calibration(change):
    cfg = merge(default_config(), change)
    problems = _problems(cfg)
    assert len(problems) >= 3
    for p in problems:
        r = solve_object(p, cfg)
        want = object_covariance(p, cfg, r.R, r.centre, r.s)
        got = object_covariance_online(p, cfg, r.R, r.centre, r.s)
        assert np.allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_online_translation_errors_fill_the_predicted_95_percent_ellipsoids():
    """Over ~50 simulated objects, the share of the online estimates' CAD-origin errors
    (result() at the end of the video, before finish()) inside their 95 % ellipsoids."""
    inside, total = 0, 0
    for seed in range(6):
        video = generate(None, seed=seed, n_objects=8, n_frames=20, profile="noisy")
        mapper = OnlineMapper(header(video.detections),
                              {"solver": {"covariance": True, "workers": 1},
                               "association": {"mode": "given"}})
        for frame in video.detections["frames"]:
            mapper.add_frame(frame)
        truth = {o["id"]: o for o in video.scene["objects"]}
        for obj in mapper.result()["objects"]:
            err = np.subtract(obj["t"], truth[obj["track_ids"][0]]["t"])
            C = np.asarray(obj["covariance"])[3:6, 3:6]
            inside += float(err @ np.linalg.solve(C, err)) <= CHI2_3DOF_95
            total += 1
    assert total >= 40
    assert 0.85 <= inside / total <= 0.99, (inside, total)
