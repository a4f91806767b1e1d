"""The online mapper's start solves (vid2cad_fg/online/start.py): gtsam's Levenberg-Marquardt
on the stacked terms equals ``solve_object`` (the factor graph) to rounding."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

import vid2cad_fg.online.mapper as mapper_module
from tests.graph.scenes import config, errors, video_problem
from tests.online.helpers import assert_close_objects, header, video
from vid2cad_fg.core.geometry import matrix_to_quat, quat_to_matrix, rot_y
from vid2cad_fg.core.rays import centre_rays
from vid2cad_fg.graph import add_weak_priors, insert_object_values
from vid2cad_fg.graph.factors.base import CENTRE, LOGSCALE, ROT
from vid2cad_fg.graph.problem import build_problem
from vid2cad_fg.graph.solve import ObjectResult, build_graph, solve_object
from vid2cad_fg.graph.stacked import StackedTerms
from vid2cad_fg.online import OnlineMapper
from vid2cad_fg.online import start as start_module
from vid2cad_fg.online.start import State, linearise, start_solve

CASES = [("none", "angular", 5), ("rot2", "ray", 5), ("rot4", "angular", 100),
         ("inf", "angular", 5), ("none", "ray", 100)]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: "-".join(map(str, c)))
def case(request, tmp_path_factory):
    symmetry, centre, iterations = request.param
    problem, gt, _ = video_problem(tmp_path_factory.mktemp(symmetry), symmetry, n_frames=12,
                                   seed=3, profile="medium")
    return problem, gt, config(centre_term=centre, max_iterations=iterations, covariance=False)


def _first(problem, n: int):
    """The problem of the first ``n`` detections (a start solve's)."""
    return build_problem(problem.observations[:n], problem.cls, problem.symmetry,
                         problem.verts + problem.box_centre, problem.box_centre,
                         problem.box_kind, problem.cad_id)


def _assert_equal(a: ObjectResult, b: ObjectResult) -> None:
    assert (a.status, a.iterations) == (b.status, b.iterations)
    np.testing.assert_allclose(a.R, b.R, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.centre, b.centre, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.s, b.s, rtol=1e-8, atol=0)
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-8)
    assert a.cost == pytest.approx(b.cost, rel=1e-9)
    assert a.initial_cost == pytest.approx(b.initial_cost, rel=1e-9)


@pytest.mark.parametrize("n", [2, 3, 6, 12])
def test_a_cold_start_solve_equals_solve_object(case, n):
    problem, _, cfg = case
    problem = _first(problem, n)
    assert problem.n == n
    start = start_solve(problem, cfg)
    _assert_equal(start.result, solve_object(problem, cfg))
    r = start.result                             # the terms' information at the result
    ref = StackedTerms(problem, cfg).information(r.R, r.centre, np.log(r.s))
    for mine, theirs in zip(start.information, ref):
        np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-9 * np.abs(ref[0]).max())


def test_a_warm_re_solve_with_yaw_retries_equals_solve_object(case):
    problem, gt, cfg = case
    R = quat_to_matrix(gt["q"]) @ gtsam.Rot3.Expmap(np.array([0.1, -0.2, 0.15])).matrix()
    s = np.asarray(gt["s"]) * 1.1
    centre = np.asarray(gt["t"]) + R @ (s * problem.box_centre) + 0.05
    start = ObjectResult(R=R, centre=centre, s=s, t=np.asarray(gt["t"]),
                         q=matrix_to_quat(R), status="converged", cost=0.0, initial_cost=0.0,
                         iterations=0)
    for retry in (False, True):
        _assert_equal(start_solve(problem, cfg, start, retry).result,
                      solve_object(problem, cfg, start, retry))


def test_the_yaw_re_solve_that_wins_is_taken(tmp_path, monkeypatch):
    """A sofa whose per-frame rotations are mostly turned by 90 degrees (as in
    tests/graph/test_solve.py): only a re-solve from the turned copy reaches the truth."""
    problem, gt, _ = video_problem(tmp_path, "none", n_frames=20, cad_id="synth/sofa_straight")
    problem.rotations[:12] = problem.rotations[:12] @ rot_y(np.pi / 2)
    cfg = config(yaw_hypothesis_support=0.05, covariance=False)
    runs = []
    lm = start_module.levenberg_marquardt
    monkeypatch.setattr(start_module, "levenberg_marquardt",
                        lambda *a: runs.append(lm(*a)) or runs[-1])
    result = start_solve(problem, cfg).result
    assert len(runs) >= 2 and result.cost == min(r.cost for r in runs) < runs[0].cost
    t_err, r_err, _ = errors(result, gt)
    assert t_err < 0.02 and r_err < 2.0
    _assert_equal(result, solve_object(problem, cfg))
    stuck = start_solve(problem, config(yaw_hypothesis_support=0.0, covariance=False)).result
    assert errors(stuck, gt)[1] > 60.0


def test_linearise_equals_the_graph_with_its_weak_priors(case):
    """The terms and weak priors linearised: the batch graph's Hessian and error."""
    problem, _, cfg = case
    rays = centre_rays(problem.K, problem.T_cw, problem.centres)
    terms = StackedTerms(problem, cfg, rays)
    graph = build_graph(problem, cfg, *rays, problem.symmetry)
    rng = np.random.default_rng(5)
    for _ in range(3):
        x = State(gtsam.Rot3.Expmap(rng.normal(0.0, 1.0, 3)).matrix(),
                  rng.normal(0.0, 2.0, 3), rng.normal(0.0, 0.3, 3))
        values = _values(x)
        lin = linearise(terms, x)
        assert lin.cost == pytest.approx(graph.error(values), rel=1e-10)
        ref = _information(gtsam.HessianFactor(graph.linearize(values)))
        mine = np.block([[lin.G, lin.g[:, None]], [lin.g[None, :], np.array([[lin.f]])]])
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def _values(x: State) -> gtsam.Values:
    values = gtsam.Values()
    insert_object_values(values, x.R, x.centre, np.exp(x.log_s))
    return values


def _information(hessian: gtsam.HessianFactor) -> np.ndarray:
    """A (10, 10) augmented information in the factor's key order -> rot, centre, log s."""
    offset = {ROT: 0, CENTRE: 3, LOGSCALE: 6}
    idx = np.concatenate([np.arange(offset[k], offset[k] + 3) for k in list(hessian.keys())]
                         + [[9]])
    aug = hessian.augmentedInformation()
    out = np.empty_like(aug)
    out[np.ix_(idx, idx)] = aug
    return out


class _NoTerms:
    """No data terms: :func:`linearise` of the weak priors alone."""

    def linearised(self, R, centre, log_s):
        return np.zeros((9, 9)), np.zeros(9), 0.0, 0.0


def test_the_weak_priors_alone_are_gtsams():
    """Far from identity, where the rotation prior's Jacobian is not the identity."""
    x = State(gtsam.Rot3.Expmap(np.array([0.4, -1.2, 2.0])).matrix(), np.array([3.0, -2, 1]),
              np.array([0.2, -0.1, 0.3]))
    priors = gtsam.NonlinearFactorGraph()
    add_weak_priors(priors)
    lin = linearise(_NoTerms(), x)
    assert lin.cost == pytest.approx(priors.error(_values(x)), rel=1e-12)
    ref = _information(gtsam.HessianFactor(priors.linearize(_values(x))))
    mine = np.block([[lin.G, lin.g[:, None]], [lin.g[None, :], np.array([[lin.f]])]])
    np.testing.assert_allclose(mine, ref, rtol=1e-10, atol=1e-20)
    assert np.abs(lin.G[:3, :3] - lin.G[0, 0] * np.eye(3)).max() > 1e-3 * lin.G[0, 0]


def test_other_centre_forms_use_solve_object(tmp_path):
    problem, _, _ = video_problem(tmp_path, "none", n_frames=6)
    cfg = config(centre_term="paper", max_iterations=5, covariance=False)
    a, b = start_solve(problem, cfg).result, solve_object(problem, cfg)
    assert (a.status, a.iterations, a.cost) == (b.status, b.iterations, b.cost)
    np.testing.assert_array_equal(a.t, b.t)


@pytest.mark.parametrize("hostile", ["inf-vertex", "huge-scales"])
def test_a_non_finite_object_is_a_numerical_failure(tmp_path, hostile):
    problem, _, _ = video_problem(tmp_path, "none", n_frames=6)
    if hostile == "inf-vertex":
        verts = problem.verts.copy()
        verts[0] = np.inf
        problem = dataclasses.replace(problem, verts=verts)
    else:
        scales = problem.scales.copy()
        scales[:, 2] = 1e308
        problem = dataclasses.replace(problem, scales=scales)
    result = start_solve(problem, config(max_iterations=5, covariance=False)).result
    assert result.status == "numerical-failure"
    for a in (result.R, result.t, result.s, result.q, result.centre):
        assert np.all(np.isfinite(a))


def test_a_new_objects_first_summary_is_its_start_solves_linearisation(tmp_path, monkeypatch):
    """The mapper takes the start solve's information at the result as the new object's
    summary instead of evaluating the terms again: the same estimates, fewer evaluations."""
    doc = video(tmp_path, seed=3, n_objects=4, n_frames=20, profile="medium")
    cfg = {"solver": {"workers": 1}}

    def fed():
        mapper, items = OnlineMapper(header(doc), cfg, base_dir=tmp_path), []
        evaluate = mapper._stacked_terms
        mapper._stacked_terms = lambda todo: items.extend(todo) or evaluate(todo)
        for frame in doc["frames"]:
            mapper.add_frame(frame)
        return mapper, len(items)

    reused, n_reused = fed()
    monkeypatch.setattr(mapper_module, "start_solve",
                        lambda *a, **k: start_module.Start(start_solve(*a, **k).result, None))
    fresh, n_fresh = fed()
    created = len(reused._objects)
    assert created >= 3 and n_reused <= n_fresh - created
    a, b = reused.result()["objects"], fresh.result()["objects"]
    assert len(a) >= 3
    assert_close_objects(a, b, 1e-7, 1e-7)
    np.testing.assert_allclose([o["cost"] for o in a], [o["cost"] for o in b], rtol=1e-7)
