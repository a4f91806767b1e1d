"""Synthetic solves of one object: noise-free, robust to outliers, from a bad start."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from tests.graph.scenes import config, errors, video_problem
from vid2cad_fg.graph.factors.base import CENTRE, LOGSCALE, ROT
from vid2cad_fg.graph.factors.centre import centre_rays
from vid2cad_fg.graph.solve import _optimize, _result, build_graph, solve_object
from vid2cad_fg.synth.video import NoiseProfile

SYMMETRIES = ["none", "rot2", "rot4", "inf"]
OUTLIERS_20 = NoiseProfile(box_px=1.0, centre_px=1.0, rot_deg=1.0, scale_rel=0.01,
                           flip_rate=0.2 / 3, box_outlier_rate=0.2 / 3,
                           scale_outlier_rate=0.2 / 3)


@pytest.mark.parametrize("symmetry", SYMMETRIES)
@pytest.mark.parametrize("centre_term", ["ray", "paper", "reprojection"])
def test_noise_free_recovers_truth(tmp_path, symmetry, centre_term):
    problem, gt, _ = video_problem(tmp_path, symmetry, n_frames=20)
    assert problem.n == 20
    result = solve_object(problem, config(centre_term=centre_term))
    t_err, r_err, s_err = errors(result, gt)
    assert result.status == "converged"
    assert t_err < 0.01 and r_err < 1.0 and s_err < 0.01


@pytest.mark.parametrize("symmetry", SYMMETRIES)
def test_converges_from_a_bad_start(tmp_path, symmetry):
    """LM itself (not the initialisation) recovers the truth: start 30 cm, 15 deg, 30 % off."""
    problem, gt, _ = video_problem(tmp_path, symmetry, n_frames=20, seed=1)
    cfg = config()
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    graph = build_graph(problem, cfg, origins, dirs, problem.symmetry)
    truth = solve_object(problem, cfg)
    values = gtsam.Values()
    values.insert(ROT, gtsam.Rot3(truth.R).retract(np.deg2rad(15) * np.array([0.6, 0.8, 0])))
    values.insert(CENTRE, truth.centre + np.array([0.3, -0.2, 0.1]))
    values.insert(LOGSCALE, np.log(truth.s * 1.3))
    start_err = errors(_result(problem, values, "", 0, 0, 0, None), gt)
    assert start_err[0] > 0.2
    solved, _ = _optimize(graph, values, cfg["solver"])
    t_err, r_err, s_err = errors(_result(problem, solved, "", 0, 0, 0, None), gt)
    assert t_err < 0.01 and r_err < 1.0 and s_err < 0.01


@pytest.mark.parametrize("symmetry", SYMMETRIES)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_robust_to_20_percent_outlier_frames(tmp_path, symmetry, seed):
    problem, gt, _ = video_problem(tmp_path, symmetry, n_frames=40, seed=seed,
                                     profile=OUTLIERS_20)
    result = solve_object(problem, config())
    t_err, r_err, s_err = errors(result, gt)
    assert t_err < 0.05 and r_err < 5.0 and s_err < 0.05


def test_outlier_profile_really_has_outliers(tmp_path):
    """Guard for the test above: the flips and displaced boxes are there and hurt a mean."""
    problem, gt, _ = video_problem(tmp_path, "none", n_frames=40, seed=0, profile=OUTLIERS_20)
    R_gt_cam = np.einsum("nij,jk->nik", problem.T_cw[:, :3, :3],
                         _quat(gt["q"]))
    angles = [np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))
              for a, b in zip(problem.rotations, R_gt_cam)]
    assert sum(a > 90 for a in angles) >= 1
    scale_ratio = problem.scales / np.asarray(gt["s"])
    assert np.any(scale_ratio > 1.4)


def test_covariance_is_psd_and_shrinks_with_more_frames(tmp_path):
    covs = []
    for n in (10, 40):
        problem, _, _ = video_problem(tmp_path, "none", n_frames=n, seed=3, profile="noisy")
        result = solve_object(problem, config(covariance=True))
        C = result.covariance
        assert C.shape == (9, 9)
        assert np.allclose(C, C.T, atol=1e-12)
        assert np.linalg.eigvalsh(C).min() > 0
        covs.append(np.trace(C[3:6, 3:6]))
    assert covs[1] < covs[0]


def _quat(q):
    from vid2cad_fg.geometry import quat_to_matrix

    return quat_to_matrix(np.asarray(q))


@pytest.mark.parametrize("centre_term", ["ray", "paper"])
def test_warm_start_from_a_solution_stays_there(tmp_path, centre_term):
    """``solve_object(..., start=result)`` (the floor pass's re-solve) starts at ``result``:
    at an optimum it returns the same pose and status, at once with the ``ray`` term
    (``paper`` re-initialises its per-frame auxiliaries and takes a few steps again)."""
    problem, _, _ = video_problem(tmp_path, "none", n_frames=12, seed=2, profile="noisy")
    cfg = config(centre_term=centre_term)
    first = solve_object(problem, cfg)
    again = solve_object(problem, cfg, start=first)
    if centre_term == "ray":
        assert again.iterations <= 1 < first.iterations
    assert again.status == first.status
    np.testing.assert_allclose(again.centre, first.centre, atol=1e-3)
    np.testing.assert_allclose(again.s, first.s, rtol=1e-3)
    assert again.cost <= first.cost * (1 + 1e-3)
