"""paper-gd: the paper's objective by gradient descent from its constant start."""

from __future__ import annotations

import numpy as np
import pytest

import vid2cad_fg
from tests.baselines import cameras, observations, truth
from vid2cad_fg.baselines import paper_gd as pg
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import symmetric_rotation_error
from vid2cad_fg.core.types import DetectionSet, Frame
from vid2cad_fg.graph.factors.centre import translation_residual
from vid2cad_fg.graph.problem import build_problem


def problem(seed: int, symmetry: str = "none", n: int = 20, offset=(0.0, 0.0, 0.0)):
    """(ObjectProblem, truth) of one noise-free canonical-box object seen by ``n`` cameras."""
    rng = np.random.default_rng(seed)
    obj = truth(rng)
    obj["t"] = obj["t"] + np.asarray(offset)
    obs = observations(obj, cameras(rng, obj["t"], n))
    model = obj["model"]
    return build_problem(obs, "cabinet", symmetry, model.vertices, model.box_center,
                         "amodal"), obj


def config(**solver) -> dict:
    return merge(default_config(), {"solver": solver})


def errors(result, obj, symmetry):
    return (float(np.linalg.norm(result.t - obj["t"])),
            float(np.degrees(symmetric_rotation_error(result.R, obj["R"], symmetry))),
            float(abs(np.mean(result.s / obj["s"]) - 1)))


# without the warm-up (box term not turning R) the "none" seeds end 107-115 deg off
@pytest.mark.parametrize("seed, symmetry", [(0, "none"), (1, "none"), (7, "none"), (2, "inf")])
def test_noise_free_converges_from_the_constant_start(seed, symmetry):
    p, obj = problem(seed, symmetry)
    result = pg.solve_object_gd(p, config())
    t_err, r_err, s_err = errors(result, obj, symmetry)
    assert t_err < 0.05 and r_err < 5.0 and s_err < 0.05
    assert result.status in ("converged", "max-iterations")
    assert result.iterations == 3000 or result.status == "converged"
    assert result.cost < 0.01 * result.initial_cost


def test_without_the_warmup_the_box_term_locks_the_rotation(monkeypatch):
    monkeypatch.setattr(pg, "BOX_WARMUP", 0.0)
    p, obj = problem(1)
    _, r_err, _ = errors(pg.solve_object_gd(p, config()), obj, "none")
    assert r_err > 45.0


def generic_point(p, rng) -> pg.GdState:
    q = rng.normal(size=4)
    return pg.GdState(q / np.linalg.norm(q), rng.normal(0, 1, 3), rng.uniform(0.8, 1.6, 3),
                      p.centres + rng.normal(0, 20, (p.n, 2)), rng.uniform(1.5, 4.0, p.n))


@pytest.mark.parametrize("symmetry", ["none", "rot2", "rot4", "inf"])
@pytest.mark.parametrize("units", ["normalized", "pixels"])
def test_gradient_matches_central_differences(symmetry, units):
    p, _ = problem(3, symmetry, n=6)
    data = pg.gd_data(p, config(image_units=units))
    rng = np.random.default_rng(11)
    x = generic_point(p, rng)
    _, g = pg.objective_and_gradient(data, x)
    for name in pg.VARIABLES:
        value, analytic = getattr(x, name), getattr(g, name)
        h = 1e-4 if name == "kappa" else 1e-6
        numeric = np.zeros_like(value)
        for idx in np.ndindex(value.shape):
            xp, xm = x.copy(), x.copy()
            getattr(xp, name)[idx] += h
            getattr(xm, name)[idx] -= h
            numeric[idx] = (pg.objective(data, xp) - pg.objective(data, xm)) / (2 * h)
        scale = max(np.abs(analytic).max(), 1e-3)
        assert np.abs(numeric - analytic).max() < 1e-5 * scale, name


def test_translation_term_is_the_graph_factors_residual():
    p, _ = problem(4, n=5)
    cfg = merge(config(use_box_term=False, use_scale_prior=False),
                {"weights": {"kappa": 0.0, "R": 0.0, "t": 2.0}})
    data = pg.gd_data(p, cfg)
    x = generic_point(p, np.random.default_rng(5))
    expected = sum(np.abs(translation_residual(x.kappa[i], np.log(x.beta[i] - 0.1), x.t, p.K[i],
                                               p.T_cw[i], 0.1)[0]).sum() for i in range(p.n))
    assert pg.objective(data, x) == pytest.approx(2.0 * expected)


def test_hard_constraints_hold_at_every_step(monkeypatch):
    p, obj = problem(5)
    seen = []
    inner = pg.objective_and_gradient

    def spy(data, x, gradient=True, box_rotation=True):
        seen.append((x.beta.min(), abs(np.linalg.norm(x.q) - 1.0), x.s.min()))
        return inner(data, x, gradient, box_rotation)

    monkeypatch.setattr(pg, "objective_and_gradient", spy)
    pg.solve_object_gd(p, merge(config(), {"paper_gd": {"iterations": 400}}))
    # a start 5 m behind the cameras pushes every beta_i down onto its bound
    data = pg.gd_data(p, config())
    cams = np.linalg.inv(p.T_cw)[:, :3, 3].mean(0)
    x0 = pg.initial_state(p)
    x0.t = cams + 5.0 * (cams - obj["t"]) / np.linalg.norm(cams - obj["t"])
    x, *_ = pg.adam(data, x0, 0.01, 400)
    beta, q_dev, s_min = np.array(seen).T
    assert len(seen) > 800
    assert beta.min() >= 0.1 and q_dev.max() < 1e-12 and s_min.min() >= pg.MIN_SCALE
    assert np.isclose(beta.min(), 0.1)          # the bound was active at some step
    assert x.beta.min() >= 0.1


def test_result_fields_are_finite():
    p, _ = problem(6)
    r = pg.solve_object_gd(p, merge(config(), {"paper_gd": {"iterations": 200}}))
    for a in (r.R, r.centre, r.s, r.t, r.q):
        assert np.all(np.isfinite(a))
    assert np.isfinite(r.cost) and np.isfinite(r.initial_cost) and r.iterations == 200
    assert r.R.shape == (3, 3) and r.q.shape == (4,) and abs(np.linalg.norm(r.q) - 1) < 1e-12
    assert r.covariance is None and r.status == "max-iterations"


def test_terms_switch_off():
    """No rotations, no box term, no scale prior: R and s keep their start; t is still found."""
    p, obj = problem(8)
    p.has_rotation[:] = False
    r = pg.solve_object_gd(p, config(use_box_term=False, use_scale_prior=False))
    assert np.allclose(r.q, [1, 0, 0, 0]) and np.allclose(r.s, 1.0)
    assert np.linalg.norm(r.centre - obj["t"]) < 0.05


def test_single_frame_is_named():
    p, _ = problem(9, n=1)
    r = pg.solve_object_gd(p, merge(config(), {"paper_gd": {"iterations": 50}}))
    assert r.status == "single-frame" and np.all(np.isfinite(r.t))


def test_pipeline_dispatch():
    rng = np.random.default_rng(10)
    obj = truth(rng)
    frames = [Frame(index=i, camera=c, detections=[d])
              for i, (_, c, d) in enumerate(observations(obj, cameras(rng, obj["t"], 8)))]
    res = vid2cad_fg.solve(DetectionSet(frames=frames),
                           {"solver": {"method": "paper-gd"}, "association": {"mode": "given"},
                            "paper_gd": {"iterations": 100}})
    (o,) = res.objects
    assert o["iterations"] == 100 and o["status"] == "max-iterations" and o["n_frames"] == 8
