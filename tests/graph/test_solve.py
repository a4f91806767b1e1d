"""Synthetic solves of one object: noise-free, robust to outliers, from a bad start."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from tests.graph.scenes import config, errors, video_problem
from tests.tolerances import NUMERIC, ROUNDING
from vid2cad_fg.core.geometry import quat_to_matrix, rot_y, rotation_angle
from vid2cad_fg.graph.factors.base import CENTRE, LOGSCALE, ROT
from vid2cad_fg.graph.factors.centre import centre_rays
from vid2cad_fg.graph.solve import (
    _result,
    build_graph,
    footprint_aspect,
    initial_values,
    optimize_lm,
    solve_object,
    yaw_hypotheses,
)
from vid2cad_fg.kit.synth.simulate import NoiseProfile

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
    solved, _ = optimize_lm(graph, values, cfg["solver"])
    t_err, r_err, s_err = errors(_result(problem, solved, "", 0, 0, 0, None), gt)
    assert t_err < 0.01 and r_err < 1.0 and s_err < 0.01


def test_an_lm_run_carries_the_graphs_costs_at_its_start_and_solution(tmp_path):
    """The costs the optimizer reports are, to the bit, ``graph.error`` at the start and at
    the solution (the solve reports them instead of evaluating the graph again), and the
    object's reported cost and initial cost are the same numbers."""
    problem, _, _ = video_problem(tmp_path, "none", n_frames=20, seed=1)
    cfg = config()
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    graph = build_graph(problem, cfg, origins, dirs, problem.symmetry)
    _, values = initial_values(problem, cfg, origins, dirs, "none")
    run = optimize_lm(graph, values, cfg["solver"])
    solved, iterations = run
    assert iterations >= 1 and run.cost < run.initial_cost
    assert run.initial_cost == graph.error(values) and run.cost == graph.error(solved)
    result = solve_object(problem, config(yaw_hypothesis_support=0.0))
    assert result.initial_cost == run.initial_cost and result.cost == run.cost
    np.testing.assert_array_equal(result.centre, solved.atPoint3(CENTRE))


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
        assert np.allclose(C, C.T, atol=ROUNDING)
        assert np.linalg.eigvalsh(C).min() > 0
        covs.append(np.trace(C[3:6, 3:6]))
    assert covs[1] < covs[0]


def _quat(q):
    from vid2cad_fg.core.geometry import quat_to_matrix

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


def test_yaw_hypotheses_undo_a_majority_90_degree_flip(tmp_path):
    """12 of 20 frames predict the sofa turned by 90 degrees about its up axis. The votes
    pick the flip; only the box term (a sofa is twice as long as deep) can tell, and LM does
    not cross from one to the other, so the +-90 degree re-solves have to."""
    problem, gt, _ = video_problem(tmp_path, "none", n_frames=20, cad_id="synth/sofa_straight")
    problem.rotations[:12] = problem.rotations[:12] @ rot_y(np.pi / 2)
    stuck = errors(solve_object(problem, config(yaw_hypothesis_support=0.0)), gt)
    assert stuck[1] > 60.0
    assert footprint_aspect(problem, np.asarray(gt["s"])) > 1.5
    gated = errors(solve_object(problem, config(yaw_hypothesis_support=0.05,
                                                yaw_hypothesis_aspect=50.0)), gt)
    assert gated[1] > 60.0                      # footprint not elongated enough: not tried
    t_err, r_err, s_err = errors(solve_object(problem, config(yaw_hypothesis_support=0.05)), gt)
    assert t_err < 0.02 and r_err < 2.0 and s_err < 0.01


@pytest.mark.parametrize("symmetry, n_expected", [("none", 2), ("rot2", 1), ("rot4", 0),
                                                  ("inf", 0)])
def test_yaw_hypotheses_need_backing_votes(tmp_path, symmetry, n_expected):
    problem, gt, _ = video_problem(tmp_path, symmetry, n_frames=20)
    R = quat_to_matrix(gt["q"])
    assert yaw_hypotheses(problem, R, symmetry, 0.05) == []       # no vote is flipped
    problem.rotations[:2] = problem.rotations[:2] @ rot_y(np.pi / 2)
    problem.rotations[2:4] = problem.rotations[2:4] @ rot_y(-np.pi / 2)
    cands = yaw_hypotheses(problem, R, symmetry, 0.05)   # 2 of 20 votes each (rot2: 4, one copy)
    assert len(cands) == n_expected
    for cand in cands:
        assert np.degrees(rotation_angle(cand, R)) == pytest.approx(90.0, abs=1e-6)
    assert yaw_hypotheses(problem, R, symmetry, 0.25) == []       # too few votes
    assert yaw_hypotheses(problem, R, symmetry, 0.0) == []        # switched off


def test_a_failing_yaw_re_solve_keeps_the_first_solution(tmp_path, monkeypatch):
    import vid2cad_fg.graph.solve as solve_module

    problem, _, _ = video_problem(tmp_path, "none", n_frames=20, cad_id="synth/sofa_straight")
    problem.rotations[:12] = problem.rotations[:12] @ rot_y(np.pi / 2)
    first = solve_object(problem, config(yaw_hypothesis_support=0.0))
    calls = []

    def failing_after_first(graph, values, sol):
        calls.append(1)
        if len(calls) > 1:
            raise RuntimeError("indeterminant linear system")
        return optimize_lm(graph, values, sol)

    monkeypatch.setattr(solve_module, "optimize_lm", failing_after_first)
    result = solve_object(problem, config(yaw_hypothesis_support=0.05))
    assert len(calls) == 2                     # the first solve and the one backed re-solve
    assert result.status == "converged"
    np.testing.assert_allclose(result.R, first.R, atol=NUMERIC)


# --- issue 20: a hostile object fails alone, finite, as numerical-failure ---------------------

@pytest.mark.parametrize("hostile", ["inf-vertex", "huge-scales"])
def test_a_non_finite_object_is_a_numerical_failure_with_a_finite_pose(tmp_path, hostile):
    import dataclasses

    problem, _, _ = video_problem(tmp_path, "none", n_frames=6)
    if hostile == "inf-vertex":     # the box factor's initial cost raises (non-finite residual)
        verts = problem.verts.copy()
        verts[0] = np.inf
        problem = dataclasses.replace(problem, verts=verts)
    else:
        scales = problem.scales.copy()
        scales[:, 2] = 1e308
        problem = dataclasses.replace(problem, scales=scales)
    result = solve_object(problem, config())
    assert result.status == "numerical-failure"
    for a in (result.R, result.t, result.s, result.q, result.centre):
        assert np.all(np.isfinite(a))


def test_a_raising_initialisation_is_isolated_to_its_object(tmp_path, monkeypatch):
    import vid2cad_fg.graph.solve as mod

    problem, _, _ = video_problem(tmp_path, "none", n_frames=6)

    def boom(*args, **kwargs):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(mod, "triangulate", boom)
    result = solve_object(problem, config())
    assert result.status == "numerical-failure" and np.isnan(result.cost)
    assert np.all(np.isfinite(result.t))


@pytest.mark.parametrize("term", ["R", "sb", "t", "s"])
def test_a_zero_weight_turns_a_term_off_without_dividing_by_zero(tmp_path, term):
    from vid2cad_fg.core.config import default_config, merge

    problem, _, _ = video_problem(tmp_path, "none", n_frames=8)
    cfg = merge(default_config(), {"weights": {term: 0.0}})
    result = solve_object(problem, cfg)
    assert result.status != "numerical-failure" and np.isfinite(result.cost)
    assert np.all(np.isfinite(result.t)) and np.all(result.s > 0)
