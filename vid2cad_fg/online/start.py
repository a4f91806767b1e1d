"""The online mapper's start solves: the batch per-object solve of a track's detections so far
(:func:`~vid2cad_fg.graph.solve.solve_object`), on the object's stacked terms in numpy.

:func:`start_solve` runs what ``solve_object`` runs (the data's initialisation or a given
start, Levenberg-Marquardt, the +-90 degree yaw re-solves, the status rules) with gtsam's
Levenberg-Marquardt rules (``LevenbergMarquardtOptimizer`` with its default parameters and
the ``solver`` section's: damping ``lambda I`` from ``lambda_initial``, times / over 10 on a
failed / accepted trial, up to 1e5; a trial accepted at a model fidelity above 1e-3; the
relative and absolute error stopping rules; Rot3's retraction) replicated on
:class:`~vid2cad_fg.graph.stacked.StackedTerms` and the weak priors. What it saves is the
evaluations: gtsam evaluates an object's four Python factors once with Jacobians per
iteration and once more without them per trial, about 12 times in 5 iterations; here each
trial evaluates the stacked terms once, Jacobians included, and an accepted trial's
linearisation is the next iteration's (about 7 evaluations in 5 iterations); the last one,
the terms' information at the solution, is the object's first summary in the mapper. The
solution equals ``solve_object``'s to rounding (tests/online/test_start.py).

The centre rays are intersected by :func:`~vid2cad_fg.core.rays.triangulate_normal` (the
tracker's, equal to the batch's ``triangulate`` to rounding, at a third of its cost).

Problems the stacked terms do not hold (centre forms ``paper`` and ``reprojection``, floor
or layout priors) go to ``solve_object``.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import gtsam
import numpy as np

from ..core.geometry import matrix_to_quat
from ..core.rays import centre_rays, triangulate_normal
from ..graph import WEAK_SIGMAS, ObjectProblem, ObjectResult, object_estimate
from ..graph.solve import (
    FAILURES,
    failed_result,
    footprint_aspect,
    initial_values,
    solve_object,
    warm_values,
    yaw_hypotheses,
)
from ..graph.stacked import StackedTerms, supported

log = logging.getLogger(__name__)

LAMBDA_FACTOR = 10.0
"""gtsam's ``LevenbergMarquardtParams`` defaults: the damping's factor, its upper bound (the
search gives up there) and the model fidelity a trial must exceed."""
LAMBDA_UPPER = 1e5
MIN_FIDELITY = 1e-3
EPS = float(np.finfo(float).eps)
_PRIOR_W = np.repeat([WEAK_SIGMAS["rot"] ** -2, WEAK_SIGMAS["centre"] ** -2,
                      WEAK_SIGMAS["logscale"] ** -2], 3)     # (9,) weak priors' 1 / sigma^2


class State(NamedTuple):
    """An object's state: (3, 3) ``R`` (CAD -> world), (3,) box ``centre``, (3,) ``log_s``."""

    R: np.ndarray
    centre: np.ndarray
    log_s: np.ndarray

    def retract(self, delta: np.ndarray) -> State:
        """The state moved by the (9,) tangent step (rotation ``R Exp(w)``, as Rot3's)."""
        R = gtsam.Rot3(self.R).retract(delta[:3]).matrix()
        return State(R, self.centre + delta[3:6], self.log_s + delta[6:9])


class Linear(NamedTuple):
    """The terms and weak priors linearised at a state: ``G`` (9, 9), ``g`` (9,) (gtsam's
    ``A^T A``, ``A^T b``), the linear error at zero ``f / 2``, the nonlinear cost, and
    ``terms``: ``(G, g, f)`` of the terms alone (the priors left out)."""

    G: np.ndarray
    g: np.ndarray
    f: float
    cost: float
    terms: tuple[np.ndarray, np.ndarray, float]


class Run(NamedTuple):
    """One Levenberg-Marquardt run: the solution, accepted steps, start and final cost, and
    the linearisation at the solution."""

    state: State
    iterations: int
    initial_cost: float
    cost: float
    linear: Linear


class Start(NamedTuple):
    """A start solve: its result and the information ``(G (9, 9), g (9,), f)`` of the
    object's terms (no weak priors) at the result, as :meth:`StackedTerms.information`
    gives it (None where not evaluated: ``solve_object`` ran, or the solve failed)."""

    result: ObjectResult
    information: tuple[np.ndarray, np.ndarray, float] | None


def start_solve(problem: ObjectProblem, cfg: dict, start: ObjectResult | None = None,
                retry_yaw: bool = False, rays: tuple[np.ndarray, np.ndarray] | None = None
                ) -> Start:
    """:func:`~vid2cad_fg.graph.solve.solve_object` (same arguments, the same result to
    rounding) on the stacked terms, with the terms' information at the result; problems
    the stacked terms do not hold go to ``solve_object``. ``rays``: the problem's (N, 3)
    centre-ray origins and directions when known. Never raises for one bad object (status
    ``numerical-failure``, as ``solve_object``)."""
    if not supported(problem, cfg):
        return Start(solve_object(problem, cfg, start, retry_yaw), None)
    try:
        result, information = _start_solve(problem, cfg, start, retry_yaw, rays)
    except FAILURES as exc:
        log.debug("start solve of %s (%d detections): %s", problem.cls, problem.n, exc)
        return Start(failed_result(problem, start), None)
    finite = [result.R, result.centre, result.s, result.t, [result.cost, result.initial_cost]]
    if not all(np.isfinite(a).all() for a in finite):
        return Start(failed_result(problem, start), None)
    return Start(result, information)


def _start_solve(problem: ObjectProblem, cfg: dict, start: ObjectResult | None,
                 retry_yaw: bool, rays: tuple | None) -> tuple[ObjectResult, tuple]:
    sol = cfg["solver"]
    symmetry = problem.symmetry if sol["use_symmetry"] else "none"
    if rays is None:
        rays = centre_rays(problem.K, problem.T_cw, problem.centres)
    origins, dirs = rays
    if start is None:
        degenerate, values = initial_values(problem, cfg, origins, dirs, symmetry,
                                            triangulate_normal)
    else:
        degenerate, values = warm_values(problem, cfg, origins, dirs, start)
    R, centre, s = object_estimate(values)
    terms = StackedTerms(problem, cfg, (origins, dirs))
    run = levenberg_marquardt(terms, State(R, centre, np.log(s)), sol)
    initial_cost = run.initial_cost
    if start is None or retry_yaw:
        run = _yaw_resolves(problem, terms, run, sol, symmetry)
    state, iterations = run.state, run.iterations
    status = degenerate or ("max-iterations" if iterations >= sol["max_iterations"]
                            else "converged")
    depth = problem.T_cw[:, 2, :3] @ state.centre + problem.T_cw[:, 2, 3]
    if status == "converged" and np.all(depth < sol["min_depth"]):
        status = "behind-cameras"
    s = np.exp(state.log_s)
    t = state.centre - state.R @ (s * problem.box_centre)
    result = ObjectResult(R=state.R, centre=state.centre, s=s, t=t, q=matrix_to_quat(state.R),
                          status=status, cost=run.cost, initial_cost=initial_cost,
                          iterations=iterations)
    return result, run.linear.terms


def _yaw_resolves(problem: ObjectProblem, terms: StackedTerms, first: Run, sol: dict,
                  symmetry: str) -> Run:
    """``solve_object``'s yaw re-solves: from each backed +-90 degree yaw copy of the first
    run's solution (footprints elongated enough), the run of the lowest cost wins."""
    state = first.state
    if footprint_aspect(problem, np.exp(state.log_s)) < float(sol["yaw_hypothesis_aspect"]):
        return first
    best = first
    for cand in yaw_hypotheses(problem, state.R, symmetry, float(sol["yaw_hypothesis_support"])):
        try:
            trial = levenberg_marquardt(terms, state._replace(R=cand), sol)
        except FAILURES as exc:                     # keep the solution there is
            log.debug("yaw re-solve of %s failed: %s", problem.cls, exc)
            continue
        if trial.cost < best.cost:
            best = trial
    return best


def linearise(terms: StackedTerms, x: State) -> Linear:
    """The stacked terms and the weak priors (rotation at identity, centre at the origin,
    log-scale at zero: :func:`~vid2cad_fg.graph.add_weak_priors`) linearised at ``x``."""
    G0, g0, f0, cost = terms.linearised(x.R, x.centre, x.log_s)
    rot = gtsam.Rot3(x.R)
    e = np.concatenate([gtsam.Rot3.Logmap(rot), x.centre, x.log_s])
    H = np.eye(9)
    H[:3, :3] = gtsam.Rot3.LogmapDerivative(e[:3])
    HW = H.T * _PRIOR_W
    prior = float(_PRIOR_W @ (e * e))
    return Linear(G0 + HW @ H, g0 - HW @ e, f0 + prior, cost + 0.5 * prior, (G0, g0, f0))


def levenberg_marquardt(terms: StackedTerms, x: State, sol: dict) -> Run:
    """gtsam's Levenberg-Marquardt (``LevenbergMarquardtOptimizer.optimize`` with the
    ``solver`` section's ``max_iterations``, ``relative_error_tol``, ``absolute_error_tol``
    and ``lambda_initial``) on the stacked terms and the weak priors, from ``x``.

    Raises:
        SolverError: a non-finite residual or Jacobian on the way.
    """
    rel, absolute = float(sol["relative_error_tol"]), float(sol["absolute_error_tol"])
    max_iterations = int(sol["max_iterations"])
    lam = float(sol["lambda_initial"])
    lin = linearise(terms, x)
    initial, iterations = lin.cost, 0
    if lin.cost <= 0.0 or iterations >= max_iterations:
        return Run(x, 0, initial, lin.cost, lin)
    while True:
        current = lin.cost
        x, lin, lam, accepted = _iterate(terms, x, lin, lam, rel)
        iterations += accepted
        decrease = current - lin.cost
        converged = lin.cost <= 0.0 or decrease / current <= rel or decrease <= absolute
        if iterations >= max_iterations or converged or not np.isfinite(current):
            return Run(x, iterations, initial, lin.cost, lin)


def _iterate(terms: StackedTerms, x: State, lin: Linear, lam: float,
             rel: float) -> tuple[State, Linear, float, bool]:
    """One outer iteration (gtsam's ``iterate``: damped trials until one is accepted, the
    damping reaches its bound or the cost change is below ``rel`` of the cost); the state,
    its linearisation, the damping and whether a step was accepted."""
    eye = np.eye(9)
    while True:
        success = stop = False
        try:
            delta = np.linalg.solve(lin.G + lam * eye, lin.g)
        except np.linalg.LinAlgError:
            delta = None
        if delta is not None:
            change = float(delta @ lin.g - 0.5 * delta @ lin.G @ delta)  # linearised decrease
            if change >= 0.0:
                trial = x.retract(delta)
                new = linearise(terms, trial)
                cost_change = lin.cost - new.cost
                if change > EPS * 0.5 * lin.f:
                    success = cost_change / change > MIN_FIDELITY
                stop = abs(cost_change) < rel * lin.cost
        if success:
            return trial, new, lam / LAMBDA_FACTOR, True
        if stop:
            return x, lin, lam, False
        lam *= LAMBDA_FACTOR
        if lam >= LAMBDA_UPPER:
            return x, lin, lam, False
