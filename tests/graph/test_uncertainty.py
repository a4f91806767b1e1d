"""Calibrated covariances (vid2cad_fg/graph/uncertainty.py): the variance factors on a linear
problem with a known noise level, and the calibration of the batch solve's covariances over
many simulated objects (issue 16)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from vid2cad_fg.graph.frame_terms import Term
from vid2cad_fg.graph.uncertainty import calibrated_covariance
from vid2cad_fg.kit.synth.simulate import generate
from vid2cad_fg.pipeline import solve

CHI2_3DOF_95 = 7.814728


def _point_terms(true_sigma: float, model_sigma: float, n: int, kink: float | None):
    """n noisy measurements of a Point3 at the origin, and their least-squares estimate."""
    rng = np.random.default_rng(7)
    z = rng.normal(0.0, true_sigma, (n, 3))
    key = gtsam.symbol("x", 0)
    noise = gtsam.noiseModel.Isotropic.Sigma(3, model_sigma)
    terms = [Term("p", gtsam.PriorFactorPoint3(key, zi, noise), i, 3, kink)
             for i, zi in enumerate(z)]
    values = gtsam.Values()
    values.insert(key, z.mean(0))
    return terms, values, key


def test_gaussian_terms_get_the_noise_they_show():
    terms, values, key = _point_terms(true_sigma=0.2, model_sigma=1.0, n=400, kink=None)
    C = calibrated_covariance(terms, values, [key])
    assert np.allclose(C, np.eye(3) * 0.2**2 / 400, rtol=0.15)


def test_a_linear_huber_kernel_gets_the_median_variance():
    """A kink far inside the noise: the estimate is a median, variance pi/2 sigma^2 / n."""
    terms, values, key = _point_terms(true_sigma=1.0, model_sigma=1.0, n=4000, kink=0.05)
    values.update(key, np.median([t.factor.prior() for t in terms], axis=0))
    C = calibrated_covariance(terms, values, [key])
    assert np.allclose(np.diag(C), np.pi / 2 / 4000, rtol=0.2)


def test_priors_and_low_redundancy_terms_are_not_rescaled():
    terms, values, key = _point_terms(true_sigma=0.2, model_sigma=1.0, n=1, kink=None)
    C = calibrated_covariance(terms, values, [key])
    assert np.allclose(C, np.eye(3))


@pytest.mark.parametrize("profile", ["noisy"])
def test_translation_errors_fill_the_predicted_95_percent_ellipsoids(profile):
    """Over ~50 simulated objects, the share of CAD-origin translation errors inside the
    predicted 95 % ellipsoid (chi-square, 3 dof) lies in [85 %, 99 %]."""
    inside, total = 0, 0
    for seed in range(6):
        video = generate(None, seed=seed, n_objects=8, n_frames=20, profile=profile)
        result = solve(video.detections, {"solver": {"covariance": True, "workers": 1},
                                          "association": {"mode": "given"}})
        truth = {o["id"]: o for o in video.scene["objects"]}
        for obj in result.objects:
            err = np.subtract(obj["t"], truth[obj["track_ids"][0]]["t"])
            C = np.asarray(obj["covariance"])[3:6, 3:6]
            inside += float(err @ np.linalg.solve(C, err)) <= CHI2_3DOF_95
            total += 1
    assert total >= 40
    assert 0.85 <= inside / total <= 0.99
