"""The numpy evaluation of one object's stacked terms (graph/stacked.py) against the graph
of add_object_factors (its twin: error, linearisation, information), numerical Jacobians,
and a synthetic solve that recovers the truth."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pytest

from tests.graph.helpers import box_state
from tests.graph.scenes import config, errors, video_problem
from vid2cad_fg.core.geometry import matrix_to_quat
from vid2cad_fg.graph import ObjectKeys, add_object_factors, insert_object_values
from vid2cad_fg.graph.factors.box import box_residual
from vid2cad_fg.graph.scene import PER_FRAME
from vid2cad_fg.graph.solve import ObjectResult
from vid2cad_fg.graph.stacked import DIM, StackedTerms, box_rows, supported

KEYS = ObjectKeys.for_object(3)
CASES = [("none", "angular", "pixels"), ("rot2", "ray", "pixels"),
         ("rot4", "angular", "normalized"), ("inf", "angular", "pixels")]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: "-".join(c))
def case(request, tmp_path_factory):
    symmetry, centre, units = request.param
    problem, gt, _ = video_problem(tmp_path_factory.mktemp(symmetry), symmetry, n_frames=12,
                                   seed=2, profile="high")
    cfg = config(centre_term=centre, image_units=units)
    return problem, gt, cfg


def _states(problem, n: int = 4):
    """Perturbed states (R, centre, log s) around a rough estimate of the object."""
    rng = np.random.default_rng(7)
    T = problem.T_cw[problem.n // 2]
    centre0 = T[:3, :3].T @ (np.array([0.0, 0.0, 3.0]) - T[:3, 3])
    out = []
    for _ in range(n):
        R = gtsam.Rot3.Expmap(rng.normal(0.0, 0.8, 3)).matrix()
        out.append((R, centre0 + rng.normal(0.0, 0.5, 3), rng.normal(0.0, 0.3, 3)))
    return out


def _graph(problem, cfg, R, centre, log_s):
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    add_object_factors(graph, problem, cfg, keys=KEYS)
    insert_object_values(values, R, centre, np.exp(log_s), KEYS)
    return graph, values


def _columns(factor, A: np.ndarray) -> np.ndarray:
    """A linear factor's (m, d) Jacobian spread onto the 9 columns rot, centre, log s."""
    offset = {KEYS.rot: 0, KEYS.centre: 3, KEYS.logscale: 6}
    out, col = np.zeros((len(A), DIM)), 0
    for key in list(factor.keys()):
        out[:, offset[key]:offset[key] + 3] = A[:, col:col + 3]
        col += 3
    return out


def _ordered(problem_info: np.ndarray, keys) -> np.ndarray:
    """A (10, 10) augmented information in the factor's key order -> rot, centre, log s."""
    offset = {KEYS.rot: 0, KEYS.centre: 3, KEYS.logscale: 6}
    idx = np.concatenate([np.arange(offset[k], offset[k] + 3) for k in keys] + [[9]])
    out = np.empty_like(problem_info)
    out[np.ix_(idx, idx)] = problem_info
    return out


def test_error_and_linearisation_equal_the_factor_graphs(case):
    problem, _, cfg = case
    terms = StackedTerms(problem, cfg)
    assert terms.names == ["t", "R", "sb", "s"]
    kinked = 0
    for R, centre, log_s in _states(problem):
        graph, values = _graph(problem, cfg, R, centre, log_s)
        assert terms.error(R, centre, log_s) == pytest.approx(graph.error(values), rel=1e-9)
        A, b = terms.whitened(R, centre, log_s)
        linear = graph.linearize(values)
        rows = [linear.at(i).jacobian() for i in range(linear.size())]
        A_ref = np.concatenate([_columns(linear.at(i), a) for i, (a, _) in enumerate(rows)])
        b_ref = np.concatenate([bb for _, bb in rows])
        scale = np.abs(A_ref).max()
        np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-9 * np.abs(b_ref).max())
        hessian = gtsam.HessianFactor(linear)
        G, g, f = terms.information(R, centre, log_s)
        mine = np.block([[G, g[:, None]], [g[None, :], np.array([[f]])]])
        ref = _ordered(hessian.augmentedInformation(), list(hessian.keys()))
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
        factor = terms.hessian_factor(KEYS, R, centre, log_s)
        delta = gtsam.VectorValues()
        for key, d in zip((KEYS.rot, KEYS.centre, KEYS.logscale), np.split(np.arange(9.0), 3)):
            delta.insert(key, 0.01 * d)
        assert factor.error(delta) == pytest.approx(hessian.error(delta), rel=1e-9)
        unweighted = np.abs(b) < np.abs(terms.whitened_residuals(R, centre, log_s)) - 1e-12
        kinked += int(unweighted.sum())
    assert kinked > 0                   # the Huber kernels were active somewhere


def test_jacobians_are_the_numerical_ones(case):
    problem, _, cfg = case
    terms = StackedTerms(problem, cfg)
    eps = 1e-6
    for R, centre, log_s in _states(problem, 2):
        for term in terms.terms:
            _, J = term.evaluate(R, centre, log_s, True)
            numeric = np.zeros_like(J)
            for j in range(J.shape[1]):         # the term's own columns
                d = np.zeros(DIM)
                d[term.col + j] = eps
                plus = _moved(term, R, centre, log_s, d)
                minus = _moved(term, R, centre, log_s, -d)
                numeric[:, j] = (plus - minus) / (2 * eps)
            others = np.zeros(DIM)
            others[[c for c in range(DIM) if not term.col <= c < term.col + J.shape[1]]] = 0.1
            np.testing.assert_array_equal(_moved(term, R, centre, log_s, others),
                                          term.evaluate(R, centre, log_s, False)[0])
            scale = max(np.abs(J).max(), 1e-12)
            np.testing.assert_allclose(J, numeric, rtol=0, atol=1e-5 * scale,
                                       err_msg=term.name)


def _moved(term, R, centre, log_s, d):
    R2 = R @ gtsam.Rot3.Expmap(d[:3]).matrix()
    return term.evaluate(R2, centre + d[3:6], log_s + d[6:], False)[0]


def test_gauss_newton_on_the_information_recovers_the_truth(tmp_path):
    problem, gt, _ = video_problem(tmp_path, "none", n_frames=15, seed=4, profile="clean")
    cfg = config()
    terms = StackedTerms(problem, cfg)
    R = np.asarray(gtsam.Rot3.Quaternion(*gt["q"]).matrix())
    s = np.asarray(gt["s"])
    box = R @ (s * problem.box_centre) + np.asarray(gt["t"])
    rng = np.random.default_rng(0)
    R = R @ gtsam.Rot3.Expmap(rng.normal(0, 0.15, 3)).matrix()
    centre, log_s = box + rng.normal(0, 0.1, 3), np.log(s) + rng.normal(0, 0.1, 3)
    start = terms.error(R, centre, log_s)
    for _ in range(15):
        G, g, _ = terms.information(R, centre, log_s)
        d = np.linalg.solve(G + 1e-9 * np.eye(DIM), g)
        R, centre, log_s = R @ gtsam.Rot3.Expmap(d[:3]).matrix(), centre + d[3:6], log_s + d[6:]
    assert terms.error(R, centre, log_s) < 1e-3 * start
    t = centre - R @ (np.exp(log_s) * problem.box_centre)
    result = ObjectResult(R=R, centre=centre, s=np.exp(log_s), t=t, q=matrix_to_quat(R),
                          status="converged", cost=0.0, initial_cost=0.0, iterations=0)
    t_err, r_err, s_err = errors(result, gt)
    assert t_err < 0.01 and r_err < 1.0 and s_err < 0.01


def test_unsupported_terms_are_refused(case):
    problem, _, cfg = case
    paper = config(centre_term="paper")
    assert not supported(problem, paper)
    floor = dataclasses.replace(problem, floor=(np.array([0.0, 0.0, 1.0]), 0.0))
    assert not supported(floor, cfg)
    with pytest.raises(ValueError, match="split centre term"):
        StackedTerms(floor, cfg)
    assert supported(problem, cfg)


@pytest.mark.parametrize("kind,near_case", [("amodal", False), ("modal", False),
                                            ("amodal", True)])
@pytest.mark.parametrize("seed", range(3))
def test_box_rows_equal_box_residual(seed, kind, near_case):
    st = box_state(seed, kind, near_case, n=6)
    args = (st["R"], st["t"], st["log_s"], st["verts"], st["K"], st["T"], st["boxes"],
            st["mask"], st["near"])
    r, J = box_rows(*args)
    r_ref, J_ref = box_residual(*args)
    np.testing.assert_array_equal(r, r_ref)            # the same expressions
    J_ref = np.hstack(J_ref)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9 * np.abs(J_ref).max())
    assert box_rows(*args, jacobians=False)[1] is None
    if near_case:                                      # a clamped extreme vertex
        assert st["clamped_extreme"].any()


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """Problems of different symmetries, lengths and vertex counts, one without rotation
    predictions and one with scales on some frames only."""
    out = []
    for i, (symmetry, n) in enumerate([("none", 12), ("rot2", 5), ("inf", 20), ("rot4", 9),
                                       ("none", 3), ("inf", 7)]):
        problem, _, _ = video_problem(tmp_path_factory.mktemp(f"mixed{i}"), symmetry,
                                      n_frames=n, seed=10 + i, profile="high")
        out.append(problem)
    out[1] = dataclasses.replace(out[1], verts=out[1].verts[:-3])
    out[4] = dataclasses.replace(out[4], has_rotation=np.zeros(out[4].n, bool))
    scales = out[5].scales.copy()
    scales[::2] = np.nan
    out[5] = dataclasses.replace(out[5], scales=scales)
    return out


@pytest.mark.parametrize("centre,units", [("angular", "pixels"), ("ray", "normalized")])
def test_batch_information_equals_each_objects(mixed, centre, units):
    from vid2cad_fg.core.rays import centre_rays
    from vid2cad_fg.graph.factors.box import box_mask
    from vid2cad_fg.graph.stacked import StackedBatch

    cfg = config(centre_term=centre, image_units=units)
    items = [(p, centre_rays(p.K, p.T_cw, p.centres),
              box_mask(p.boxes, p.size[:, 0], p.size[:, 1], p.box_kind,
                       cfg["modal"]["border_margin"])) for p in mixed]
    states = [_states(p, 1)[0] for p in mixed]
    R, C, L = (np.stack([s[i] for s in states]) for i in range(3))
    for order in (list(range(len(mixed))), [3, 0, 5, 1], [2]):
        batch = StackedBatch([items[i] for i in order], cfg)
        G, g, f = batch.information(R[order], C[order], L[order])
        assert G.shape == (len(order), DIM, DIM)
        for j, i in enumerate(order):
            G_ref, g_ref, f_ref = StackedTerms(*items[i][:1], cfg, items[i][1],
                                               items[i][2]).information(R[i], C[i], L[i])
            np.testing.assert_allclose(G[j], G_ref, rtol=0, atol=1e-12 * np.abs(G_ref).max())
            np.testing.assert_allclose(g[j], g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
            assert f[j] == pytest.approx(f_ref, rel=1e-12)
    assert not mixed[4].has_rotation.any()
    assert len({len(p.verts) for p in mixed}) > 1          # padded vertex sets


def test_batch_refuses_non_finite_states(mixed):
    from vid2cad_fg.core.errors import SolverError
    from vid2cad_fg.core.rays import centre_rays
    from vid2cad_fg.graph.stacked import StackedBatch

    cfg = config()
    items = [(p, centre_rays(p.K, p.T_cw, p.centres), np.ones((p.n, 4))) for p in mixed[:2]]
    batch = StackedBatch(items, cfg)
    R, C, L = (np.stack([s[i] for s in (_states(p, 1)[0] for p in mixed[:2])])
               for i in range(3))
    batch.information(R, C, L)
    C[1, 0] = np.nan
    with pytest.raises(SolverError, match="non-finite"):
        batch.information(R, C, L)


def test_batch_rows_equal_the_sliced_objects(mixed):
    from vid2cad_fg.core.rays import centre_rays
    from vid2cad_fg.graph.stacked import StackedBatch

    cfg = config(image_units="normalized")
    items = [(p, centre_rays(p.K, p.T_cw, p.centres), np.ones((p.n, 4))) for p in mixed]
    rows = [(1, p.n - 1) if p.n > 3 else (0, p.n) for p in mixed]
    states = [_states(p, 1)[0] for p in mixed]
    R, C, L = (np.stack([s[i] for s in states]) for i in range(3))
    G, g, f = StackedBatch(items, cfg, rows).information(R, C, L)
    for i, ((p, (o, d), mask), (lo, hi)) in enumerate(zip(items, rows)):
        part = dataclasses.replace(p, observations=p.observations[lo:hi],
                                   **{k: getattr(p, k)[lo:hi] for k in PER_FRAME})
        G_ref, g_ref, f_ref = StackedTerms(part, cfg, (o[lo:hi], d[lo:hi]),
                                           mask[lo:hi]).information(R[i], C[i], L[i])
        np.testing.assert_allclose(G[i], G_ref, rtol=0, atol=1e-12 * np.abs(G_ref).max())
        np.testing.assert_allclose(g[i], g_ref, rtol=0, atol=1e-12 * np.abs(g_ref).max())
        assert f[i] == pytest.approx(f_ref, rel=1e-12)
    assert any(hi - lo < p.n for p, (lo, hi) in zip(mixed, rows))


@pytest.mark.parametrize("seed", range(2))
def test_box_rows_of_cameras_without_skew_equal_box_residual(seed):
    st = box_state(seed, "amodal", False, n=6)
    K = st["K"].copy()
    assert K[:, 0, 1].any()                            # skewed: the test above
    K[:, 0, 1] = 0.0                                   # none: u leaves the skew product out
    args = (st["R"], st["t"], st["log_s"], st["verts"], K, st["T"], st["boxes"],
            st["mask"], st["near"])
    r, J = box_rows(*args)
    r_ref, J_ref = box_residual(*args)
    np.testing.assert_array_equal(r, r_ref)            # the same values bit for bit
    J_ref = np.hstack(J_ref)
    np.testing.assert_allclose(J, J_ref, rtol=0, atol=1e-9 * np.abs(J_ref).max())
    assert not np.array_equal(r, box_rows(st["R"], st["t"], st["log_s"], st["verts"],
                                          st["K"], *args[5:])[0])


def test_one_copy_rotation_rows_equal_rotation_rows():
    from vid2cad_fg.core.geometry import quat_to_matrix
    from vid2cad_fg.graph.factors.rotation import rotation_rows
    from vid2cad_fg.graph.stacked import _identity_rows

    rng = np.random.default_rng(4)
    B, R_pred = (np.stack([quat_to_matrix(q / np.linalg.norm(q))
                           for q in rng.normal(size=(50, 4))]) for _ in range(2))
    r, J = rotation_rows(B, R_pred, "none")
    mine_r, mine_J = _identity_rows(B, R_pred, 50)
    np.testing.assert_array_equal(mine_r, r.reshape(50, 9))     # bit for bit
    np.testing.assert_array_equal(mine_J, J.reshape(50, 9, 3))
