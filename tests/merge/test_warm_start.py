"""``merge.warm_start``: a merged cluster is re-solved from the solution of its member with
the most detections (vid2cad_fg/merge/fragments.py), and the pipeline's solver starts there;
verification and reassignment stay cold."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.box_world import Obj, camera_at, make_video
from vid2cad_fg.baselines.paper_gd import solve_object_gd
from vid2cad_fg.core.config import default_config, merge
from vid2cad_fg.core.geometry import rot_y
from vid2cad_fg.graph.solve import solve_object
from vid2cad_fg.merge.cluster import ClusterThresholds
from vid2cad_fg.merge.fragments import merge_fragments, merge_steps
from vid2cad_fg.pipeline import _solve_one, problem_for

CFG = merge(default_config(), {"association": {"mode": "auto"}})
NEAR = CFG["solver"]["near_clip"]


@pytest.fixture(scope="module")
def chair():
    """One chair in 12 frames, cut into fragments of 3, 6 and 3 frames."""
    cams = [camera_at([-0.6 + 0.1 * i, 0.0, 0.0], 0.0) for i in range(12)]
    obj = Obj("chair", np.array([0.0, 0.2, 3.2]), s=np.array([0.5, 0.8, 0.6]), R=rot_y(0.4))
    ds, _ = make_video([obj], cams)
    obs = [(f.index, f.camera, d) for f in ds.frames for d in f.detections]
    parts = [obs[:3], obs[3:9], obs[9:]]
    problems = [problem_for(ds, CFG, o) for o in parts]
    return ds, obj, problems, [solve_object(p, CFG) for p in problems]


class Spy:
    """A ``solve(problem, start)`` that records each start and solves for real."""

    def __init__(self, cfg=CFG):
        self.starts, self.cfg = [], cfg

    def __call__(self, problem, start=None):
        self.starts.append(start)
        return solve_object(problem, self.cfg, start)


@pytest.mark.parametrize("warm", [False, True])
def test_a_cluster_starts_at_its_largest_member(chair, warm):
    ds, obj, problems, results = chair
    spy = Spy()
    wide = ClusterThresholds(t=10.0, r_deg=180.0, s=10.0)         # one cluster of all three
    out_p, out_r = merge_fragments(problems, results, lambda o: problem_for(ds, CFG, o), spy,
                                   wide, warm=warm)
    assert len(out_p) == 1 and out_p[0].n == 12
    assert spy.starts == [results[1] if warm else None]           # the 6-frame fragment
    assert np.linalg.norm(out_r[0].centre - obj.t) < 0.02
    assert out_r[0].status == "converged"




def test_verification_solves_cold_under_warm_start(chair):
    """The first fragment's solution moved 0.45 m away (a short fragment's poor depth): the
    other two cluster and start warm, verification joins the first to them from a cold
    start, ``merge.warm_start`` notwithstanding."""
    ds, obj, problems, results = chair
    shift = np.array([0.0, 0.0, 0.45])
    results = [replace(results[0], centre=results[0].centre + shift,
                       t=results[0].t + shift), *results[1:]]
    spy = Spy()
    out_p, out_r = merge_steps(problems, results, lambda o: problem_for(ds, CFG, o), spy, CFG,
                               n_frames=12)
    assert len(out_p) == 1 and out_p[0].n == 12
    assert spy.starts == [results[1], None]
    assert np.linalg.norm(out_r[0].centre - obj.t) < 0.02


def test_the_pipeline_solver_takes_the_start_and_the_baseline_ignores_it(chair):
    _, _, problems, results = chair
    cfg = merge(CFG, {"solver": {"max_iterations": 1}})
    warm = _solve_one((solve_object, problems[1], cfg, results[1]))
    cold = _solve_one((solve_object, problems[1], cfg, None))
    # one iteration from the solution stays there; one from the data-driven start does not
    assert np.linalg.norm(warm.centre - results[1].centre) < 1e-3
    assert warm.initial_cost < cold.initial_cost
    assert np.array_equal(_solve_one((solve_object, problems[1], cfg)).t, cold.t)
    gd = merge(CFG, {"solver": {"method": "paper-gd"}, "paper_gd": {"iterations": 50}})
    a = _solve_one((solve_object_gd, problems[1], gd, results[1]))
    b = _solve_one((solve_object_gd, problems[1], gd, None))
    assert np.array_equal(a.t, b.t) and np.array_equal(a.q, b.q)



def test_the_pipelines_warm_solve_still_tries_the_quarter_turns(monkeypatch):
    """A long table whose predicted rotation is a quarter turn off in 3 of 10 frames: the
    turn is backed, so the pipeline's warm solve re-solves from it (more than one LM run),
    where a plain warm solve runs LM once."""
    import vid2cad_fg.graph.solve as solve_module

    cams = [camera_at([-0.6 + 0.1 * i, 0.0, 0.0], 0.0) for i in range(10)]
    table = Obj("table", np.array([0.0, 0.3, 3.5]), s=np.array([1.4, 0.7, 0.6]), R=rot_y(0.3))
    ds, _ = make_video([table], cams)
    for k in (0, 3, 6):
        d = ds.frames[k].detections[0]
        d.rotation = d.rotation @ rot_y(np.pi / 2)
    problem = problem_for(ds, CFG, [(f.index, f.camera, d) for f in ds.frames
                                    for d in f.detections])
    own = solve_object(problem, CFG)
    runs = []
    lm = solve_module.optimize_lm
    monkeypatch.setattr(solve_module, "optimize_lm", lambda *a: runs.append(1) or lm(*a))
    solve_object(problem, CFG, start=own)
    assert len(runs) == 1
    runs.clear()
    result = _solve_one((solve_object, problem, CFG, own))
    assert len(runs) >= 2
    assert result.cost <= own.cost + 1e-9
